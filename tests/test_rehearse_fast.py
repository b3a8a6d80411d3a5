"""``rehearse --fast`` and ``rehearse --cluster`` (issue 30, items 3 and 4): runs on simulated time,
judged on ground truth as real-time runs are, with the campaign's failure bound and the worst
runs' real-time replay commands; on a Dask cluster of two workers on 127.0.0.1, one of which is
killed mid-campaign (its run is flown again elsewhere and counted once)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from .load import cpu_slot

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "bridge-alignment.yaml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}


def _report(out: Path) -> dict:
    return json.loads((out / "rehearsal.json").read_text())


def _exit_of(report: dict) -> int:
    """The exit code a campaign's report calls for: 6 when any run failed on ground truth, else 0."""
    return 6 if any(r["failures"] for r in report["runs"]) else 0


def _judged_alike(report: dict, runs: int) -> None:
    """Every run came back once, judged on its ground truth, with a real-time replay command."""
    recs = report["runs"]
    assert sorted(r["run"] for r in recs) == list(range(1, runs + 1))
    for r in recs:
        assert r["outcome"] in ("completed", "aborted"), r
        assert r["truth"]["min_separation_m"] is not None and r["sim_s"] > 60, r
        assert r["replay"].startswith("formation-gcs run --plan ") and "--fast" not in r["replay"]
        assert (Path(r["folder"]) / "truth" / "truth-1.csv").is_file()
    tot = report["totals"]
    assert tot["runs"] == runs and tot["failure_rate_upper_95"] is not None
    assert tot["failure_rate_upper_95"] >= 1 - 0.05 ** (1 / runs) - 1e-9  # at least the rule of three's bound
    assert len(tot["worst_by_separation"]) == min(3, runs) and tot["worst_by_separation"][0]["replay"]


