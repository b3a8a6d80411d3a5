"""``formation-gcs run``: the headless mission runner.

Plans the mission (or checks the approved plan bundle of ``--plan DIR``), then flies it with the
simulated fleet (``--sim``, in the day's ``--wind``/``--gnss``/``--battery``) or the vehicles of
a fleet file (``--fleet``): preflight, take-off, the mission, return.  It says what it does as it
flies (a line per phase and transition, a live status line on a terminal; ``--quiet``: only the
report; ``--json``: one JSON event per line on stdout).  Exit 0 completed (every vehicle landed
and disarmed), 4 aborted (the reason printed), 5 preflight refused, 2 bad input, 7 a vehicle left
armed (whatever the outcome: named first in the report), 130/143 left at once on a second
SIGINT/SIGTERM (:mod:`gcs.exit_codes`).  ``--sim --fast`` flies the same logic on simulated
time with the simulated fleet in this process (:mod:`gcs.sim.in_process_fleet`).
A signal in flight aborts (hold, then the mission's abort action) and waits for the vehicles to
come down; a second one leaves at once (each vehicle's own GCS failsafe then brings it home; with
``--sim`` the simulated vehicles fly on until they have landed).  When nothing is airborne a
signal leaves at once.
"""

from __future__ import annotations

import asyncio
import builtins
import logging
import signal
import sys
from pathlib import Path

from ..sim.simulator import check_base_faults, check_fault_vehicles, parse_fault

from ..link.fleet_file import load_fleet


def _print_result(res, mp, log_dir, out=sys.stdout) -> None:
    import functools

    print = functools.partial(builtins.print, file=out)  # noqa: A001 - every line of the report to ``out``
    s = res.summary
    print(f"mission {mp.mission.name}: {res.outcome.upper()}")
    for sysid, what in s.get("left_armed", {}).items():
        print(f"  STILL ARMED: vehicle {sysid}: {what}")
    for sysid, what in s.get("left_armed_with_pilot", {}).items():
        print(f"  STILL ARMED (with its pilot): vehicle {sysid}: {what}")
    for sysid, td in s.get("crashed", {}).items():
        where = f"({td['enu'][0]:.1f}, {td['enu'][1]:.1f}) m" if td.get("enu") else "unknown place"
        when = f"t {td['mission_t']:.1f} s" if td.get("mission_t") is not None else "before the mission clock"
        print(f"  CRASHED: {td['name']} {when} at {where}, impact {td['impact_mps']:.1f} m/s ({td['why']})")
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
    if s.get("return_min_separation_m") is not None:
        acts = s.get("return_guard_actions") or []
        print(f"  return: min separation {s['return_min_separation_m']:.2f} m"
              + (f", guard stopped a vehicle {len(acts)} time(s)" if acts else ""))
    if s.get("setpoint_ticks"):
        print(f"  setpoints {s['setpoint_rate_hz']:.1f} Hz, jitter p99 {s['setpoint_jitter_p99_ms']:.1f} ms")
    photos = s.get("photos") or {}
    for surface, n in (photos.get("surfaces") or {}).items():
        cover = (f", {n['coverage_achieved']:.0%} covered (planned {n['coverage_planned']:.0%})"
                 if "coverage_achieved" in n else "")
        print(f"  pictures of surface {surface}: {n['confirmed']} confirmed of {n['planned']} planned{cover}"
              + (f" ({n['triggered'] - n['confirmed']} triggered, not confirmed)" if n["triggered"] > n["confirmed"] else "")
              + (f" ({n['planned'] - n['triggered']} not taken: {'the camera stopped' if photos.get('stopped') else 'not reached'})"
                 if n["triggered"] < n["planned"] else ""))
    fence = s.get("fence") or {}
    if fence.get("described"):
        ends = set((fence.get("at_end") or {}).values())
        print(f"  fence: {fence['described']}" + (f"; at the end {', '.join(sorted(ends))}" if ends else ""))
    over = s.get("overhead_failsafe") or {}
    if over.get("windows_s"):
        spans = ", ".join(f"{a:.1f}-{b:.1f}" for a, b in over["windows_s"])
        held = ", ".join(f"{k}: {v}" for k, v in sorted(over.get("held", {}).items()))
        print(f"  under overheads: FS_GCS_ENABLE 7 (brake and hover) for plan {spans} s; FS_GCS_ENABLE now {held or '-'}")
    for b in fence.get("breaches", []):
        if not b["cleared"]:
            when = f"mission t {b['mission_t']:.1f} s" if b.get("mission_t") is not None else f"clock {b['clock']:.1f} s"
            print(f"  FENCE BREACH: {b['vehicle']}: {b['text']} at {when}; its own action: {b.get('mode_after', '?')}")
    for sysid, what in s.get("vehicles", {}).items():
        print(f"  vehicle {sysid}: {what}")
    if log_dir:
        print(f"  logs in {log_dir}")


