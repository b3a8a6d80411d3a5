"""The report's contact sheet: every matched picture of a flight as a thumbnail, a sheet a surface.

Each thumbnail is captioned with the UAV and picture number, the vehicle, and the planned
standoff (m) and GSD (mm/px); pictures are in UAV then picture order.  Pillow composes the sheet;
the pictures come from the log's ``images.csv`` (``photos tag``) or, for a simulated flight, the
cards its vehicles wrote (:mod:`gcs.records.photo_tags`).
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

from .photo_tags import IMAGES_CSV, PhotoTagError, match_log

THUMB = (200, 150)   # px, a thumbnail
CAPTION_PX = 30
COLUMNS = 6


def flight_pictures(log_dir: Path) -> list[tuple[Path, dict]]:
    """(image file, its photos.csv row) of every picture of the flight whose file is known."""
    log_dir = Path(log_dir)
    photos = log_dir / "photos.csv"
    if not photos.is_file():
        return []
    with open(photos, newline="") as fh:
        rows = {(r["vehicle"], r["uav"], r["number"]): r for r in csv.DictReader(fh) if r.get("confirmed") == "1"}
    listed = log_dir / IMAGES_CSV
    if listed.is_file():
        with open(listed, newline="") as fh:
            return [(Path(r["file"]), rows[k]) for r in csv.DictReader(fh)
                    if (k := (r["vehicle"], r["uav"], r["number"])) in rows and Path(r["file"]).is_file()]
    try:
        return [(im.path, row) for c in match_log(log_dir) for im, row in c.pairs]
    except PhotoTagError:
        return []


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", text) or "surface"


def write_contact_sheets(log_dir: Path, out: Path) -> list[tuple[str, Path, int]]:
    """``contact_sheet_<surface>.jpg`` in ``out`` for every surface with pictures: (surface,
    path, pictures on it)."""
    from PIL import Image, ImageDraw, ImageFont

    by_surface: dict[str, list[tuple[Path, dict]]] = {}
    for path, row in flight_pictures(log_dir):
        by_surface.setdefault(row.get("surface") or "none", []).append((path, row))
    font = ImageFont.load_default(size=12)
    written = []
    for surface, items in sorted(by_surface.items()):
        items.sort(key=lambda it: (int(it[1]["uav"]), int(it[1]["number"])))
        rows = (len(items) + COLUMNS - 1) // COLUMNS
        w, h = THUMB
        sheet = Image.new("RGB", (COLUMNS * w, rows * (h + CAPTION_PX)), "white")
        draw = ImageDraw.Draw(sheet)
        for k, (path, row) in enumerate(items):
            x, y = (k % COLUMNS) * w, (k // COLUMNS) * (h + CAPTION_PX)
            with Image.open(path) as im:
                im.thumbnail(THUMB)
                sheet.paste(im, (x, y))
            draw.text((x + 3, y + h + 1), f"UAV{row['uav']} #{row['number']} (vehicle {row['vehicle']})",
                      fill="black", font=font)
            draw.text((x + 3, y + h + 15), f"{float(row['planned_standoff_m']):.1f} m, "
                                           f"{float(row['planned_gsd_mm']):.2f} mm/px", fill="black", font=font)
        path = Path(out) / f"contact_sheet_{_slug(surface)}.jpg"
        sheet.save(path, "JPEG", quality=85)
        written.append((surface, path, len(items)))
    return written


__all__ = ["flight_pictures", "write_contact_sheets"]
