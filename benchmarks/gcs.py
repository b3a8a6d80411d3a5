"""GCS benchmark: the setpoint stream, abort latency and CPU use, against the simulated fleet.

    python benchmarks/gcs.py [--mission missions/bridge-alignment.yaml] [--skip-faults] [--tui]

1. Flies the mission end to end and prints the setpoint rate, p50/p99 tick lateness (jitter) of
   the 20 Hz stream to three vehicles and the GCS process's CPU use while streaming (the
   simulated vehicles are separate processes and not counted), first with MAVSDK straight on
   the vehicles' ports (the baseline), then through the link adapter (:mod:`gcs.link.link_adapter`)
   writing tlogs, then three Solo-shaped vehicles (all system id 1, MAVLink 1: every frame
   re-framed), then the same signed: each with its CPU as a ratio of the baseline's, measured in
   one run.  Targets: 20 Hz held, p99 lateness at most 5 ms, at most 15 % of one core for three
   vehicles through the adapter.  A flight's CPU varies by a fifth from one flight to the next
   on a shared machine, so each case flies ``--repeat`` times (default 3), interleaved, and the
   median is the figure; the median flight's CPU is also split by thread (event loop, link
   adapter, MAVSDK's native threads and its callback pool; Linux /proc).
   Then the link load with 3, 6 and 12 Solo-shaped vehicles: every vehicle's telemetry at the
   flight's rates and a 20 Hz setpoint to each, through the adapter, for ``--load-s`` seconds
   (the growth with fleet size).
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
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.plan.mission_plan import MissionPlan, plan_mission  # noqa: E402
from gcs.runs.mission_run import FlightSession, fly
from gcs.sim.fleet import schedule_faults, simulated_fleet  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402
from sitl.faults import parse_fault  # noqa: E402

FAST = ["LAND_SPEED=200", "WPNAV_SPEED_UP=300", "WPNAV_SPEED_DN=300"]


def fmt(v, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


_TICK = os.sysconf("SC_CLK_TCK")


def thread_cpu_s() -> dict[str, float]:
    """CPU seconds so far of each of this process's threads, by role: the event loop, the link
    adapter, MAVSDK's callback pool (``mavsdk-N``) and the native threads Python did not start
    (MAVSDK's own), from /proc/self/task; empty where /proc is not Linux's."""
    import threading

    names = {t.native_id: t.name for t in threading.enumerate()}
    out: dict[str, float] = {}
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # the thread ended meanwhile
        name = names.get(int(tid), "MAVSDK native")
        role = ("event loop" if name == "MainThread" else "adapter" if name == "link-adapter"
                else "MAVSDK callbacks" if name.startswith("mavsdk-") else
                name if name == "MAVSDK native" else "other")
        out[role] = out.get(role, 0.0) + (int(fields[11]) + int(fields[12])) / _TICK
    return out


def land_at_end(mp: MissionPlan) -> MissionPlan:
    m = mp.mission
    x = m.execution.model_copy(update={"end_action": "land", "abort_action": "land"})
    return dataclasses.replace(mp, mission=m.model_copy(update={"execution": x}))


async def flight(mp: MissionPlan, faults=(), tmp: Path | None = None, tlog: bool = False, *, adapter: bool = True,
                 firmware: str = "4x", signed: bool = False) -> dict:
    async with simulated_fleet(mp, ready_delay=1.0, params=FAST, firmware=firmware) as (cfg, _):
        if signed:
            for v in cfg.vehicles:  # as a fleet file's key: would give it (gcs.link.signing_keys)
                v._key = os.urandom(32)
        async with FlightSession(mp, cfg, tmp, tlog=tlog, adapter=adapter) as ex:
            schedule_faults(ex, cfg, [parse_fault(f) for f in faults])
            marks = {}

            def on_phase(phase):
                if phase in ("climb", "mission") and "cpu0" not in marks:
                    marks["cpu0"], marks["t0"], marks["th0"] = cpu_s(), time.monotonic(), thread_cpu_s()
                if phase in ("complete", "aborting", "landing", "returning") and "cpu1" not in marks:
                    marks["cpu1"], marks["t1"], marks["th1"] = cpu_s(), time.monotonic(), thread_cpu_s()

            ex.listeners.append(on_phase)
            res = await fly(ex, preflight_wait=20)
            s = res.summary
            if "cpu1" in marks:
                dt = marks["t1"] - marks["t0"]
                s["cpu_pct_one_core"] = 100.0 * (marks["cpu1"] - marks["cpu0"]) / dt
                s["cpu_pct_by_thread"] = {k: 100.0 * (v - marks["th0"].get(k, 0.0)) / dt
                                          for k, v in marks["th1"].items()}
            return s


async def link_load(mp: MissionPlan, n: int, seconds: float, firmware: str = "solo") -> dict:
    """``n`` simulated vehicles on one fleet link through the adapter: their telemetry at the
    flight's rates and a 20 Hz setpoint to each (where it stands: it is on the ground and not in
    GUIDED, so it ignores it, as the GCS's cost is the same); the GCS process's CPU (% of one
    core) and the stream's tick lateness over ``seconds``."""
    from gcs.link.fleet_file import parse_fleet
    from gcs.sim.fleet_launch import build_specs, start_slot_homes
    from gcs.link.fleet_link import FleetLink
    from sitl.fleet import SimFleet

    fleet = SimFleet(build_specs(start_slot_homes(mp.mission, n, mp=mp)), firmware=firmware, ready_delay=1.0)
    with fleet:
        missing = await asyncio.to_thread(fleet.wait_ready, 60 + 5 * n)
        if missing:
            raise RuntimeError(f"simulated vehicles {missing} did not start")
        cfg = parse_fleet(fleet.fleet_dict(), "benchmark fleet")
        async with FleetLink(cfg, mp.mission.frame) as link:
            if await link.wait_discovered(30 + 2 * n):
                raise RuntimeError("not every vehicle was discovered")
            await asyncio.sleep(3.0)  # rates requested, streams flowing
            vls = list(link.vehicles.values())
            for v in vls:
                await v.resolve_frame()
            period, late = 0.05, []
            c0, t0 = cpu_s(), time.monotonic()
            k = 0
            while (now := time.monotonic()) - t0 < seconds:
                due = t0 + k * period
                if now < due:
                    await asyncio.sleep(due - now)
                late.append(time.monotonic() - due)
                await asyncio.gather(*(v.send_setpoint(v.state.enu if v.state.enu is not None else (0.0, 0.0, 0.0),
                                                       (0.0, 0.0, 0.0), 0.0) for v in vls if v.frame is not None))
                k += 1
            cpu = 100.0 * (cpu_s() - c0) / (time.monotonic() - t0)
            health = link.link_health()
    late_ms = sorted(1000 * x for x in late)
    return {"n": n, "cpu_pct_one_core": cpu, "late_p50_ms": late_ms[len(late_ms) // 2],
            "late_p99_ms": late_ms[int(0.99 * (len(late_ms) - 1))], "ticks": len(late_ms),
            "packets_in": sum(h["packets_in"] for h in health.values()),
            "packets_out": sum(h["packets_out"] for h in health.values())}


async def fly_unattended(app):
    """Connect, preflight, take off and start through the TUI's session without questions (what
    the keys would do), the UI's heap frozen as on mount; returns the executor."""
    from gcs.tui.app import freeze_heap

    ex = await app.session.connect()
    freeze_heap()
    report = await app.session.preflight()
    if not report.ok:
        raise RuntimeError("preflight refused: " + "; ".join(str(i) for i in report.failures))
    await app.session.takeoff()
    await app.session.start()
    return ex


async def tui_flight(mp: MissionPlan) -> dict:
    from gcs.tui import make_app

    async with simulated_fleet(mp, ready_delay=1.0, params=FAST) as (cfg, _):
        app = make_app(mp.mission, fleet=cfg, plan=mp, refresh_hz=10.0)
        async with app.run_test(size=(160, 50)) as pilot:
            ex = await fly_unattended(app)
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
    configs = [("through the adapter, with tlogs", dict(tlog=True)),
               ("3 Solos (system id 1, MAVLink 1), tlogs", dict(tlog=True, firmware="solo")),
               ("3 signed vehicles, tlogs", dict(tlog=True, signed=True))]
    base_runs, runs = [], {what: [] for what, _ in configs}
    with tempfile.TemporaryDirectory() as d:
        for r in range(args.repeat):  # interleaved: the machine's drift falls on every case alike
            base_runs.append(await flight(mp, tmp=Path(d) / f"plain{r}", adapter=False))
            for k, (what, kw) in enumerate(configs):
                runs[what].append(await flight(mp, tmp=Path(d) / f"c{k}r{r}", **kw))
        tlog_bytes = sum(f.stat().st_size for f in (Path(d) / "c0r0").glob("*.tlog"))
    s = base_runs[len(base_runs) // 2]

    def cpu(rs: list[dict]) -> tuple[float, str]:
        xs = sorted(r.get("cpu_pct_one_core", float("nan")) for r in rs)
        spread = f" (runs {', '.join(f'{x:.1f}' for x in xs)})" if len(xs) > 1 else ""
        return xs[len(xs) // 2], spread

    def by_thread(rs: list[dict]) -> str:
        r = sorted(rs, key=lambda r: r.get("cpu_pct_one_core", float("nan")))[len(rs) // 2]
        split = sorted(r.get("cpu_pct_by_thread", {}).items(), key=lambda kv: -kv[1])
        return ", ".join(f"{k} {v:.1f} %" for k, v in split if v >= 0.05) or "-"

    base, spread = cpu(base_runs)
    print(f"stream:  {s['setpoint_rate_hz']:.2f} Hz over {s['setpoint_ticks']} ticks, jitter p50 "
          f"{s['setpoint_jitter_p50_ms']:.2f} ms, p99 {s['setpoint_jitter_p99_ms']:.2f} ms, MAVSDK straight on the "
          f"vehicles' ports")
    print(f"CPU:     {base:.1f} % of one core while streaming (the baseline; median of {args.repeat}){spread}")
    print(f"    by thread (median run): {by_thread(base_runs)}")
    for what, rs in runs.items():
        c, spread = cpu(rs)
        t = rs[len(rs) // 2]
        p99 = max(r["setpoint_jitter_p99_ms"] for r in rs)
        rate = min(r["setpoint_rate_hz"] for r in rs)
        print(f"{what}: {', '.join(sorted({r['outcome'] for r in rs}))}, {rate:.2f} Hz, jitter p50 "
              f"{t['setpoint_jitter_p50_ms']:.2f} ms, p99 {p99:.2f} ms (worst run; target <= 5 ms); CPU {c:.1f} % of "
              f"one core{spread} ({c / base:.2f} x the baseline; target <= 15 %)")
        print(f"    by thread (median run): {by_thread(rs)}")
    print(f"tlogs of one flight: {tlog_bytes / 1e6:.2f} MB")
    for n in (3, 6, 12):
        r = await link_load(mp, n, args.load_s)
        print(f"link load, {n:2d} Solo-shaped vehicles through the adapter: CPU {r['cpu_pct_one_core']:.1f} % of one "
              f"core, {r['cpu_pct_one_core'] / n:.2f} % per vehicle; 20 Hz setpoints to all, tick lateness p50 "
              f"{r['late_p50_ms']:.2f} ms, p99 {r['late_p99_ms']:.2f} ms; {r['packets_in'] / args.load_s:.0f} packets/s in, "
              f"{r['packets_out'] / args.load_s:.0f} out")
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
    ap.add_argument("--load-s", type=float, default=20.0, help="seconds of each link-load measurement")
    ap.add_argument("--repeat", type=int, default=3,
                    help="flights of each case, interleaved; their median is the figure (default 3)")
    ap.add_argument("--tui", action="store_true", help="also fly from the TUI running headless")
    ap.add_argument("--tui-only", action="store_true", help="only the TUI flight")
    with tempfile.TemporaryDirectory():
        asyncio.run(main(ap.parse_args()))