class _Signals:
    """What SIGINT / SIGTERM mean to a flight, as operators expect.

    In the air the first signal aborts (hold, then the mission's abort action) and the run waits
    for the vehicles to come down; a second one leaves at once.  When nothing is airborne
    (before take-off, after landing) a signal leaves at once."""

    def __init__(self, loop: asyncio.AbstractEventLoop, main_task: asyncio.Task):
        self.loop, self.main_task = loop, main_task
        self.ex = None
        self.count = 0
        self.left_on: int | None = None  # the signal that made the run leave at once
        self._tasks: set[asyncio.Task] = set()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._on_signal, sig)

    def close(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.loop.remove_signal_handler(sig)

    def _on_signal(self, sig: int) -> None:
        self.count += 1
        name = signal.Signals(sig).name
        ex = self.ex
        if self.count == 1 and ex is not None and ex.airborne:
            action = "return" if ex.x.abort_action == "rtl" else "land"
            print(f"\n{name}: aborting (hold, then {action}); {name} again to leave now", file=sys.stderr, flush=True)
            task = self.loop.create_task(ex.abort(f"operator: {name}"), name="operator-abort")
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)
            return
        self.left_on = sig
        self.main_task.cancel()


async def _run(args, mp, faults, conditions, signals_out: dict) -> int:
    human = sys.stderr if args.json else sys.stdout
    from ..runs.mission_run import FlightSession, fly
    from ..sim.fleet import schedule_faults, simulated_fleet
    from ..runs.run_progress import JsonLines, ProgressPrinter, emit_json

    log_dir = Path(args.log) if args.log else None
    sig = _Signals(asyncio.get_running_loop(), asyncio.current_task())
    signals_out["signals"] = sig

    async def session(fleet_cfg, in_process=None):
        fs = FlightSession(mp, fleet_cfg, log_dir, rtk=args.rtk, tlog=not args.no_tlog,
                           link_factory=in_process.make_link if in_process is not None else None)
        lines = JsonLines(fs.log) if args.json else None  # every event, from the session's first to its last
        try:
            async with fs as ex:
                sig.ex = ex
                if args.interrupt_at is not None:
                    _interrupt_at(ex, sig, args.interrupt_at)
                if args.gcs_dies_at is not None:
                    _gcs_dies_at(ex, sig, in_process, args.gcs_dies_at)
                progress = ProgressPrinter(ex) if not (args.quiet or args.json) else None
                schedule_faults(ex, fleet_cfg, faults, in_process)
                try:
                    res = await fly(ex, preflight_wait=args.preflight_wait)
                finally:
                    if progress is not None:
                        progress.close()
                if args.download_logs and not ex.airborne:
                    await _download_onboard_logs(ex, log_dir, human)
                return res
        finally:
            if lines is not None:
                lines.close()

    try:
        if args.fast:
            from ..sim.in_process_fleet import in_process_fleet

            async with in_process_fleet(mp, ready_delay=args.ready_delay, firmware=args.firmware, seed=args.sim_seed,
                                        truth_dir=Path(args.truth_dir) if args.truth_dir else None,
                                        params=list(args.sim_param), gnss=conditions.gnss, wind=conditions.wind,
                                        battery_pct=conditions.battery_pct, refuse_params=list(args.sim_refuse_param),
                                        images_dir=Path(args.log) if args.log else None) as (cfg, fleet):
                signals_out["fleet"] = fleet
                res = await session(cfg, fleet)
        elif args.sim:
            async with simulated_fleet(mp, ready_delay=args.ready_delay, firmware=args.firmware, seed=args.sim_seed,
                                       truth_dir=Path(args.truth_dir) if args.truth_dir else None,
                                       params=list(args.sim_param), gnss=conditions.gnss, wind=conditions.wind,
                                       battery_pct=conditions.battery_pct, rtk_base=args.rtk_base,
                                       refuse_params=list(args.sim_refuse_param),
                                       images_dir=Path(args.log) if args.log else None) as (cfg, fleet):
                signals_out["fleet"] = fleet
                res = await session(cfg)
        else:
            res = await session(load_fleet(args.fleet))
    finally:
        sig.close()
    if args.json:
        emit_json({"kind": "result", "outcome": res.outcome, "exit_code": res.exit_code, "summary": res.summary})
    _print_result(res, mp, log_dir, out=sys.stderr if args.json else sys.stdout)
    return res.exit_code


