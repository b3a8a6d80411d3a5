"""The process always ends: blocked MAVSDK calls, signals, leaving at once (issue: faults end well)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from gcs.link.call_pool import CallPool
from gcs.link.fleet_file import parse_fleet
from gcs.link.fleet_link import DESTROY_S, FleetLink
from gcs.link.mavsdk_runtime import reap_left_alive
from gcs.runs.mission_run import LEAVE_DRAIN_S
from planning.frames import LocalFrame

from .gcs_helpers import SIM_FAST
from .load import slowdown_while
from .sim_helpers import HOME, make_fleet
from .truth import load_truth

IDLE_EXIT_S = 1.0  # s: the longest of these exits on an idle machine, rounded up (0.93 s, 2026-12-24)
# s: how long a loaded CI (five workers and their flights on two cores) has held a process off the
# CPU outright: 2.2 s on 5d24f42 (no telemetry logged from any vehicle).  A CPU burst beside the
# wait does not see it (on 2026-12-24, four busy loops beside this test measured 1.0x: a thread
# that sleeps between bursts is run first when it wakes), so it is allowed as a constant.
STARVED_S = 3.0

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_call_pool_names_running_calls_and_drains():
    pool = CallPool(max_workers=4, name="t")
    release = threading.Event()

    def stuck():
        release.wait(10)

    fut = pool.submit(stuck)
    quick = pool.submit(lambda: 41 + 1)
    assert quick.result(2) == 42, "a blocked worker must not starve the next call"
    time.sleep(0.05)
    running = pool.running()
    assert [c.name for c in running] == ["test_call_pool_names_running_calls_and_drains.stuck"]
    t0 = time.monotonic()
    left = pool.drain(0.2)
    assert 0.15 < time.monotonic() - t0 < 1.0 and len(left) == 1
    release.set()
    fut.result(2)
    assert pool.drain(1.0) == []
    pool.shutdown()
    with pytest.raises(RuntimeError, match="after shutdown"):
        pool.submit(lambda: None)


def test_blocked_call_does_not_hold_up_the_exit(tmp_path):
    """A call that never returns, still running when asyncio.run ends: the process exits anyway."""
    script = tmp_path / "blocked.py"
    script.write_text(textwrap.dedent(f"""
        import asyncio, sys, threading
        sys.path.insert(0, {ROOT!r})
        from gcs.link.call_pool import CallPool

        async def main():
            asyncio.get_running_loop().set_default_executor(CallPool(name="t"))
            never = threading.Event()
            try:
                async with asyncio.timeout(0.2):
                    await asyncio.get_running_loop().run_in_executor(None, never.wait)
            except TimeoutError:
                print("timed out", flush=True)

        asyncio.run(main())
        print("done", flush=True)
    """))
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["timed", "out", "done"]
    assert time.monotonic() - t0 < 10
    assert "still blocked at shutdown" in p.stderr and "Event.wait" in p.stderr


async def test_link_close_waits_for_calls_under_way_then_never_hangs(tmp_path):
    """Link dropped, RTL under way in MAVSDK (it waits out its own timeout): close lets it finish
    before MAVSDK is destroyed; with a shorter wait it leaves the call behind and still returns."""
    fleet = make_fleet(1, tmp_path)
    fleet.start()
    link = None
    try:
        assert await asyncio.to_thread(fleet.wait_ready, 20) == []
        cfg = parse_fleet(fleet.fleet_dict())
        frame = LocalFrame(HOME[0], HOME[1], 0.0)
        for drain_s, expect_blocked in ((3.0, False), (0.2, True)):
            link = FleetLink(cfg, frame)
            await link.__aenter__()
            assert await link.wait_discovered(15) == []
            assert await link.wait_telemetry(15) == []
            fleet.control(1, "inject link-drop:1@0+3")
            await asyncio.sleep(0.3)
            task = asyncio.ensure_future(link.command(1, "return_to_launch", lambda v: v.action.return_to_launch(), 3.0))
            await asyncio.sleep(0.3)
            pool = link._pool
            assert any("return_to_launch" in c.name for c in pool.running())
            t0 = time.monotonic()
            await link.close(drain_s=drain_s)
            took = time.monotonic() - t0
            assert took < drain_s + 3.5
            assert bool(link.blocked_calls) is expect_blocked, link.blocked_calls
            if not expect_blocked:
                assert pool.running() == [], "a call outlived the MAVSDK it runs in"
            res = await asyncio.wait_for(task, 5)
            assert not res.ok
            await asyncio.sleep(3.2)  # the link comes back for the next round
        # the call left behind ends on MAVSDK's own timeout; then the instance can go
        assert reap_left_alive(5.0) == 0  # (not on the pool it drains)
    finally:
        if link is not None and link.vehicles:  # failed midway: no live MAVSDK or adapter may outlive the test
            await link.close(drain_s=0.5)
            reap_left_alive(5.0)
        fleet.stop()


def _run_cli(tmp_path, plan, *extra, inject=()):
    """``run --plan`` the alignment's bundle (``plan``: the session's, tests/conftest.py) on the simulated fleet."""
    log = tmp_path / "log"
    cmd = [sys.executable, "-m", "gcs.cli", "run", "--plan", str(plan), "--sim",
           "--log", str(log), "--truth-dir", str(tmp_path / "truth"), "--ready-delay", "1", *extra]
    for spec in inject:
        cmd += ["--inject", spec]
    for p in SIM_FAST:
        cmd += ["--sim-param", p]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True), log


def _wait_event(log, pred, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ev = log / "events.jsonl"
        if ev.exists():
            for line in ev.read_text().splitlines():
                try:
                    e = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if pred(e):
                    return e
        time.sleep(0.1)
    return None


def _last_events(log, n: int = 8) -> list[str]:
    """The kinds (and phases) of the event log's last ``n`` events: what a failure message needs."""
    ev = log / "events.jsonl"
    lines = ev.read_text().splitlines()[-n:] if ev.exists() else []
    out = []
    for line in lines:
        with contextlib.suppress(json.JSONDecodeError):
            e = json.loads(line)
            out.append(f"{e.get('kind')}{':' + str(e['phase']) if 'phase' in e else ''}")
    return out


