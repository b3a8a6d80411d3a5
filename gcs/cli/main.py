"""``formation-gcs`` command line: plan, sitl, run, tui, rehearse, report, logs, site, keys.

Exit codes: 0 success, 2 bad input (mission or arguments), 3 plan infeasible, 4 mission aborted,
5 preflight refused.
"""

from __future__ import annotations

import argparse
import sys

from planning.mission import MissionError
from sitl.faults import FaultSpecError

from ..corrections import CorrectionsError
from ..fleet_link import ConnectionOpenError
from ..plan_bundle import PlanBundleError
from . import keys, logs, plan, rehearse, report, run, site, sitl, tui
from .common import EXIT_BAD_INPUT, BadInput


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="formation-gcs", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    for mod in (plan, sitl, run, tui, rehearse, report, logs, site, keys):
        mod.register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # argparse: 2 on bad arguments, 0 on --help
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except (MissionError, FaultSpecError, BadInput, CorrectionsError, PlanBundleError, ConnectionOpenError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