def _interrupt_at(ex, sig: "_Signals", at_s: float) -> None:
    """``--interrupt-at T``: the operator's Ctrl-C (the first SIGINT, through the same handler)
    right after the setpoint tick at which the mission clock reached ``at_s`` (plan s): at the
    same point of the flight whether it runs in real time or fast."""

    def on_tick(clock: float) -> None:
        if clock >= at_s and ex.mission_t0 is not None:
            ex.tick_listeners.remove(on_tick)
            ex.log.event("interrupt_at", clock=clock, asked=at_s)
            sig._on_signal(signal.SIGINT)

    ex.tick_listeners.append(on_tick)


def _gcs_dies_at(ex, sig: "_Signals", fleet, at_s: float) -> None:
    """``--gcs-dies-at T`` (``--fast``): right after the setpoint tick at which the mission clock
    reached ``at_s`` (plan s) the GCS is cut off from every vehicle, as a killed process is
    (nothing more reaches a vehicle, no abort, no command), and the run leaves at once; the
    in-process vehicles fly on under their own failsafes until each is down and disarmed."""

    def on_tick(clock: float) -> None:
        if clock >= at_s and ex.mission_t0 is not None:
            ex.tick_listeners.remove(on_tick)
            ex.log.event("gcs_dies_at", clock=clock, asked=at_s)
            fleet.sever()
            sig.left_on = signal.SIGKILL
            sig.main_task.cancel()

    ex.tick_listeners.append(on_tick)


async def _download_onboard_logs(ex, log_dir, out) -> None:
    """After landing: each vehicle's newest on-board log into LOG/onboard/<vehicle>/."""
    from ..link.log_download import download_fleet_logs

    folder = (log_dir or Path(".")) / "onboard"

    def say(text: str) -> None:
        print(f"  {text}", file=out, flush=True)
        ex.log.event("log_download", text=text)

    results = await download_fleet_logs(ex.link, folder, last_only=True, say=say)
    for r in results:
        for f in r.files:
            print(f"  on-board log of {r.vehicle}: {f}", file=out, flush=True)
        if r.error:
            print(f"  WARNING: {r.error}", file=out, flush=True)
    ex.log.event("onboard_logs", files={r.vehicle: [str(f) for f in r.files] for r in results},
                 errors=[r.error for r in results if r.error])