def _signal_and_wait(p: subprocess.Popen, sig: int, timeout: float = 60.0) -> tuple[str, float, float]:
    """Send ``sig``, wait for the process to end: (its output, seconds it took to end, how much
    slower the CPU ran while it did: :func:`tests.load.slowdown_while`)."""
    def wait() -> tuple[str, float]:
        p.send_signal(sig)
        t0 = time.monotonic()
        out, _ = p.communicate(timeout=timeout)
        return out, time.monotonic() - t0

    try:
        (out, took), slow = slowdown_while(wait)
        return out, took, slow
    finally:
        if p.poll() is None:
            p.kill()


def _left_at_once(log, out: str, took: float, slow: float) -> None:
    """The GCS left at once: its link's close gave MAVSDK calls under way the leaving drain
    (LEAVE_DRAIN_S, not DRAIN_S: its own ``link_closed`` event), every simulated process ended on
    its SIGTERM (none killed: ``sitl.fleet``'s warning), and the whole exit took no longer than
    what that close waited, plus twice the exit's idle time (0.5-0.9 s on 2026-12-24) scaled by
    how much slower the CPU ran meanwhile (an exit is interpreter teardown: 0.5 s idle, 3.5 s on
    a loaded CI), plus the longest a loaded CI has starved a process (STARVED_S).  A hang, the
    reason these tests exist, fails on any machine; a wait for a call's whole timeout fails in
    the close's own account."""
    closed = _wait_event(log, lambda e: e["kind"] == "link_closed", 5)
    assert closed is not None, f"the link never said it closed (last events {_last_events(log)})\n{out}"
    assert closed["drain_limit_s"] == LEAVE_DRAIN_S and closed["drain_s"] <= LEAVE_DRAIN_S + 0.5, closed
    assert closed["destroy_s"] < DESTROY_S, closed  # MAVSDK destroyed, not left to time out
    assert "did not end on SIGTERM" not in out, out
    allowed = closed["drain_s"] + closed["destroy_s"] + 2.0 * IDLE_EXIT_S * slow + STARVED_S
    assert took < allowed, (f"left {took:.1f} s after the signal (allowed {allowed:.1f} s: the close's "
                            f"{closed['drain_s']:.1f} + {closed['destroy_s']:.1f} s, the CPU {slow:.1f}x "
                            f"slower and {STARVED_S:.0f} s starved)\n{out}")


