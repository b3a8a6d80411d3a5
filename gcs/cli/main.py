"""``formation-gcs`` command line: plan, sitl, run, tui, rehearse, report, photos, logs, site, keys.

Exit codes (:mod:`gcs.exit_codes`, listed in the help).
"""

from __future__ import annotations

import argparse
import sys

from planning.problems import MissionError
from ..sim.simulator import FaultSpecError

from ..rtk.corrections import CorrectionsError
from ..link.fleet_file import ConnectionOpenError
from . import keys, logs, photos, plan, rehearse, report, run, site, sitl, tui
from ..exit_codes import EXIT_BAD_INPUT, EXIT_SIGINT, exit_codes_text
from .common import BadInput


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("formation-gcs")
    except PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed)"


def _is_bad_bundle(exc: BaseException) -> bool:
    """A plan bundle that cannot be flown (:class:`gcs.plan.plan_bundle.PlanBundleError`), told
    without importing the planner: a command that fails before it loads a bundle (bad input,
    ``--help``) then starts in a fraction of the second the planner's numba kernels take to load."""
    bundle = sys.modules.get("gcs.plan.plan_bundle")
    return bundle is not None and isinstance(exc, bundle.PlanBundleError)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="formation-gcs", description=__doc__.split("Exit codes")[0].strip(),
                                 epilog="exit codes:\n" + exit_codes_text(),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"formation-gcs {_version()}")
    sub = ap.add_subparsers(dest="command", required=True)
    for mod in (plan, sitl, run, tui, rehearse, report, photos, logs, site, keys):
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
    except (MissionError, FaultSpecError, BadInput, CorrectionsError, ConnectionOpenError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:
        if not _is_bad_bundle(exc):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_SIGINT
