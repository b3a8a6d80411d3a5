"""``formation-gcs run``: the headless mission runner.

Plans the mission, then flies it with the simulated fleet (``--sim``) or the vehicles of a fleet
file (``--fleet``): preflight, take-off, the mission, return.  Exit 0 completed, 4 aborted (the
reason printed), 5 preflight refused, 2 bad input.  Ctrl-C in flight aborts (hold, then the
mission's abort action) and waits for the vehicles to come down; a second Ctrl-C leaves at once
(each vehicle's own GCS failsafe then brings it home).
"""

from __future__ import annotations

import asyncio
import logging
import signal
import sys
from pathlib import Path

from planning.mission import load_mission
from sitl.faults import parse_fault

from .fleet_file import load_fleet


def _print_result(res, mp, log_dir) -> None:
    s = res.summary
    print(f"mission {mp.mission.name}: {res.outcome.upper()}")
    if s.get("abort_reason"):
        print(f"  abort: {s['abort_reason']} (rule {s.get('abort_rule')}, latency "
              f"{s['abort_latency_ms']:.0f} ms)" if s.get("abort_latency_ms") is not None else f"  abort: {s['abort_reason']}")
    for item in s.get("preflight", []):
        if not item["ok"]:
            who = f"{item['vehicle']}: " if item["vehicle"] else ""
            print(f"  preflight NO: {who}{item['name']} - {item['reason']}")
    for tr in s.get("transitions", []):
        pl, ac = tr["planned"], tr["actual"]
        cells = ", ".join(f"{k} {pl[k]:.1f}/{ac[k]:.1f}" if k in ac else f"{k} {pl[k]:.1f}/-" for k in pl)
        print(f"  transition {tr['shape']} ({tr['gap']}) planned/actual s: {cells}")
    if s.get("min_separation_m") is not None:
        print(f"  min separation {s['min_separation_m']:.2f} m, max pair distance {s['max_pair_distance_m']:.2f} m, "
              f"max tracking error {s['max_tracking_error_m']:.2f} m")
    if s.get("setpoint_ticks"):
        print(f"  setpoints {s['setpoint_rate_hz']:.1f} Hz, jitter p99 {s['setpoint_jitter_p99_ms']:.1f} ms")
    for sysid, what in s.get("vehicles", {}).items():
        print(f"  vehicle {sysid}: {what}")
    if log_dir:
        print(f"  logs in {log_dir}")


async def _run(args, mp, faults) -> int:
    from .mission_run import FlightSession, fly, schedule_faults, simulated_fleet

    log_dir = Path(args.log) if args.log else None
    main_task = asyncio.current_task()
    loop = asyncio.get_running_loop()
    state = {"ex": None, "interrupts": 0}

    def on_sigint() -> None:
        state["interrupts"] += 1
        ex = state["ex"]
        if state["interrupts"] == 1 and ex is not None and ex.phase not in ("idle", "preflight", "ready", "refused"):
            print("\nCtrl-C: aborting (hold, then return); Ctrl-C again to leave now", file=sys.stderr, flush=True)
            loop.create_task(ex.abort("operator: Ctrl-C"))
        else:
            main_task.cancel()

    loop.add_signal_handler(signal.SIGINT, on_sigint)
    loop.add_signal_handler(signal.SIGTERM, on_sigint)

    async def session(fleet_cfg):
        async with FlightSession(mp, fleet_cfg, log_dir) as ex:
            state["ex"] = ex
            schedule_faults(ex, fleet_cfg, faults)
            res = await fly(ex, preflight_wait=args.preflight_wait)
        return res

    if args.sim:
        params = [p for p in args.sim_param]
        async with simulated_fleet(mp, ready_delay=args.ready_delay, firmware=args.firmware, seed=args.sim_seed,
                                   truth_dir=Path(args.truth_dir) if args.truth_dir else None, params=params) as (cfg, _):
            res = await session(cfg)
    else:
        res = await session(load_fleet(args.fleet))
    _print_result(res, mp, log_dir)
    return res.exit_code


def _cmd_run(args) -> int:
    from .cli import EXIT_BAD_INPUT
    from .mission_plan import plan_mission

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    mission = load_mission(args.mission)
    faults = [parse_fault(s) for s in args.inject]
    if faults and not args.sim:
        print("error: --inject needs --sim (faults go to simulated vehicles' control sockets)", file=sys.stderr)
        return EXIT_BAD_INPUT
    n = None
    if args.fleet:
        fleet = load_fleet(args.fleet)  # bad fleet files are bad input, before anything flies
        n = len(fleet.vehicles)
    mp = plan_mission(mission, seed=args.seed)
    if n is not None:
        fleet.check_formation(mp.trajectories.n_uavs, str(args.fleet))
    print(f"planned {mission.name}: {'feasible' if mp.feasible else 'INFEASIBLE'}, "
          f"{mp.trajectories.duration_s:.0f} s, {len(mp.trajectories.transitions)} transition(s)", flush=True)
    try:
        return asyncio.run(_run(args, mp, faults))
    except asyncio.CancelledError:
        print("left at once: the vehicles' own GCS failsafe takes over", file=sys.stderr)
        return 130
    except ValueError as exc:  # e.g. a fault for a vehicle without a control socket
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def register(sub) -> None:
    from .cli import add_flight_arguments

    p = sub.add_parser("run", help="fly a mission headless (simulated fleet or a fleet file)")
    add_flight_arguments(p)
    p.add_argument("--inject", action="append", default=[], metavar="SPEC",
                   help="(--sim) fault KIND:SYSID@T[+DURATION][,key=value…], T on the mission clock; repeatable")
    p.add_argument("--seed", type=int, default=None, help="override the mission's planner.seed")
    p.add_argument("--firmware", choices=("4x", "solo"), default="4x", help="(--sim) parameter-name generation")
    p.add_argument("--ready-delay", type=float, default=2.0, help="(--sim) simulated GPS/EKF warm-up, s")
    p.add_argument("--sim-seed", type=int, default=0, help="(--sim) wind/GPS noise seed")
    p.add_argument("--truth-dir", default=None, help="(--sim) folder for each vehicle's ground-truth CSV")
    p.set_defaults(func=_cmd_run)
