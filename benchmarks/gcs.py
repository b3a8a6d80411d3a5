"""GCS benchmark: the setpoint stream, abort latency and CPU use, against the simulated fleet.

    python benchmarks/gcs.py [--mission missions/bridge-alignment.yaml] [--skip-faults] [--tui]

1. Flies the mission end to end and prints the setpoint rate, p50/p99 tick lateness (jitter) of
   the 20 Hz stream to three vehicles and the GCS process's CPU use while streaming (the
   simulated vehicles are separate processes and not counted).  Targets: 20 Hz held, p99 under
   10 ms, under 20 % of one core.  Then the same flight again with the ``.tlog`` relay
   (:mod:`gcs.link_adapter`) between MAVSDK and the vehicles: the same figures, and its CPU as a
   ratio of the first flight's, measured in one run.
2. Flies three aborted flights (link drop, pilot mode change, a gust pushing two UAVs together)
   and prints each abort latency: from the telemetry sample that showed the violation (or the
   moment the link timeout ran out) to the last hold command sent.  Target: under 200 ms.
3. With ``--tui``: the same mission flown from the Textual UI running headless at its full
   refresh rate; prints the stream's jitter again (target: p99 still under 10 ms).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.mission_plan import MissionPlan, plan_mission  # noqa: E402
from gcs.mission_run import FlightSession, fly, schedule_faults, simulated_fleet  # noqa: E402
from planning.mission import load_mission  # noqa: E402
from sitl.faults import parse_fault  # noqa: E402

FAST = ["LAND_SPEED=200", "WPNAV_SPEED_UP=300", "WPNAV_SPEED_DN=300"]


def fmt(v, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def land_at_end(mp: MissionPlan) -> MissionPlan:
    m = mp.mission
    x = m.execution.model_copy(update={"end_action": "land", "abort_action": "land"})
    return dataclasses.replace(mp, mission=m.model_copy(update={"execution": x}))


async def flight(mp: MissionPlan, faults=(), tmp: Path | None = None, tlog: bool = False) -> dict:
    async with simulated_fleet(mp, ready_delay=1.0, params=FAST) as (cfg, _):
        async with FlightSession(mp, cfg, tmp, tlog=tlog) as ex:
            schedule_faults(ex, cfg, [parse_fault(f) for f in faults])
            marks = {}

            def on_phase(phase):
                if phase in ("climb", "mission") and "cpu0" not in marks:
                    marks["cpu0"], marks["t0"] = cpu_s(), time.monotonic()
                if phase in ("complete", "aborting", "landing", "returning") and "cpu1" not in marks:
                    marks["cpu1"], marks["t1"] = cpu_s(), time.monotonic()

            ex.listeners.append(on_phase)
            res = await fly(ex, preflight_wait=20)
            s = res.summary
            if "cpu1" in marks:
                s["cpu_pct_one_core"] = 100.0 * (marks["cpu1"] - marks["cpu0"]) / (marks["t1"] - marks["t0"])
            return s


async def tui_flight(mp: MissionPlan) -> dict:
    from gcs.tui import make_app

    async with simulated_fleet(mp, ready_delay=1.0, params=FAST) as (cfg, _):
        app = make_app(mp.mission, fleet=cfg, plan=mp, refresh_hz=10.0)
        async with app.run_test(size=(160, 50)) as pilot:
            ex = await app.fly_unattended()
            while not ex.done.is_set():
                await pilot.pause(0.5)
            summary = ex.summary()
            summary["ui_refreshes"] = app.refreshes
            await app.session.close()
            return summary


async def main(args) -> None:
    mp = land_at_end(plan_mission(load_mission(args.mission)))
    print(f"mission {mp.mission.name}: {mp.trajectories.duration_s:.0f} s planned, 3 simulated vehicles")
    if args.tui_only:
        s = await tui_flight(mp)
        print(f"with the TUI at full refresh ({s['ui_refreshes']} redraws): {s['setpoint_rate_hz']:.2f} Hz, "
              f"jitter p50 {s['setpoint_jitter_p50_ms']:.2f} ms, p99 {s['setpoint_jitter_p99_ms']:.2f} ms")
        return
    with tempfile.TemporaryDirectory() as d:
        s = await flight(mp, tmp=Path(d) / "plain")
        t = await flight(mp, tmp=Path(d) / "tlog", tlog=True)
        tlog_bytes = sum(f.stat().st_size for f in (Path(d) / "tlog").glob("*.tlog"))
    print(f"stream:  {s['setpoint_rate_hz']:.2f} Hz over {s['setpoint_ticks']} ticks, jitter p50 "
          f"{s['setpoint_jitter_p50_ms']:.2f} ms, p99 {s['setpoint_jitter_p99_ms']:.2f} ms (target p99 < 10 ms)")
    print(f"CPU:     {s.get('cpu_pct_one_core', float('nan')):.1f} % of one core while streaming (target < 20 %)")
    print(f"with the .tlog relay: {t['setpoint_rate_hz']:.2f} Hz, jitter p50 {t['setpoint_jitter_p50_ms']:.2f} ms, "
          f"p99 {t['setpoint_jitter_p99_ms']:.2f} ms; CPU {t.get('cpu_pct_one_core', float('nan')):.1f} % of one core "
          f"({t.get('cpu_pct_one_core', float('nan')) / s.get('cpu_pct_one_core', float('nan')):.2f} x without); "
          f"{tlog_bytes / 1e6:.2f} MB of tlog")
    print(f"outcome: {s['outcome']} ({s['abort_reason'] or 'no abort'}), min separation {fmt(s['min_separation_m'])} m, "
          f"max tracking error {fmt(s['max_tracking_error_m'])} m")
    if not args.skip_faults and not args.tui_only:
        for name, faults in (("link drop", ("link-drop:2@4+6",)), ("pilot mode change", ("mode-change:3@4",)),
                             ("gust", ("gust:2@6+3,mps=7,dir=180", "gust:3@6+3,mps=7,dir=0"))):
            s = await flight(mp, faults)
            print(f"abort ({name}): rule {s['abort_rule']}, latency {fmt(s['abort_latency_ms'], 1)} ms "
                  f"(target < 200 ms): {s['abort_reason']}")
    if args.tui:
        s = await tui_flight(mp)
        print(f"with the TUI at full refresh ({s['ui_refreshes']} redraws): {s['setpoint_rate_hz']:.2f} Hz, jitter p50 "
              f"{s['setpoint_jitter_p50_ms']:.2f} ms, p99 {s['setpoint_jitter_p99_ms']:.2f} ms (target p99 < 10 ms)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default=str(Path(__file__).resolve().parents[1] / "missions" / "bridge-alignment.yaml"))
    ap.add_argument("--skip-faults", action="store_true")
    ap.add_argument("--tui", action="store_true", help="also fly from the TUI running headless")
    ap.add_argument("--tui-only", action="store_true", help="only the TUI flight")
    with tempfile.TemporaryDirectory():
        asyncio.run(main(ap.parse_args()))
