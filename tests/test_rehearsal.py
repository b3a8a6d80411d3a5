"""Rehearse what you will fly (issue 12), end to end on the simulated fleet with the real CLI:
a plan bundle flown with its digest in every log, the day's conditions, ``--json`` lines, a
terminal that sees the phases as they happen, and ``rehearse`` judged against the simulators'
own truth CSVs, recomputed here."""

from __future__ import annotations

import itertools
import json
import os
import pty
import select
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.cli.main import build_parser
from planning.mission_files import load_mission
from sitl.wind import DEFAULT_TURB_FRACTION, SCALE_LENGTH_M

from .agreement import assert_agree, fast_twin, figures
from .cli_in_process import cli
from .gcs_helpers import SIM_FAST, mission_copy
from .load import cpu_slot
from .truth import load_truth

ROOT = Path(__file__).resolve().parents[1]
ALIGNMENT = ROOT / "missions" / "bridge-alignment.yaml"
FAST = [a for p in SIM_FAST for a in ("--sim-param", p)]


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "gcs.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def _truth_figures(folder: Path, m) -> tuple[float, float]:
    """This test's own reading of a run's truth CSVs: the smallest distance between two vehicles
    while either flies, and the smallest distance of a flying vehicle to an obstacle surface (the
    site's true surfaces: the bridge deck as well as the cylinders)."""
    truths = [load_truth(p, m.frame) for p in sorted(folder.glob("truth-*.csv"))]
    t0, t1 = max(tr["t"][0] for tr in truths), min(tr["t"][-1] for tr in truths)
    grid = np.arange(t0, t1, 0.05)
    pos = np.stack([np.stack([np.interp(grid, tr["t"], tr["enu"][:, k]) for k in range(3)], axis=1) for tr in truths])
    up = pos[:, :, 2] > 0.3
    sep = min(np.linalg.norm(pos[a] - pos[b], axis=1)[up[a] | up[b]].min()
              for a, b in itertools.combinations(range(len(truths)), 2))
    clear = min(m.site().surface_distance(pos[n][up[n]]).min() for n in range(len(truths)))
    return float(sep), float(clear)


@pytest.mark.slow
def test_run_flies_the_bundle_in_the_days_conditions_and_talks_json(tmp_path):
    bundle = tmp_path / "P"
    # the alignment mission, landing where it ends (a flight's RTL home is judged in test_gcs_missions)
    mission = mission_copy(tmp_path / "M", ALIGNMENT.name, end_action="land")
    assert _cli("plan", mission, "--out", bundle, "--no-plots").returncode == 0
    digest = json.loads((bundle / "bundle.json").read_text())["digest"]
    log, truth = tmp_path / "L", tmp_path / "T"
    # on simulated time: the subject is the CLI's JSON lines and the day's conditions on the
    # vehicles, which a fast run flies unchanged (the MAVSDK path: the main job, tests/test_flight_report.py)
    with cpu_slot():
        p = _cli("run", "--plan", bundle, "--sim", "--fast", "--json", "--battery", "70", "--wind", "3@90", "--log",
                 log, "--truth-dir", truth, "--ready-delay", "1", *FAST, timeout=400)
    assert p.returncode == 0, p.stderr[-3000:]
    # --json: stdout is one JSON object per line and nothing else; the report went to stderr
    recs = [json.loads(line) for line in p.stdout.splitlines()]
    assert all(isinstance(r, dict) and "kind" in r for r in recs)
    assert recs[0]["kind"] == "planned" and recs[0]["plan_digest"] == digest
    assert recs[0]["conditions"]["wind"]["from_deg"] == 90.0 and recs[0]["conditions"]["battery_pct"] == 70.0
    assert recs[-1]["kind"] == "result" and recs[-1]["exit_code"] == 0
    assert recs[-1]["summary"]["plan_digest"] == digest
    times = [r["t"] for r in recs[1:-1]]
    assert times == sorted(times) and len(times) > 50
    phases = [r["phase"] for r in recs if r["kind"] == "phase"]
    assert phases.index("takeoff") < phases.index("mission") < phases.index("landed")
    logged = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    assert [r["kind"] for r in recs[1:-1]] == [r["kind"] for r in logged]  # the same events as the log
    assert "COMPLETED" in p.stderr and f"plan bundle {bundle}: checked, digest {digest[:12]}" in p.stderr
    # every log names the plan flown
    assert json.loads((log / "summary.json").read_text())["plan_digest"] == digest
    assert logged[0]["kind"] == "session" and logged[0]["plan_digest"] == digest
    # the conditions, on ground truth: 70 % at take-off, wind from the east (blowing toward the west)
    m = load_mission(ALIGNMENT)
    for n in (1, 2, 3):
        rows = (truth / f"truth-{n}.csv").read_text().splitlines()
        head = rows[0].split(",")
        first, last = (dict(zip(head, rows[k].split(","))) for k in (1, -1))
        assert float(first["battery_pct"]) == pytest.approx(70.0) and float(last["battery_pct"]) < 70.0
        wind_e = np.array([float(r.split(",")[head.index("wind_e")]) for r in rows[1:]])
        t = np.array([float(r.split(",")[head.index("t")]) for r in rows[1:]])
        # the mean over the flight of Dryden turbulence (sigma 15 % of 3 m/s, tau = L / U) wanders
        # about sigma sqrt(2 tau / T) from the day's mean: allow four of that (0.5 m/s at least)
        sigma, tau = DEFAULT_TURB_FRACTION * 3.0, SCALE_LENGTH_M / 3.0
        spread = sigma * np.sqrt(2.0 * tau / max(t[-1] - t[0], 2.0 * tau))
        assert wind_e.mean() == pytest.approx(-3.0, abs=max(0.5, 4.0 * spread))
    tel = (log / "telemetry-1.csv").read_text().splitlines()
    col = tel[0].split(",").index("battery_pct")
    seen = [float(r.split(",")[col]) for r in tel[1:] if r.split(",")[col]]
    assert max(seen) <= 70.0 + 1e-6  # what the GCS read from the vehicle
    sep, clear = _truth_figures(truth, m)
    assert sep >= 2 * m.constraints.r_q and clear > m.constraints.r_q


