"""``formation-gcs report LOGDIR [--out DIR]``: the figures and HTML page of a flight (or of every
run of a rehearsal folder) from its logs."""

from __future__ import annotations

from pathlib import Path

from .common import EXIT_OK, BadInput, writable_dir


def _cmd_report(args) -> int:
    from ..records.flight_report import ReportError, report_flight, report_rehearsal

    folder = Path(args.logdir)
    if not folder.is_dir():
        raise BadInput(f"report {folder}: no such folder")
    out = writable_dir(args.out or folder / "report", "--out")
    try:
        if (folder / "rehearsal.json").is_file():
            files = report_rehearsal(folder, out)
        else:
            files = report_flight(folder, out)
    except ReportError as exc:
        raise BadInput(str(exc)) from None
    for p in files:
        if p.suffix == ".html":
            print(f"report {p}")
    print(f"wrote {len(files)} files to {out}")
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("report", help="figures and an HTML page of a flight (or a rehearsal) from its logs")
    p.add_argument("logdir", type=Path, help="a --log folder of run/tui, or a rehearse --out folder")
    p.add_argument("--out", type=Path, default=None, help="where to write (default: LOGDIR/report)")
    p.set_defaults(func=_cmd_report)
