"""What every front end of the command line shares: exit codes, the bad-input error, checks of
output folders, and the arguments of the flying commands."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..exit_codes import (EXIT_ABORTED, EXIT_BAD_INPUT, EXIT_INFEASIBLE, EXIT_OK,  # noqa: F401 - the CLI's names
                          EXIT_GCS_DIED, EXIT_PREFLIGHT, EXIT_SIGINT, EXIT_SIGTERM)


class BadInput(ValueError):
    """A command-line value that cannot be used; the message names the option and the value."""


def writable_dir(path: Path | str | None, option: str) -> Path | None:
    """``path`` as a folder this process can write into, created if need be (BadInput if not).

    Checked before anything starts, so that a log folder that cannot be written is found at
    once, not after the vehicles have flown."""
    if path is None:
        return None
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise BadInput(f"{option} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise BadInput(f"{option} {path}: cannot be written ({exc.strerror})") from None
    return path


def add_flight_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments every flying front end takes: mission or plan bundle, --sim | --fleet, logs,
    preflight wait."""
    add_plan_arguments(p)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--sim", action="store_true", help="fly the simulated fleet, started at the start slots")
    src.add_argument("--fleet", type=Path, help="fleet file (name, sysid, url, slot of each vehicle)")
    p.add_argument("--log", type=Path, default=None, help="folder for events.jsonl, telemetry-<sysid>.csv, summary.json")
    p.add_argument("--preflight-wait", type=float, default=60.0, help="how long preflight waits for readiness, s")
    p.add_argument("--sim-param", action="append", default=[], metavar="NAME=VALUE",
                   help="(--sim) vehicle parameter at boot, e.g. LAND_SPEED=150; repeatable")
    add_refusal_argument(p)
    add_positioning_arguments(p, flying=True)
    add_conditions_arguments(p)


def add_sim_run_arguments(p: argparse.ArgumentParser) -> None:
    """``--inject`` and ``--sim-seed``: the simulated fleet's faults and noise seed, as ``run``
    and ``tui`` take them (a rehearsal's replay commands give both)."""
    p.add_argument("--inject", action="append", default=[], metavar="SPEC",
                   help="(--sim) fault KIND:SYSID@T[+DURATION][,key=value…], T on the mission clock; repeatable")
    p.add_argument("--sim-seed", type=int, default=0, help="(--sim) wind/GPS noise seed")


def add_refusal_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sim-refuse-param", action="append", default=[], metavar="SYSID:NAME[=VALUE]",
                   help="(simulated fleet) vehicle SYSID denies every write of parameter NAME (or only writes of "
                        "VALUE), as ArduPilot does one it will not set (\"Param write denied\"), e.g. 2:FENCE_ENABLE "
                        "or 2:FS_GCS_ENABLE=7; repeatable")


def refusals_from(args) -> list[str]:
    """--sim-refuse-param, checked (BadInput); it needs the simulated fleet."""
    from ..sim.simulator import parse_refusals

    items = list(getattr(args, "sim_refuse_param", []) or [])
    if items and not getattr(args, "sim", True):
        raise BadInput("--sim-refuse-param sets up the simulated fleet: it needs --sim")
    try:
        parse_refusals(items)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    return items


def add_positioning_arguments(p: argparse.ArgumentParser, flying: bool) -> None:
    """GNSS receivers of the simulated fleet, its simulated RTK base, and (flying) the RTK source."""
    from ..sim.simulator import GNSS_CLASSES

    p.add_argument("--gnss", choices=GNSS_CLASSES, default="ideal",
                   help="(simulated fleet) receiver class: ideal (default; what ArduPilot SITL reports), "
                        "standalone (a Solo's u-blox, ~1.2 m), dgps (~0.7 m), rtk (RTK float/fixed while "
                        "corrections arrive)")
    p.add_argument("--rtk-base", action="store_true",
                   help="(simulated fleet) also start a simulated RTK base with a local NTRIP caster")
    if flying:
        p.add_argument("--rtk", default=None, metavar="SOURCE",
                       help="RTK corrections to every vehicle: ntrip://[USER:PASS@]HOST[:PORT]/MOUNT, tcp:HOST:PORT, "
                            "serial:DEVICE[:BAUD] or file:PATH (default: the fleet file's rtk:)")