def _read_pty(fd: int, until: float) -> bytes:
    out = b""
    while time.monotonic() < until:
        r, _, _ = select.select([fd], [], [], 0.2)
        if not r:
            continue
        try:
            chunk = os.read(fd, 65536)
        except OSError:
            break
        if not chunk:
            break
        out += chunk
    return out


@pytest.mark.slow
def test_a_terminal_sees_the_phases_as_they_happen(tmp_path):
    master, slave = pty.openpty()
    env = dict(os.environ, TERM="xterm-256color", COLUMNS="140", LINES="40")
    p = subprocess.Popen([sys.executable, "-m", "gcs.cli", "run", str(ALIGNMENT), "--sim", "--ready-delay", "1",
                          "--log", str(tmp_path / "L"), *FAST], stdin=slave, stdout=slave, stderr=slave, cwd=ROOT,
                         env=env, close_fds=True)
    os.close(slave)
    seen = b""
    try:
        deadline = time.monotonic() + 120
        while b"phase mission" not in seen and time.monotonic() < deadline:
            seen += _read_pty(master, time.monotonic() + 0.5)
        assert b"phase mission" in seen, seen.decode(errors="replace")[-2000:]
        assert p.poll() is None  # said while flying, not at the end
        seen += _read_pty(master, time.monotonic() + 3.0)
        text = seen.decode(errors="replace")
        assert "phase takeoff" in text and text.index("phase takeoff") < text.index("phase mission")
        assert "| clock " in text and "min sep" in text  # the live status line (rich) under the event lines
        assert "\x1b[" in text                           # drawn in place on the terminal
        p.send_signal(signal.SIGINT)  # in the air: abort, then land and leave
        deadline = time.monotonic() + 120
        while p.poll() is None and time.monotonic() < deadline:
            seen += _read_pty(master, time.monotonic() + 0.5)
        seen += _read_pty(master, time.monotonic() + 0.5)
        assert p.returncode == 4, seen.decode(errors="replace")[-2000:]
        assert "phase ABORTING" in seen.decode(errors="replace")
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
        os.close(master)


