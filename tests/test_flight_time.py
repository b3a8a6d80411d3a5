"""The flight code's clock (issue 30, item 1): every time the flight code reads goes through
:mod:`gcs.flight.flight_time`, which is the running loop's; on the standard loop that is the
machine's clock exactly, and on :func:`gcs.flight.flight_time.simulated_loop` it is simulated
time, on which the flight code's own sleeps end."""

from __future__ import annotations

import ast
import asyncio
import time
from pathlib import Path

import numpy as np

from gcs.flight import flight_time
from gcs.flight.safety import Violation
from gcs.flight.setpoint_stream import SetpointStream
from planning.headings import uav_headings

ROOT = Path(__file__).resolve().parents[1]
# the flight code: the flight room, and the run's progress lines that print its times
FLIGHT_CODE = sorted(p for p in (ROOT / "gcs" / "flight").glob("*.py") if p.name != "flight_time.py") + [
    ROOT / "gcs" / "runs" / "run_progress.py"]
MACHINE_CLOCKS = {"monotonic", "time", "perf_counter", "sleep", "monotonic_ns", "time_ns"}


def test_the_flight_code_reads_no_clock_but_the_loops():
    found = []
    for path in FLIGHT_CODE:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import) and any(a.name == "time" for a in node.names):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: import time")
            elif isinstance(node, ast.ImportFrom) and node.module == "time":
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: from time import ...")
            elif (isinstance(node, ast.Attribute) and node.attr in MACHINE_CLOCKS
                  and isinstance(node.value, ast.Name) and node.value.id == "time"):
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: time.{node.attr}")
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "link_age"
                  and not node.args):  # VehicleState.link_age() with no time reads the machine's clock
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: link_age() without the flight clock's now")
    assert not found, "the flight code reads the machine's clock, not flight_time's:\n" + "\n".join(found)


def test_on_the_standard_loop_the_clock_is_the_machines():
    async def read() -> tuple[float, float, float, float, float]:
        before = time.monotonic()
        now, loop_now, epoch = flight_time.now(), asyncio.get_running_loop().time(), flight_time.epoch()
        return before, now, loop_now, time.monotonic(), epoch

    before, now, loop_now, after, epoch = asyncio.run(read())
    assert before <= now <= loop_now <= after
    assert abs(epoch - time.time()) < 1.0
    assert flight_time.now() >= after  # no loop running: the machine's monotonic clock


def test_the_setpoint_stream_ticks_on_simulated_time(planned):
    """200 ticks at 20 Hz on a simulated loop: each on its schedule to the microsecond, none late
    or skipped, 9.95 s of loop time between the first and the last; a violation detected meanwhile
    carries the loop's time, and the epoch is the loop's."""
    mp = planned("bridge-rotation")
    yaw = uav_headings(mp.trajectories, mp.capture, mp.mission.inspection.yaw_rate_deg_s)
    stream = SetpointStream(mp.trajectories, yaw, rate_hz=20.0, guid_timeout=0.5, taus=[])
    epoch0 = 1_790_000_000.0

    async def fly() -> tuple[list[float], float, float]:
        stream.begin(flight_time.now())
        ticks = []
        while len(ticks) < 200:
            t = await stream.next_tick()
            assert t is not None
            ticks.append(t)
        v = Violation("separation", (1, 2), "test", 1.0, 1.3, sample_time=flight_time.now())
        return ticks, v.detected, flight_time.epoch()

    loop = flight_time.simulated_loop(epoch0)
    try:
        wall0 = time.monotonic()
        ticks, detected, epoch = loop.run_until_complete(fly())
        wall = time.monotonic() - wall0
    finally:
        loop.close()
    assert np.allclose(np.diff(ticks), 0.05, atol=1e-6), np.diff(ticks)
    assert abs(ticks[-1] - ticks[0] - 9.95) < 1e-6
    assert stream.ticks_skipped == 0 and max(stream.tick_lateness_ms) < 1e-3
    assert abs(detected - ticks[-1]) < 1e-6 and abs(epoch - (epoch0 + ticks[-1])) < 1e-6
    print(f"200 ticks, {ticks[-1] - ticks[0]:.2f} s of simulated time in {wall:.3f} s of wall time")


def test_an_in_process_link_hears_nothing_until_it_is_open(planned):
    """The session makes its link, then opens its logs (a thread's file I/O, during which simulated
    time runs on and the in-process fleet steps and sends): what arrives before the link is entered
    is not heard (no vehicle discovered, no task started in a scope not yet running: that raised in
    the fleet's stepper and ended a run with a traceback on a loaded CI), and once it is entered
    every vehicle is discovered within a few heartbeats."""
    from gcs.sim.in_process_fleet import in_process_fleet

    mp = planned("bridge-rotation")

    async def fly() -> tuple[list[int], list[int], int]:
        async with in_process_fleet(mp, ready_delay=0.5) as (cfg, fleet):
            link = fleet.make_link(cfg, mp.mission.frame)
            await asyncio.sleep(2.0)  # 100 physics steps, two heartbeats a vehicle, the link not yet open
            before = sorted(s for s, st in link.states.items() if st.discovered)
            async with link:
                missing = await link.wait_discovered(3.0)
            return before, missing, fleet.steps

    loop = flight_time.simulated_loop(1_790_000_000.0)
    try:
        before, missing, steps = loop.run_until_complete(fly())
    finally:
        loop.close()
    assert before == [] and missing == [], (before, missing)
    assert steps >= 100


def test_a_process_on_simulated_time_yields_the_cpu_to_real_time_ones():
    """``run --fast`` and ``rehearse --fast`` take niceness 10 (gcs.runs.fast_flight.FAST_NICE)
    before they fly, and the processes they start from then on (the rehearsal's pool) have it too:
    on a loaded machine the real-time flights beside them get the CPU first."""
    import subprocess
    import sys

    code = ("import os, subprocess, sys; from gcs.runs.fast_flight import yield_cpu_to_real_time as y; "
            "a = y(); b = y(); "
            "c = subprocess.run([sys.executable, '-c', 'import os; print(os.nice(0))'], capture_output=True, "
            "text=True).stdout.strip(); print(a, b, c)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60,
                         env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    nice = str(max(10, __import__("os").nice(0)))  # a suite already nicer than 10 stays as nice
    assert out.stdout.split() == [nice, nice, nice], out.stdout + out.stderr
