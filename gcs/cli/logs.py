"""``formation-gcs logs download --fleet F [--last] --out DIR``: every vehicle's own on-board
(DataFlash) logs, with a progress bar, each file retried on a flaky link.  Exit 0 when every
vehicle's logs came, 4 when one did not (named), 2 on bad input."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

from .common import EXIT_ABORTED, EXIT_OK, writable_dir


async def _download(args, fleet) -> int:
    from ..link.fleet_link import FleetLink
    from ..link.log_download import download_fleet_logs

    bar = None
    tasks: dict[tuple[str, int], object] = {}
    if sys.stdout.isatty():
        from rich.progress import BarColumn, Progress, TextColumn

        bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>5.1f} %"))
        bar.start()

    def progress(name: str, log_id: int, fraction: float) -> None:
        if bar is None:
            return
        key = (name, log_id)
        if key not in tasks:
            tasks[key] = bar.add_task(f"{name} log {log_id}", total=1.0)
        bar.update(tasks[key], completed=fraction)

    def say(text: str) -> None:
        (bar.console.print if bar is not None else print)(text)

    from planning.frames import LocalFrame

    link = FleetLink(fleet, LocalFrame(0.0, 0.0))  # no mission: the ENU positions are not used here
    try:
        async with link:
            missing = await link.wait_discovered(args.wait)
            if missing:
                say(f"not heard within {args.wait:.0f} s: sysid {', '.join(map(str, missing))}")
            results = await download_fleet_logs(link, args.out, last_only=args.last, on_progress=progress, say=say)
    finally:
        if bar is not None:
            bar.stop()
    bad = bool(missing)
    for r in results:
        for p in r.files:
            print(f"{r.vehicle}: {p} ({p.stat().st_size} bytes)")
        for p in r.skipped:
            print(f"{r.vehicle}: {p} already whole")
        if r.error:
            print(f"error: {r.error}", file=sys.stderr)
            bad = True
    return EXIT_ABORTED if bad else EXIT_OK


def _cmd_logs(args) -> int:
    from ..link.fleet_file import load_fleet
    from ..link.mavsdk_runtime import exit_now_if_left_alive

    fleet = load_fleet(args.fleet)
    writable_dir(args.out, "--out")
    code = asyncio.run(_download(args, fleet))
    exit_now_if_left_alive(code)
    return code


def register(sub) -> None:
    p = sub.add_parser("logs", help="the vehicles' own on-board logs")
    verbs = p.add_subparsers(dest="verb", required=True)
    d = verbs.add_parser("download", help="download every vehicle's DataFlash logs (MAVSDK log-files plugin)")
    d.add_argument("--fleet", type=Path, required=True, help="fleet file")
    d.add_argument("--out", type=Path, required=True, help="folder: OUT/<vehicle>/<id>.BIN")
    d.add_argument("--last", action="store_true", help="only each vehicle's newest log")
    d.add_argument("--wait", type=float, default=15.0, help="how long to wait for the vehicles, s")
    d.set_defaults(func=_cmd_logs)
