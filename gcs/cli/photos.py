"""``formation-gcs photos tag LOGDIR CARDS [--vehicle V]``: the pictures downloaded from the
cameras matched to the flight's photo log by capture time, and each matched file's position and
attitude written into its EXIF (:mod:`gcs.records.photo_tags`).  Exit 0 when every confirmed picture of
the log found its file, 4 when some did not (named), 2 on bad input."""

from __future__ import annotations

from pathlib import Path

from .common import EXIT_ABORTED, EXIT_OK, BadInput


def _cmd_tag(args) -> int:
    from ..records.photo_tags import PhotoTagError, tag_log

    if not Path(args.logdir).is_dir():
        raise BadInput(f"photos tag {args.logdir}: no such folder")
    try:
        cards = tag_log(Path(args.logdir), Path(args.cards), args.vehicle)
    except PhotoTagError as exc:
        raise BadInput(str(exc)) from None
    short = False
    for c in cards:
        print(f"vehicle {c.sysid} ({c.folder}): {len(c.match.pairs)} of {len(c.rows)} logged pictures tagged "
              f"from {len(c.images)} files; camera clock {c.match.offset_s:+.2f} s from the GCS's, "
              f"worst residual {c.match.worst_s:.2f} s")
        for p in c.unmatched_images:
            print(f"  not in the log: {p}")
        for r in c.unmatched_rows:
            short = True
            print(f"  no file for picture {r['number']} of UAV {r['uav']} ({r.get('surface')}, triggered "
                  f"{float(r['triggered_t']):.1f})")
    print(f"wrote {Path(args.logdir) / 'images.csv'}")
    return EXIT_ABORTED if short else EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("photos", help="the cameras' pictures and the flight's photo log")
    psub = p.add_subparsers(dest="photos_command", required=True)
    t = psub.add_parser("tag", help="write each picture's position and attitude from the log into its EXIF")
    t.add_argument("logdir", type=Path, help="the flight's --log folder (its photos.csv)")
    t.add_argument("cards", type=Path, help="the downloaded pictures: a folder a vehicle (named for it, camera-N "
                                            "or N), or one vehicle's with --vehicle")
    t.add_argument("--vehicle", default=None, help="CARDS is this vehicle's (its name or sysid)")
    t.set_defaults(func=_cmd_tag)