def add_plan_arguments(p: argparse.ArgumentParser) -> None:
    """What to fly: a mission file (planned here) or an approved plan bundle (--plan DIR)."""
    p.add_argument("mission", type=Path, nargs="?", default=None, help="mission file (planned at start), or --plan DIR")
    p.add_argument("--plan", type=Path, default=None, metavar="DIR",
                   help="fly this plan bundle (written by: formation-gcs plan MISSION --out DIR), checked first")
    p.add_argument("--replan", action="store_true",
                   help="with --plan: plan afresh from the bundle's mission file as it is now, and fly that")


def check_plan_arguments(args, seed_option: str | None = None) -> None:
    """A mission file or --plan DIR, not both, not neither (BadInput)."""
    if (args.mission is None) == (args.plan is None):
        raise BadInput("give a mission file or --plan DIR (a bundle written by formation-gcs plan), one of the two")
    if args.replan and args.plan is None:
        raise BadInput("--replan goes with --plan DIR")
    if seed_option and args.plan is not None and getattr(args, "seed", None) is not None:
        raise BadInput(f"{seed_option} with --plan: the bundle was planned with its own seed (plan it again "
                       "with --seed to change it)")


def resolve_plan(args, *, seed: int | None = None, say=print):
    """The plan the command flies (a :class:`gcs.plan.mission_plan.MissionPlan` with its provenance):
    the bundle of --plan (checked; PlanBundleError is bad input), or the mission file planned now."""
    from ..plan.plan_bundle import load_bundle, plan_file

    if args.plan is not None:
        mp = load_bundle(args.plan, replan=args.replan)
        prov = mp.provenance
        if prov.replaced:
            say(f"--replan: planned afresh from {prov.inputs['mission']['path']} (digest {prov.short}); "
                f"the bundle {args.plan} (digest {prov.replaced[:12]}) is not what flies")
        else:
            say(f"plan bundle {args.plan}: checked, digest {prov.short}")
        return mp
    return plan_file(args.mission, seed=seed)


def print_refusal(mp, what: str = "", limit: int = 50) -> None:
    """An infeasible plan's refusal on stderr: the headline, then each violation (at most
    ``limit``) naming the UAV, time, position and rule; ``what`` ends the headline (what is
    not done because of it)."""
    print(f"REFUSED: the plan breaks the mission's constraints{what}:", file=sys.stderr)
    for r in mp.reasons[:limit]:
        print(f"  - {r}", file=sys.stderr)
    if len(mp.reasons) > limit:
        print(f"  ... and {len(mp.reasons) - limit} more", file=sys.stderr)


def add_conditions_arguments(p: argparse.ArgumentParser) -> None:
    """The day's wind and battery (the GNSS class is in :func:`add_positioning_arguments`)."""
    p.add_argument("--wind", default=None, metavar="SPEED[@FROM][,gust=G][,turb=T]",
                   help="(simulated fleet, ArduPilot SITL) the day's wind: mean m/s, the compass direction it blows "
                        "from, the peak speed in gusts, turbulence 1 sigma m/s; e.g. 5@270,gust=8")
    p.add_argument("--battery", default=None, metavar="PCT",
                   help="(simulated fleet) every vehicle's charge at take-off, percent (default 100)")


def conditions_from(args):
    """The :class:`sitl.conditions.Conditions` the arguments give (BadInput if they cannot be)."""
    from ..sim.simulator import Conditions, ConditionsError

    try:
        return Conditions.parse(args.wind, args.gnss, args.battery)
    except ConditionsError as exc:
        raise BadInput(str(exc)) from None


def check_sim_only(args, conditions) -> None:
    """The simulated fleet's own options need --sim (BadInput)."""
    from ..sim.simulator import Conditions

    if not args.sim and (args.rtk_base or conditions != Conditions()):
        raise BadInput("--rtk-base, --gnss, --wind and --battery set up the simulated fleet: they need --sim")
