"""``formation-gcs sitl``: start a simulated (or ArduPilot SITL) fleet at a mission's start slots."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

from planning.mission_files import load_mission
from ..sim.simulator import check_base_faults, check_fault_vehicles, parse_fault
from ..sim.simulator import ArduPilotFleet, SimFleet, find_arducopter

from ..sim.fleet_launch import build_specs, scene_of, start_slot_homes


def _cmd_sitl(args) -> int:
    from ..sim.simulator import ConditionsError

    from .common import (EXIT_BAD_INPUT, EXIT_OK, BadInput, check_plan_arguments, conditions_from, refusals_from, resolve_plan,
                         writable_dir)

    check_plan_arguments(args)
    conditions = conditions_from(args)
    faults = [parse_fault(s) for s in args.inject]
    if args.mission is not None:
        mission = load_mission(args.mission)  # bad input before anything is planned
        check_fault_vehicles(faults, args.count or mission.offsets.shape[0])  # ... and so is a fault for no vehicle
    refusals = refusals_from(args)
    if refusals and args.ardupilot:
        raise BadInput("--sim-refuse-param is a simulated vehicle's option; ArduPilot SITL has none")
    truth_dir = writable_dir(args.truth_dir, "--truth-dir")
    if truth_dir is not None:
        truth_dir = truth_dir.resolve()  # the vehicles run in the project's folder, not the caller's
    mp = resolve_plan(args, say=lambda text: print(text, flush=True))
    mission = mp.mission
    check_fault_vehicles(faults, args.count or mp.trajectories.n_uavs)
    check_base_faults(faults, args.rtk_base and not args.ardupilot)
    homes = start_slot_homes(mission, args.count, mp=mp)
    sim_cards = truth_dir if not args.ardupilot else None  # a simulated fleet's cameras write beside the truth
    specs = build_specs(homes, base_port=args.base_port, truth_dir=truth_dir, images_dir=sim_cards)
    if args.ardupilot:
        binary = find_arducopter(args.ardupilot)
        if binary is None:
            print(f"error: --ardupilot {args.ardupilot!r} is not an executable arducopter binary", file=sys.stderr)
            return EXIT_BAD_INPUT
        if args.rtk_base:
            print("error: --rtk-base starts with the simulated fleet (ArduPilot SITL's own GPS reports RTK "
                  "fixed without one)", file=sys.stderr)
            return EXIT_BAD_INPUT
        try:
            fleet = ArduPilotFleet(specs, binary=binary, defaults=args.ardupilot_defaults, firmware=args.firmware,
                                   gnss=conditions.gnss, wind=conditions.wind, battery_pct=conditions.battery_pct)
        except (ValueError, ConditionsError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        for note in fleet.notes:
            print(f"note: {note}", flush=True)
        print("ArduPilot SITL conditions: " + ", ".join(f"{k} {v:g}" for k, v in fleet.sim_params.items())
              + f" (parameter files {fleet.param_file(specs[0]).parent.parent}/vehicle-N/formation.parm)", flush=True)
    else:
        f = mission.frame
        fleet = SimFleet(specs, firmware=args.firmware, ready_delay=args.ready_delay, faults=faults, seed=args.seed,
                         params=list(args.sim_param), gnss=conditions.gnss, wind=conditions.wind,
                         battery_pct=conditions.battery_pct, refuse_params=refusals,
                         rtk_base_at=(f.lat0, f.lon0, f.alt0) if args.rtk_base else None,
                         scene=scene_of(mission).write(sim_cards / "scene.json") if sim_cards is not None else None)
    stop = threading.Event()

    def on_signal(*_):
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    with fleet:
        for s in specs:
            print(f"vehicle {s.name}: sysid {s.sysid}, GCS URL udpin://127.0.0.1:{s.gcs_port}"
                  + (f", control 127.0.0.1:{s.control_port}" if s.control_port else ""), flush=True)
        # a vehicle whose GPS is out from power-on can never be ready (no fix, no EKF origin, no
        # home): the fleet file is written without waiting for it, as a field fleet would stand
        blind = frozenset(f.sysid for f in faults if f.kind == "gps-loss" and f.at_s <= args.ready_delay)
        for sysid in sorted(blind):
            print(f"note: vehicle {sysid}: GPS out from power-on (gps-loss fault): not waited for; it will "
                  "have no fix, no EKF origin and no home", flush=True)
        missing = fleet.wait_ready(args.ready_timeout, skip=blind)
        if missing:
            print(f"error: vehicles {missing} not ready after {args.ready_timeout:.0f} s", file=sys.stderr)
            for sysid in missing:
                for line in fleet.output[sysid][-5:]:
                    print(f"  [{sysid}] {line}", file=sys.stderr)
            return 1
        if getattr(fleet, "rtk_url", None):
            print(f"rtk base: NTRIP caster {fleet.rtk_url} (control 127.0.0.1:{fleet.rtk_control_port})", flush=True)
        if args.fleet_out:
            fleet.write_fleet_file(args.fleet_out)
            print(f"fleet file written: {args.fleet_out}", flush=True)
        print("all vehicles ready; Ctrl-C to stop", flush=True)
        while not stop.wait(0.5):
            dead = fleet.dead()
            if dead:
                print(f"error: vehicle process(es) ended: {dead}", file=sys.stderr)
                return 1
    print("fleet stopped", flush=True)
    return EXIT_OK


def register(sub) -> None:
    from .common import add_conditions_arguments, add_plan_arguments, add_positioning_arguments, add_refusal_argument

    p = sub.add_parser("sitl", help="start simulated (or ArduPilot SITL) vehicles at the mission's start slots")
    add_plan_arguments(p)
    p.add_argument("--count", type=int, default=None, help="number of vehicles (default: the formation's size)")
    p.add_argument("--fleet-out", type=Path, default=None, help="write the fleet file here once all are ready")
    p.add_argument("--inject", action="append", default=[], metavar="SPEC",
                   help="fault KIND:SYSID@T[+DURATION][,key=value…], T from launch; repeatable")
    p.add_argument("--firmware", choices=("4x", "solo"), default="4x", help="the vehicles' firmware: 4x (ArduCopter 4.7) or solo (3DR Solos on OpenSolo 4, ArduCopter 4.0: all system id 1, MAVLink 1, the old parameter names, the fence by FENCE_POINT)")
    p.add_argument("--ready-delay", type=float, default=5.0, help="simulated GPS/EKF warm-up, s (real: ~42 s)")
    p.add_argument("--ready-timeout", type=float, default=120.0)
    p.add_argument("--base-port", type=int, default=None, help="GCS ports base+1..base+N (default: free ports)")
    p.add_argument("--seed", type=int, default=0, help="the simulated vehicles' wind/GNSS noise seed")
    p.add_argument("--sim-param", action="append", default=[], metavar="NAME=VALUE",
                   help="simulated vehicles' parameter at boot, e.g. LAND_SPEED=150; repeatable")
    add_refusal_argument(p)
    p.add_argument("--truth-dir", default=None, help="folder for each vehicle's ground-truth CSV")
    p.add_argument("--ardupilot", default=None, metavar="PATH/arducopter", help="run real ArduPilot SITL instead")
    p.add_argument("--ardupilot-defaults", default=None, help="copter defaults file (default: from the ArduPilot tree)")
    add_positioning_arguments(p, flying=False)
    add_conditions_arguments(p)
    p.set_defaults(func=_cmd_sitl)
