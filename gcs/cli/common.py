"""What every front end of the command line shares: exit codes, the bad-input error, checks of
output folders, and the arguments of the flying commands."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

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