@pytest.mark.slow
def test_rehearsal_figures_agree_with_ground_truth(tmp_path):
    out = tmp_path / "R"
    p = _cli("rehearse", ALIGNMENT, "--runs", 2, "--parallel", 2, "--wind", "5@270,gust=8", "--out", out, *FAST,
             timeout=900)
    report = json.loads((out / "rehearsal.json").read_text())
    # the README advertises this wind: no run may fail in it (an abort is a result, not a failure)
    assert p.returncode == 0 and report["failures"] == [], p.stdout[-3000:] + p.stderr[-2000:]
    m = load_mission(ALIGNMENT)
    bundle_digest = json.loads((out / "plan" / "bundle.json").read_text())["digest"]
    assert report["plan_digest"] == bundle_digest and report["conditions"]["wind_spec"] == "5@270,gust=8"
    runs = report["runs"]
    assert [r["run"] for r in runs] == [1, 2] and [r["seed"] for r in runs] == [1, 2]
    seps = []
    for r in runs:
        for key in ("seed", "conditions", "fault", "outcome", "abort_rule", "abort_clock_s", "truth", "t_deviation_s",
                    "failures", "replay"):
            assert key in r, (key, r)
        assert r["outcome"] in ("completed", "aborted"), r
        summary = json.loads((Path(r["folder"]) / "log" / "summary.json").read_text())
        assert summary["plan_digest"] == bundle_digest  # every run flew the one bundle
        sep, clear = _truth_figures(Path(r["folder"]) / "truth", m)
        assert r["truth"]["min_separation_m"] == pytest.approx(sep, abs=0.01)
        assert r["truth"]["min_clearance_m"] == pytest.approx(clear, abs=0.01)
        assert bool(r["failures"]) == (sep < 2 * m.constraints.r_q or clear < m.constraints.r_q)
        assert f"--plan {out / 'plan'}" in r["replay"] and f"--sim-seed {r['seed']}" in r["replay"]
        assert "--wind 5@270,gust=8" in r["replay"]
        if r["outcome"] == "aborted":
            assert r["abort_rule"] and r["abort_clock_s"] is not None and len(r["abort_at_enu"]) == 3
        seps.append(sep)
    tot = report["totals"]
    assert tot["runs"] == 2 and tot["completed"] + tot["aborted"] == 2
    assert tot["completion_rate"] == pytest.approx(tot["completed"] / 2, abs=5e-5)  # reported to 4 places
    assert sum(tot["abort_rules"].values()) == tot["aborted"]
    assert tot["true_min_separation_m"]["p50"] == pytest.approx(float(np.median(seps)), abs=0.01)
    assert tot["true_min_separation_m"]["min"] == pytest.approx(min(seps), abs=0.01)
    assert tot["limits"]["two_r_q_m"] == 2 * m.constraints.r_q
    # the campaign's figures: the failure bound (none failed: 1 - 0.05^(1/2)) and the worst runs,
    # each with the commands that fly it again, headless and in the UI
    assert tot["failures"] == 0 and tot["failure_rate_upper_95"] == pytest.approx(1 - 0.05 ** 0.5, abs=5e-5)  # 4 places
    (closest, other) = tot["worst_by_separation"]
    assert closest["min_separation_m"] == pytest.approx(min(seps), abs=0.01) and {closest["run"], other["run"]} == {1, 2}
    worst = next(r for r in runs if r["run"] == closest["run"])
    assert closest["replay"] == worst["replay"]
    assert closest["replay_tui"].startswith(f"formation-gcs tui --plan {out / 'plan'} --sim --sim-seed {worst['seed']}")
    assert "--wind 5@270,gust=8" in closest["replay_tui"]
    args = build_parser().parse_args(shlex.split(closest["replay_tui"])[1:])  # the UI takes it as given
    assert args.sim_seed == worst["seed"] and args.plan == out / "plan" and args.wind == "5@270,gust=8"
    assert tot["worst_by_clearance"][0]["min_clearance_m"] == min(r["truth"]["min_clearance_m"] for r in runs)
    assert "at 95 % confidence below 77.64 %" in p.stdout and f"closest pair: run {closest['run']}" in p.stdout
    for fig in ("separation.png", "aborts.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"report {out / 'rehearsal.json'}" in p.stdout
    # the agreement's gust case (tests/agreement.py): each run's replay, flown on simulated time
    for r in runs:
        folder = Path(r["folder"])
        real = figures(folder / "log", folder / "truth", ALIGNMENT, r["exit_code"], p.stdout[-1500:])
        fast = fast_twin(shlex.split(r["replay"])[1:], tmp_path / f"fast-{r['run']}", ALIGNMENT)
        assert_agree(f"gusts, run {r['run']}", real, fast, ("completed", None))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bridge-rotation", "bridge-two-gaps", "bridge-three-gaps", "bridge-deck"])
def test_every_shipped_mission_is_safe_in_the_advertised_wind(name, tmp_path):
    """The README's wind, west 5 m/s gusting 8, on each shipped mission (the alignment flies it
    twice above, the shrink ``test_gcs_missions.py``'s ``run --sim`` in the same wind, with its
    RTL home: that flight proves the return in the wind, so these land where the mission ends,
    the plan and its shapes flown as shipped): the rehearsal exits 0 with no failed run, and this test's own
    reading of the truth CSVs agrees, 2 r_Q kept between vehicles and r_Q from every surface.
    An abort is allowed (a result, not a failure); it must say its rule."""
    mission, out = mission_copy(tmp_path / "M", f"{name}.yaml", end_action="land"), tmp_path / "R"
    with cpu_slot():  # on simulated time (what a campaign flies: tests/agreement.py holds it to real time)
        p = _cli("rehearse", mission, "--runs", 1, "--fast", "--wind", "5@270,gust=8", "--out", out, "--no-plots",
                 *FAST, timeout=900)
    report = json.loads((out / "rehearsal.json").read_text())
    assert p.returncode == 0 and report["failures"] == [], p.stdout[-3000:] + p.stderr[-2000:]
    (run,) = report["runs"]
    assert run["outcome"] in ("completed", "aborted") and run["failures"] == [], run
    if run["outcome"] == "aborted":
        assert run["abort_rule"], run
    m = load_mission(mission)
    sep, clear = _truth_figures(Path(run["folder"]) / "truth", m)
    assert sep >= 2 * m.constraints.r_q and clear >= m.constraints.r_q, (sep, clear)
    assert run["truth"]["min_separation_m"] == pytest.approx(sep, abs=0.01)


@pytest.mark.slow
def test_a_failed_run_leads_the_report_with_its_replay_command(tmp_path):
    out = tmp_path / "R"
    # the others land where they hold: the report of the failure is judged here, not the way home
    mission = mission_copy(tmp_path / "M", ALIGNMENT.name, abort_action="land")
    with cpu_slot():
        p = _cli("rehearse", mission, "--runs", 1, "--fast", "--faults", "motor-failure:2@5", "--out", out,
                 "--no-plots", *FAST, timeout=600)
    assert p.returncode == 6, p.stdout[-3000:] + p.stderr[-2000:]
    report = json.loads((out / "rehearsal.json").read_text())
    assert report["failures"] and report["failures"][0]["run"] == 1
    assert any("vehicle 2 crashed" in w for w in report["failures"][0]["why"])
    assert "--inject motor-failure:2@5" in report["failures"][0]["replay"]
    assert report["totals"]["failure_rate"] == 1.0 and report["totals"]["failure_rate_upper_95"] == 1.0
    assert "--inject motor-failure:2@5" in report["runs"][0]["replay_tui"]
    lines = p.stdout.splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("rehearsal of "))
    assert lines[at - 2].startswith("FAILED run 1: vehicle 2 crashed")  # the report leads with the failure
    assert lines[at - 1].strip().startswith("replay alone: formation-gcs run --plan")
    # and the rehearsal folder reports every run (formation-gcs report)
    from .test_flight_report import check_report

    r = _cli("report", out)
    assert r.returncode == 0, r.stderr
    run_log = Path(report["runs"][0]["folder"]) / "log"
    check_report(out / "report" / "run-001", json.loads((run_log / "summary.json").read_text()))
    assert 'href="run-001/report.html"' in (out / "report" / "index.html").read_text()