def _left_at_once(signals_out: dict) -> int:
    """Say what happens to the vehicles when the run leaves at once; the exit code (128 + signal)."""
    from .common import EXIT_GCS_DIED, EXIT_SIGINT, EXIT_SIGTERM

    sig = signals_out.get("signals")
    fleet = signals_out.get("fleet")
    ex = sig.ex if sig else None
    airborne = bool(ex is not None and ex.airborne)
    if sig is not None and sig.left_on == signal.SIGKILL:
        print("the GCS died (--gcs-dies-at): the vehicles flew on under their own failsafes until they were down",
              file=sys.stderr)
        return EXIT_GCS_DIED
    if fleet is not None and fleet.detached:
        ids = ", ".join(str(s) for s in sorted(fleet.detached))
        print(f"left at once: simulated vehicle(s) {ids} fly on and land on their own GCS failsafe, then exit",
              file=sys.stderr)
    elif airborne:
        print("left at once: each vehicle's own GCS failsafe takes over", file=sys.stderr)
    else:
        print("left at once: nothing was airborne", file=sys.stderr)
    return EXIT_SIGTERM if sig is not None and sig.left_on == signal.SIGTERM else EXIT_SIGINT


def _run_loop(main, fast: bool):
    """``asyncio.run(main)``, or (``fast``) the same on a loop whose time is simulated
    (:func:`gcs.flight.flight_time.simulated_loop`, Unix time now at its 0)."""
    if not fast:
        return asyncio.run(main)
    import time

    from ..flight.flight_time import simulated_loop

    with asyncio.Runner(loop_factory=lambda: simulated_loop(time.time())) as runner:
        return runner.run(main)


def _cmd_run(args) -> int:
    from ..rtk.corrections import parse_source
    from ..link.mavsdk_runtime import exit_now_if_left_alive
    from .common import (EXIT_INFEASIBLE, BadInput, check_plan_arguments, check_sim_only, conditions_from,
                         print_refusal, refusals_from, resolve_plan, writable_dir)

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    check_plan_arguments(args, "--seed")
    conditions = conditions_from(args)
    faults = [parse_fault(s) for s in args.inject]
    if faults and not args.sim:
        raise BadInput("--inject needs --sim (faults go to simulated vehicles' control sockets)")
    check_sim_only(args, conditions)
    refusals_from(args)  # checked here, before anything starts; _run passes them on as they are
    if args.rtk:
        parse_source(args.rtk)  # a malformed source is bad input before anything starts
    writable_dir(args.log, "--log")
    writable_dir(args.truth_dir, "--truth-dir")
    fleet = load_fleet(args.fleet) if args.fleet else None  # bad fleet files are bad input, before anything flies
    if args.download_logs and args.log is None:
        raise BadInput("--download-logs puts the vehicles' logs in the --log folder: give --log DIR")
    if args.fast and not args.sim:
        raise BadInput("--fast flies the simulated fleet in this process on simulated time: it needs --sim")
    if args.gcs_dies_at is not None and not args.fast:
        raise BadInput("--gcs-dies-at cuts off the GCS of a run on simulated time: it needs --sim --fast (in real "
                       "time, kill the process)")
    if args.fast and (args.rtk_base or args.rtk or args.download_logs):
        raise BadInput("--fast has no simulated RTK base, corrections source or on-board log download (they are "
                       "the real-time run's): drop --fast, or drop --rtk-base/--rtk/--download-logs")
    if args.sim:
        check_base_faults(faults, args.rtk_base)  # a base fault without --rtk-base: said before the planning
    if args.sim and faults and args.plan is None:
        # a fault for a vehicle the mission has not is bad input now, not after the planning and
        # the return proof (seconds); a bundle's vehicles are counted once it is checked, below
        from planning.mission_files import load_mission

        check_fault_vehicles(faults, load_mission(args.mission).offsets.shape[0])
    human = sys.stderr if args.json else sys.stdout  # --json: stdout carries only JSON lines
    mp = resolve_plan(args, seed=args.seed, say=lambda text: print(text, file=human, flush=True))
    if args.sim:
        check_fault_vehicles(faults, mp.trajectories.n_uavs)
    if fleet is not None:
        fleet.check_formation(mp.trajectories.n_uavs, str(args.fleet))
    prov = mp.provenance
    print(f"planned {mp.mission.name}: {'feasible' if mp.feasible else 'INFEASIBLE'}, "
          f"{mp.trajectories.duration_s:.0f} s, {len(mp.trajectories.transitions)} transition(s), "
          f"plan digest {prov.short}", file=human, flush=True)
    if args.json:
        from ..runs.run_progress import emit_json

        emit_json({"kind": "planned", "mission": mp.mission.name, "feasible": mp.feasible,
                   "duration_s": mp.trajectories.duration_s, "plan_digest": prov.digest, "plan_source": prov.source,
                   "conditions": conditions.to_dict() if args.sim else None})
    if not mp.feasible:
        # refused before any vehicle is started, connected or configured (preflight would refuse it too)
        print_refusal(mp, "; nothing was started or sent to a vehicle")
        return EXIT_INFEASIBLE
    if args.fast:
        from ..runs.fast_flight import yield_cpu_to_real_time

        yield_cpu_to_real_time()  # simulated time waits for no one: real-time flights beside it go first
    signals_out: dict = {}
    try:
        code = _run_loop(_run(args, mp, faults, conditions, signals_out), args.fast)
    except asyncio.CancelledError:
        code = _left_at_once(signals_out)
    exit_now_if_left_alive(code)
    return code