@pytest.mark.slow
def test_link_drop_then_ctrl_c_twice_leaves_at_once_and_vehicles_land_on_their_own(tmp_path, bundle):
    p, log = _run_cli(tmp_path, bundle("bridge-alignment"), inject=["link-drop:2@10+60"])
    try:
        start = _wait_event(log, lambda e: e["kind"] == "mission_start", 120)
        assert start is not None, "the mission never started"
        assert _wait_event(log, lambda e: e["kind"] == "abort" and e.get("rule") == "link_lost", 20)
        time.sleep(1.0)  # in the hold, vehicle 2 silent, MAVSDK commands to it under way
        p.send_signal(signal.SIGINT)
        time.sleep(1.0)
    finally:
        out, took, slow = _signal_and_wait(p, signal.SIGINT)
    _left_at_once(log, out, took, slow)
    assert p.returncode == 130, out
    assert "Traceback" not in out
    assert "fly on and land on their own GCS failsafe" in out, out
    # the simulated vehicles outlived the GCS and came down on their own failsafe (ground truth)
    from planning.mission_files import load_mission
    m = load_mission(os.path.join(ROOT, "missions", "bridge-alignment.yaml"))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        truth = [load_truth(tmp_path / "truth" / f"truth-{n}.csv", m.frame) for n in (1, 2, 3)]
        if all(tr["armed"][-1] == 0 and tr["landed"][-1] == 1 for tr in truth):
            break
        time.sleep(1.0)
    for n, tr in enumerate(truth):
        assert tr["armed"][-1] == 0 and tr["landed"][-1] == 1, f"UAV{n + 1} not down"
        assert "RTL" in set(tr["mode"]), f"UAV{n + 1} did not return on its own failsafe"
        assert np.hypot(*(tr["enu"][-1, :2] - tr["enu"][0, :2])) < 2.0
    time.sleep(2.0)
    alive = subprocess.run(["pgrep", "-f", f"truth-log {tmp_path}"], capture_output=True, text=True).stdout.split()
    assert alive == [], "simulated vehicles still running after landing"


def test_signal_before_take_off_leaves_at_once(tmp_path, bundle):
    p, log = _run_cli(tmp_path, bundle("bridge-alignment"))
    try:
        assert _wait_event(log, lambda e: e["kind"] == "phase" and e["phase"] == "preflight", 60)
    finally:
        out, took, slow = _signal_and_wait(p, signal.SIGTERM)
    # the exit code first: -15 (the signal's default action, no handler) and 143 (the run's own
    # leaving) are told apart before the link's account is read
    assert p.returncode == 143, (p.returncode, took, out, _last_events(log))
    _left_at_once(log, out, took, slow)
    assert "nothing was airborne" in out and "Traceback" not in out


@pytest.mark.slow
def test_sigterm_once_everyone_is_down_leaves_at_once(tmp_path, bundle):
    """After landing the run downloads the on-board logs, paced as over a radio without flow
    control (one LOG_DATA a loop, 4.5 kB/s: 7 s for this flight's 33 kB log); a SIGTERM then
    leaves at once with 143, and the log cut short is never left as a whole-looking .BIN."""
    p, log = _run_cli(tmp_path, bundle("bridge-alignment"), "--download-logs", "--sim-param", "SIM_LOG_SENDS=1", inject=["link-drop:2@4+8"])
    try:
        assert _wait_event(log, lambda e: e["kind"] == "down", 240), "the vehicles never came down"
        started = _wait_event(log, lambda e: e["kind"] == "log_download" and "sim-1: downloading" in e["text"], 30)
        assert started, "the log download never started"
        time.sleep(1.0)  # 33 kB at 4.5 kB/s: 7 s to go
    finally:
        out, took, slow = _signal_and_wait(p, signal.SIGTERM)
    _left_at_once(log, out, took, slow)
    assert p.returncode == 143, out
    assert "left at once: nothing was airborne" in out, out
    assert "Traceback" not in out and "aborting" not in out.split("ABORTED")[-1]
    assert not list((log / "onboard").rglob("*.BIN")), "a log cut short looks whole"
