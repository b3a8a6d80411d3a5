"""``formation-gcs`` command line: plan, sitl, run, tui.

Exit codes: 0 success, 2 bad input (mission or arguments), 3 plan infeasible, 4 mission aborted,
5 preflight refused.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from planning.mission import MissionError, load_mission
from sitl.faults import FaultSpecError

from .corrections import CorrectionsError

EXIT_OK, EXIT_BAD_INPUT, EXIT_INFEASIBLE, EXIT_ABORTED, EXIT_PREFLIGHT = 0, 2, 3, 4, 5
EXIT_SIGINT, EXIT_SIGTERM = 130, 143  # left at once on a second signal (128 + signal number)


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


def _cmd_plan(args) -> int:
    from .mission_plan import plan_mission
    from .plan_output import write_outputs

    mission = load_mission(args.mission)
    writable_dir(args.out, "--out")
    mp = plan_mission(mission, seed=args.seed)
    files = write_outputs(mp, Path(args.out), plots=not args.no_plots)
    p = mp.plan
    print(f"mission {mission.name}: {'FEASIBLE' if mp.feasible else 'INFEASIBLE'}")
    print(f"  θ-PSO: {mission.planner.particles} particles x {mission.planner.iterations} iterations, "
          f"{p.layout.dimension} dimensions, planning time {p.planning_time_s:.3f} s")
    print("  cost J = {:.3f} (J1 {:.2f} m, J2 {:.3g}, J3 {:.3g} m, JR {:.2f} m)".format(
        p.cost, p.terms["J1"], p.terms["J2"], p.terms["J3"], p.terms["JR"]))
    for g in p.layout.gaps:
        print(f"  IWP {'-'.join(g.labels)} at ENU ({g.iwp[0]:.2f}, {g.iwp[1]:.2f}) m, gap {g.width:.2f} m, "
              f"shape {g.shape.kind}")
    for tr in mp.trajectories.transitions:
        print(f"  transition {tr.shape.kind}: t1 {tr.t1:.2f} s, t2 {tr.t2:.2f} s, t3 {tr.t3:.2f} s, t4 {tr.t4:.2f} s")
    c = mp.check
    print(f"  trajectories: min separation {c.min_separation_m:.2f} m, max pair distance {c.max_pair_distance_m:.2f} m, "
          f"min obstacle clearance {c.min_obstacle_clearance_m:.2f} m, altitude {c.altitude_range_m[0]:.2f}-"
          f"{c.altitude_range_m[1]:.2f} m, max speed {c.max_speed_mps:.2f} m/s")
    rp = mp.return_proof
    pair, clear = rp.worst_pair, rp.worst_clearance
    print(f"  return proven from {rp.abort_points} abort points: RTL heights {', '.join(f'{h:g}' for h in rp.heights)} m, "
          f"FS_GCS_TIMEOUT {', '.join(f'{t:g}' for t in rp.fs_gcs_timeouts)} s; worst pair {rp.worst_pair_m:.2f} m "
          f"(UAV{pair['uavs'][0]} & UAV{pair['uavs'][1]}, {pair['scenario']} at t {pair['t_abort']:.1f} s; limit "
          f"{rp.pair_limit_m:.2f} m), worst obstacle clearance {rp.worst_clearance_m:.2f} m "
          f"(UAV{clear['uav']}, {clear['obstacle']!r}; limit {rp.obstacle_limit_m:.2f} m)" if pair and clear else
          f"  return proven from {rp.abort_points} abort points")
    for w in rp.warnings[:5]:
        print(f"  WARNING (one vehicle's link lost): {w}")
    for note in p.problem.notes:
        print(f"  note: {note}")
    if not mp.feasible:
        print("REFUSED: the plan breaks the mission's constraints:", file=sys.stderr)
        for r in mp.reasons[:50]:
            print(f"  - {r}", file=sys.stderr)
    print(f"  wrote {len(files)} files to {args.out}")
    return EXIT_OK if mp.feasible else EXIT_INFEASIBLE


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="formation-gcs", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan a mission and write plan/report/trajectories/plots")
    p.add_argument("mission", type=Path)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--seed", type=int, default=None, help="override the mission's planner.seed")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=_cmd_plan)
    _register_optional(sub)
    return ap


def add_flight_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments every flying front end takes: mission, --sim | --fleet, logs, preflight wait."""
    p.add_argument("mission", type=Path)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--sim", action="store_true", help="fly the simulated fleet, started at the start slots")
    src.add_argument("--fleet", type=Path, help="fleet file (name, sysid, url, slot of each vehicle)")
    p.add_argument("--log", type=Path, default=None, help="folder for events.jsonl, telemetry-<sysid>.csv, summary.json")
    p.add_argument("--preflight-wait", type=float, default=60.0, help="how long preflight waits for readiness, s")
    p.add_argument("--sim-param", action="append", default=[], metavar="NAME=VALUE",
                   help="(--sim) vehicle parameter at boot, e.g. LAND_SPEED=150; repeatable")
    add_positioning_arguments(p, flying=True)


def add_positioning_arguments(p: argparse.ArgumentParser, flying: bool) -> None:
    """GNSS receivers of the simulated fleet, its simulated RTK base, and (flying) the RTK source."""
    from sitl.gnss import GNSS_CLASSES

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


def _register_optional(sub) -> None:
    """Subcommands whose modules land with later capabilities register themselves here."""
    for modname in ("gcs.sitl_cli", "gcs.run_cli", "gcs.tui_cli"):
        try:
            mod = __import__(modname, fromlist=["register"])
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue
        mod.register(sub)


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # argparse: 2 on bad arguments, 0 on --help
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except (MissionError, FaultSpecError, BadInput, CorrectionsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # ``python -m gcs.cli``: run the one gcs.cli module the subcommands import (not this __main__
    # copy), so the exception classes they raise are the ones main() catches
    from gcs.cli import main as _main

    sys.exit(_main())