@pytest.mark.slow
def test_rehearse_fast_judges_every_run_on_ground_truth_and_bounds_the_failure_rate(tmp_path):
    out = tmp_path / "R"
    with cpu_slot():
        p = subprocess.run([sys.executable, "-m", "gcs.cli", "rehearse", str(MISSION), "--runs", "4", "--fast",
                            "--parallel", "1", "--wind", "5@270,gust=8", "--faults", "random", "--out", str(out),
                            "--no-plots"], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    report = _report(out)
    # 6 (EXIT_REHEARSAL_FAILED) exactly when a run failed on its ground truth, else 0
    assert p.returncode == _exit_of(report), p.stdout[-2000:] + p.stderr[-2000:]
    assert report["engine"] == "simulated time on this machine"
    _judged_alike(report, 4)
    assert "simulated s flown in" in p.stdout and "one-sided Clopper-Pearson" in p.stdout
    # a run's figures are its truth's: the fast flight's truth CSVs are on the flight's own epoch
    r = report["runs"][0]
    assert r["abort_at_enu"] is None or len(r["abort_at_enu"]) == 3


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(cmd: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            start_new_session=True)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def _worker_in_flight(out: Path, pids: list[int]) -> int | None:
    """The pid of a worker that has begun a run (its ``attempts.txt``) whose flight has not
    ended (no ``summary.json`` yet), or None."""
    for attempts in sorted((out / "runs").glob("run-*/attempts.txt")):
        if (attempts.parent / "log" / "summary.json").exists():
            continue
        who = attempts.read_text().split()
        if who:
            pid = int(who[-1].rsplit(":", 1)[1])
            if pid in pids:
                return pid
    return None


def _local_cluster(tmp_path: Path) -> tuple[str, subprocess.Popen, list[subprocess.Popen]]:
    """A Dask scheduler and two one-thread workers on 127.0.0.1 (logs in ``tmp_path``): its
    address and the processes (:func:`_stop` each)."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = _start([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port",
                        str(port), "--no-dashboard"], tmp_path / "scheduler.log")
    workers = [_start([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
                       "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{k}"], tmp_path / f"worker-{k}.log")
               for k in (1, 2)]
    return address, scheduler, workers


@pytest.mark.slow
def test_a_cluster_rehearsal_survives_a_worker_killed_mid_campaign(tmp_path):
    address, scheduler, workers = _local_cluster(tmp_path)
    out = tmp_path / "R"
    runs = 4
    rehearse = None
    try:
        with cpu_slot():
            rehearse = subprocess.Popen(
                [sys.executable, "-m", "gcs.cli", "rehearse", str(MISSION), "--runs", str(runs), "--cluster", address,
                 "--wind", "5@270,gust=8", "--faults", "random", "--out", str(out), "--no-plots"],
                cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            lines: list[str] = []
            reader = threading.Thread(target=lambda: lines.extend(rehearse.stdout), daemon=True)
            reader.start()
            killed = None
            deadline = time.monotonic() + 600
            while rehearse.poll() is None and time.monotonic() < deadline:
                if killed is None and any(": " in ln and "started" not in ln and ln.startswith(("run ", "FAILED run "))
                                          for ln in list(lines)):
                    # a result is in; kill a worker that has begun a run it has not finished
                    killed = _worker_in_flight(out, [w.pid for w in workers])
                    if killed is not None:
                        os.kill(killed, signal.SIGKILL)
                time.sleep(0.1)
            rehearse.wait(60)
            reader.join(10)
    finally:
        if rehearse is not None and rehearse.poll() is None:  # past its deadline: never left running
            rehearse.kill()
            rehearse.wait(10)
        for p in [*workers, scheduler]:
            _stop(p)
    text = "".join(lines)
    assert killed is not None, text
    report = _report(out)
    assert rehearse.returncode == _exit_of(report), text[-3000:]
    assert report["engine"] == f"cluster {address}"
    _judged_alike(report, runs)  # every run once, though one worker died under a run
    attempts = {r["run"]: (Path(r["folder"]) / "attempts.txt").read_text().split() for r in report["runs"]}
    again = {run: who for run, who in attempts.items() if len(who) > 1}
    assert again, f"no run was flown again after worker {killed} was killed: {attempts}"
    for run, who in again.items():
        assert who[0].endswith(f":{killed}") and not who[-1].endswith(f":{killed}"), (run, who)
        rec = next(r for r in report["runs"] if r["run"] == run)
        assert rec["worker"] == who[-1]  # the record is the survivor's flight
    assert text.count(" simulated s flown in ") == 1


def test_a_cluster_worker_checks_the_sent_bundle_and_keeps_no_copy_of_it(bundle, tmp_path, monkeypatch):
    """A cluster's worker gets the bundle's files, checks them as ``run --plan`` would and keeps
    the plan in memory: the copy it checked is gone afterwards (a worker flies many campaigns;
    each left a folder in the temp directory before), and the plan names the submitted bundle."""
    import tempfile

    from gcs.plan.plan_bundle import read_bundle
    from gcs.rehearsal import fast_runs

    tmp = tmp_path / "tmp"  # this test's own temp directory: other tests' workers use the machine's
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    src = bundle("bridge-alignment")
    digest = read_bundle(src)["digest"]
    fast_runs._PLANS.pop(digest, None)
    try:
        mp = fast_runs._plan(str(src), digest, fast_runs.bundle_files(src))
    finally:
        fast_runs._PLANS.pop(digest, None)
    assert mp.provenance.digest == digest and mp.provenance.bundle == str(src)
    assert list(tmp.iterdir()) == []
    files = fast_runs.bundle_files(src)
    files["trajectories.npz"] = files["trajectories.npz"][:-8] + bytes(8)  # not the bundle it says
    with pytest.raises(Exception, match="trajectories.npz"):
        fast_runs._plan(str(src), digest, files)
    assert list(tmp.iterdir()) == []


@pytest.mark.slow
def test_a_cluster_that_loses_the_bundle_ships_it_again(tmp_path, bundle):
    """Distributed's active memory manager keeps one replica of data no task waits for, so the
    bundle scattered to both workers soon lives on one; that worker is killed before the run is
    submitted.  The run fails with the files lost, the bundle is shipped again, and the run flies
    (the CI of 2026-12-25 lost a whole campaign this way: its worker killed mid-campaign held the
    only copy)."""
    from distributed import Client

    from gcs.plan.plan_bundle import load_bundle
    from gcs.rehearsal.campaign import RunSpec
    from gcs.rehearsal.fast_runs import ShippedBundle, bundle_files, rehearse_fast
    from gcs.sim.simulator import Conditions

    address, scheduler, workers = _local_cluster(tmp_path)
    client = None
    try:
        client = Client(address, timeout=30)
        client.wait_for_workers(2, timeout=60)
        src = bundle("bridge-alignment")
        shipped = ShippedBundle(client, bundle_files(src))
        first = shipped.future
        deadline = time.monotonic() + 30
        while len(client.who_has(first).get(first.key, ())) != 1 and time.monotonic() < deadline:
            time.sleep(0.2)
        (holder,) = client.who_has(first)[first.key]
        os.kill(client.run(os.getpid, workers=[holder])[holder], signal.SIGKILL)
        while not shipped.lost() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert shipped.lost(), "the killed worker's copy was not lost"
        import asyncio

        mp = load_bundle(src)
        spec = RunSpec(index=1, seed=1, fault=None, folder=tmp_path / "run-001")
        with cpu_slot():
            (rec,) = asyncio.run(rehearse_fast(mp, src, [spec], Conditions(), client.get_executor(), parallel=1,
                                               files=shipped))
        assert shipped.scatters == 2 and shipped.future is not first
        assert rec["outcome"] == "completed" and rec["truth"]["min_separation_m"] is not None, rec
    finally:
        if client is not None:
            client.close()
        for p in [*workers, scheduler]:
            _stop(p)