def test_bad_rehearsal_input_is_one_line_exit_2(tmp_path):
    for args, says in ((["--runs", 0], "--runs 0: at least 1"),
                       (["--runs", 2, "--parallel", 0], "--parallel 0: at least 1"),
                       (["--runs", 2, "--faults", "random", "--faults", "link-drop:1@5+3"], "--faults random"),
                       (["--runs", 2, "--faults", "link-drop:7@5+3"], "vehicle 7"),
                       (["--runs", 2, "--wind", "5@west"], "--wind '5@west'")):
        # the first in a process of its own, as a user runs it; the others in this one
        p = (_cli if args[1] == 0 else cli)("rehearse", ALIGNMENT, "--out", tmp_path / "R", "--no-plots", *args)
        assert p.returncode == 2 and says in p.stderr and "Traceback" not in p.stderr, (args, p.stderr)
        assert not (tmp_path / "R" / "plan").exists(), args  # refused before anything was planned
    p = cli("rehearse", ALIGNMENT, "--out", tmp_path / "R", "--runs", 2, "--parallel", 99, "--battery", "0")
    assert p.returncode == 2
    assert "warning: --parallel 99 is more than this machine flies at once" in p.stderr  # warned and capped
    assert "1.5 runs a core in real time" in p.stderr
    p = cli("rehearse", "--plan", tmp_path / "nothing", "--out", tmp_path / "R", "--runs", 2)
    assert p.returncode == 2 and "no such folder" in p.stderr