def register(sub) -> None:
    from .common import add_flight_arguments, add_sim_run_arguments

    p = sub.add_parser("run", help="fly a mission headless (simulated fleet or a fleet file)")
    add_flight_arguments(p)
    add_sim_run_arguments(p)
    p.add_argument("--seed", type=int, default=None, help="override the mission's planner.seed (not with --plan)")
    p.add_argument("--firmware", choices=("4x", "solo"), default="4x", help="(--sim) the vehicles' firmware: 4x (ArduCopter 4.7) or solo (3DR Solos on OpenSolo 4, ArduCopter 4.0: all system id 1, MAVLink 1, the old parameter names, the fence by FENCE_POINT)")
    p.add_argument("--fast", action="store_true",
                   help="(--sim) fly the simulated fleet in this process on simulated time, as fast as the CPU "
                        "allows: the same GCS logic, reached through pymavlink instead of MAVSDK and UDP (no tlogs)")
    p.add_argument("--interrupt-at", type=float, default=None, metavar="T",
                   help="(rehearsals) as if the operator pressed Ctrl-C once when the mission clock reaches T s: "
                        "abort, hold, the mission's abort action; the same on real and simulated time")
    p.add_argument("--gcs-dies-at", type=float, default=None, metavar="T",
                   help="(--fast, rehearsals) as if the GCS were killed when the mission clock reaches T s: nothing "
                        "more reaches a vehicle, and they fly on under their own failsafes until down; exit 137")
    p.add_argument("--ready-delay", type=float, default=2.0, help="(--sim) simulated GPS/EKF warm-up, s")
    p.add_argument("--truth-dir", default=None, help="(--sim) folder for each vehicle's ground-truth CSV")
    p.add_argument("--download-logs", action="store_true",
                   help="after landing, download each vehicle's newest on-board log into LOG/onboard/")
    p.add_argument("--no-tlog", action="store_true",
                   help="do not write LOG/vehicle-<sysid>.tlog (every MAVLink packet to and from each UDP vehicle "
                        "connection, through a loopback relay)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--quiet", action="store_true", help="no progress lines while flying, only the final report")
    out.add_argument("--json", action="store_true",
                     help="one JSON object per line on stdout (the flight's events as logged, then the result); "
                          "the human report goes to stderr")
    p.set_defaults(func=_cmd_run)
