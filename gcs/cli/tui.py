"""``formation-gcs tui``: the field terminal UI."""

from __future__ import annotations

from pathlib import Path


def _cmd_tui(args) -> int:
    from planning.mission_files import load_mission

    from ..link.fleet_file import load_fleet
    from ..sim.simulator import check_base_faults, check_fault_vehicles, parse_fault
    from ..tui import make_app
    from .common import (BadInput, check_plan_arguments, check_sim_only, conditions_from, refusals_from, resolve_plan,
                         writable_dir)

    check_plan_arguments(args)
    conditions = conditions_from(args)
    check_sim_only(args, conditions)
    faults = [parse_fault(s) for s in args.inject]
    if faults and not args.sim:
        raise BadInput("--inject needs --sim (faults go to simulated vehicles' control sockets)")
    check_base_faults(faults, args.rtk_base)
    plan = None
    if args.plan is not None:
        plan = resolve_plan(args)  # a bundle that cannot be flown is bad input (exit 2), before the UI opens
        check_fault_vehicles(faults, plan.trajectories.n_uavs)
    else:
        # a bad mission file is bad input (exit 2), before the UI opens; so is a fault for a vehicle it has not
        check_fault_vehicles(faults, load_mission(args.mission).offsets.shape[0])
    if args.rehearsals is not None and not Path(args.rehearsals).is_dir():
        raise BadInput(f"--rehearsals {args.rehearsals}: no such folder")
    fleet = load_fleet(args.fleet) if args.fleet else None  # a bad fleet file is bad input (exit 2)
    writable_dir(args.log, "--log")
    if args.rtk:
        from ..rtk.corrections import parse_source

        parse_source(args.rtk)  # a malformed --rtk is bad input (exit 2), before the UI opens
    app = make_app(args.mission, fleet=fleet, sim=args.sim, log_dir=Path(args.log) if args.log else None,
                   sim_params=args.sim_param, refresh_hz=args.refresh_hz, preflight_wait=args.preflight_wait,
                   positioning={"rtk_base": args.rtk_base, "rtk": args.rtk,
                                "refuse_params": refusals_from(args)}, plan=plan, bundle=args.plan,
                   replan=args.replan, conditions=conditions, rehearsals=args.rehearsals, sim_seed=args.sim_seed,
                   faults=faults)
    app.run()
    from ..exit_codes import EXIT_LEFT_ARMED, EXIT_OK

    return EXIT_LEFT_ARMED if app.session.left_armed else EXIT_OK


def register(sub) -> None:
    from .common import add_flight_arguments, add_sim_run_arguments

    p = sub.add_parser("tui", help="the field terminal UI (plan, preflight, fly, watch, abort)")
    add_flight_arguments(p)
    add_sim_run_arguments(p)
    p.add_argument("--refresh-hz", type=float, default=10.0, help="panel refresh rate (at most 10)")
    p.add_argument("--rehearsals", type=Path, default=None, metavar="DIR",
                   help="folder with rehearsals (formation-gcs rehearse --out): shows whether this plan was rehearsed")
    p.set_defaults(func=_cmd_tui)
