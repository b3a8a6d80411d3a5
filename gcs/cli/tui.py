"""``formation-gcs tui``: the field terminal UI."""

from __future__ import annotations

from pathlib import Path


def _cmd_tui(args) -> int:
    from planning.mission import load_mission

    from .common import writable_dir
    from ..fleet_file import load_fleet
    from ..tui import make_app

    load_mission(args.mission)  # a bad mission file is bad input (exit 2), before the UI opens
    fleet = load_fleet(args.fleet) if args.fleet else None  # a bad fleet file is bad input (exit 2)
    writable_dir(args.log, "--log")
    if args.rtk:
        from ..corrections import parse_source

        parse_source(args.rtk)  # a malformed --rtk is bad input (exit 2), before the UI opens
    app = make_app(args.mission, fleet=fleet, sim=args.sim, log_dir=Path(args.log) if args.log else None,
                   sim_params=args.sim_param, refresh_hz=args.refresh_hz, preflight_wait=args.preflight_wait,
                   positioning={"gnss": args.gnss, "rtk_base": args.rtk_base, "rtk": args.rtk})
    app.run()
    return 0


def register(sub) -> None:
    from .common import add_flight_arguments

    p = sub.add_parser("tui", help="the field terminal UI (plan, preflight, fly, watch, abort)")
    add_flight_arguments(p)
    p.add_argument("--refresh-hz", type=float, default=10.0, help="panel refresh rate (at most 10)")
    p.set_defaults(func=_cmd_tui)
