"""``formation-gcs site export MISSION [-o FILE]``: a mission's site (workspace, obstacles,
structures) as GeoJSON, to check in a GIS or to start a survey from; a mission flies such a file
directly as its ``site:`` (``site: survey.geojson``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from planning.geojson import site_to_geojson
from planning.mission_files import load_mission

from .common import EXIT_OK, BadInput


def _cmd_export(args) -> int:
    m = load_mission(args.mission)
    text = json.dumps(site_to_geojson(m), indent=1) + "\n"
    if args.out is None:
        sys.stdout.write(text)
        return EXIT_OK
    try:
        args.out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BadInput(f"site export: cannot write {args.out}: {exc.strerror}") from None
    print(f"wrote {args.out} ({len(m.obstacles)} cylinders, {len(m.structures)} structures, WGS-84)")
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("site", help="a mission's site as GeoJSON")
    verbs = p.add_subparsers(dest="verb", required=True)
    e = verbs.add_parser("export", help="write the workspace, obstacles and structures as a GeoJSON FeatureCollection")
    e.add_argument("mission", type=Path, help="a mission file (its site: file is read too)")
    e.add_argument("-o", "--out", type=Path, default=None, help="GeoJSON file to write (default: standard output)")
    e.set_defaults(func=_cmd_export)
