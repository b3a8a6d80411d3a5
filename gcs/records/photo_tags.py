"""The cameras' image files and the flight's photo log: each file matched to its logged picture
(:mod:`gcs.records.photo_match`, by capture time) and, for ``formation-gcs photos tag``, the log's
position and attitude written into its EXIF.

A flight log (``run --log L``) has ``photos.csv`` (a row a triggered picture) and, in its
``session`` event, the fleet's vehicles; a simulated vehicle's entry names its camera's card
(``images``: the folder its pictures were written to).  Image files are JPEGs whose EXIF has
DateTimeOriginal (the camera's clock), as a GoPro writes them (``GOPR0001.JPG`` ...).

What is written into a matched file's EXIF (piexif; the image data is not re-encoded): the GPS
block (WGS-84 latitude, longitude, altitude above mean sea level, the trigger's UTC date and time,
the heading the vehicle reported as GPSImgDirection (true), its reported horizontal accuracy as
GPSHPositioningError, and GPSDifferential for an RTK fix), ImageDescription (surface, vehicle,
picture), and UserComment: a JSON object of the vehicle, picture, surface, roll / pitch / yaw
(deg), the gimbal pitch asked (deg), the fix type and the planned standoff (m), GSD (mm/px) and
incidence (deg).  XMP is not written.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from fractions import Fraction
from pathlib import Path

from .photo_match import TimeMatch, match_times

TOL_SUBSEC_S = 0.35   # s: a file with sub-second times is its picture within this of the trigger (shutter lag)
TOL_WHOLE_S = 1.1     # s: a file timed to the second only
IMAGES_CSV = "images.csv"
IMAGE_SUFFIXES = (".jpg", ".jpeg")


class PhotoTagError(ValueError):
    """A log or image folder that cannot be matched; the message names it and what is wrong."""


@dataclass(frozen=True)
class ImageFile:
    path: Path
    camera_t: float   # capture time by the camera's clock (epoch s, its EXIF read as UTC)
    subsec: bool      # the time has a fraction of a second (SubSecTimeOriginal)


@dataclass
class CardMatch:
    """One vehicle's card matched to its logged pictures."""

    sysid: int
    folder: Path
    match: TimeMatch
    images: list[ImageFile]
    rows: list[dict]                 # its confirmed pictures in photos.csv, in trigger order

    @property
    def pairs(self) -> list[tuple[ImageFile, dict]]:
        return [(self.images[i], self.rows[j]) for i, j in self.match.pairs]

    @property
    def unmatched_images(self) -> list[Path]:
        used = {i for i, _ in self.match.pairs}
        return [im.path for k, im in enumerate(self.images) if k not in used]

    @property
    def unmatched_rows(self) -> list[dict]:
        used = {j for _, j in self.match.pairs}
        return [r for k, r in enumerate(self.rows) if k not in used]


def read_image(path: Path) -> ImageFile:
    import piexif

    try:
        exif = piexif.load(str(path))
    except Exception as exc:  # piexif raises ValueError / struct.error / InvalidImageDataError
        raise PhotoTagError(f"{path}: no EXIF could be read ({exc})") from None
    e = exif.get("Exif", {})
    raw = e.get(piexif.ExifIFD.DateTimeOriginal) or exif.get("0th", {}).get(piexif.ImageIFD.DateTime)
    if not raw:
        raise PhotoTagError(f"{path}: its EXIF has no DateTimeOriginal (capture time)")
    try:
        t = datetime.strptime(raw.decode().strip("\x00 "), "%Y:%m:%d %H:%M:%S").replace(tzinfo=timezone.utc).timestamp()
    except ValueError:
        raise PhotoTagError(f"{path}: DateTimeOriginal {raw!r} is not YYYY:MM:DD HH:MM:SS") from None
    sub = e.get(piexif.ExifIFD.SubSecTimeOriginal)
    digits = sub.decode().strip("\x00 ") if sub else ""
    if digits.isdigit():
        t += int(digits) / 10 ** len(digits)
    return ImageFile(Path(path), t, digits.isdigit())


def _number(p: Path) -> int:
    m = re.search(r"(\d+)$", p.stem)
    return int(m.group(1)) if m else 0


def read_images(folder: Path) -> list[ImageFile]:
    """Every JPEG in ``folder`` (and its subfolders, as a card's DCIM/100GOPRO), in capture order
    (ties: the file's number)."""
    files = [p for p in Path(folder).rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    images = [read_image(p) for p in files]
    return sorted(images, key=lambda im: (im.camera_t, _number(im.path), im.path.name))


def session_vehicles(log_dir: Path) -> list[dict]:
    """The fleet's vehicles as the flight's ``session`` event names them (name, sysid, images...)."""
    path = Path(log_dir) / "events.jsonl"
    if not path.is_file():
        return []
    with open(path) as fh:  # the session is the log's first event: read no further than it
        for line in fh:
            try:
                e = json.loads(line)
            except json.JSONDecodeError:
                continue
            if e.get("kind") == "session":
                return list(e.get("vehicles", []))
    return []


def confirmed_rows(log_dir: Path) -> dict[int, list[dict]]:
    """sysid -> its confirmed pictures in the log's photos.csv, in trigger order."""
    path = Path(log_dir) / "photos.csv"
    if not path.is_file():
        raise PhotoTagError(f"{log_dir}: no photos.csv (a --log folder of a flight that took pictures)")
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("confirmed") == "1"]
    out: dict[int, list[dict]] = {}
    for r in sorted(rows, key=lambda r: float(r["triggered_t"])):
        out.setdefault(int(r["vehicle"]), []).append(r)
    return out


def match_card(sysid: int, folder: Path, rows: list[dict]) -> CardMatch:
    images = read_images(folder)
    tol = TOL_SUBSEC_S if images and all(im.subsec for im in images) else TOL_WHOLE_S
    m = match_times([im.camera_t for im in images], [float(r["triggered_t"]) for r in rows], tol)
    return CardMatch(sysid, Path(folder), m, images, rows)


def card_folders(log_dir: Path, cards: Path | None = None, vehicle: str | None = None) -> dict[int, Path]:
    """sysid -> the folder of that vehicle's images.  With ``cards``: that folder is one vehicle's
    card when ``vehicle`` (its name or sysid) is given, else it holds a folder a vehicle, named for
    the vehicle (its name, ``camera-N`` or ``N``, N its sysid).  Without: the simulated cards the
    session names."""
    vehicles = session_vehicles(log_dir)
    if cards is None:
        return {int(v["sysid"]): Path(v["images"]) for v in vehicles if v.get("images") and Path(v["images"]).is_dir()}
    cards = Path(cards)
    if not cards.is_dir():
        raise PhotoTagError(f"{cards}: not a folder of images")
    if vehicle is not None:
        for v in vehicles:
            if vehicle in (str(v.get("name")), str(v.get("sysid"))):
                return {int(v["sysid"]): cards}
        names = ", ".join(f"{v.get('name')} (sysid {v.get('sysid')})" for v in vehicles) or "none in the log"
        raise PhotoTagError(f"--vehicle {vehicle}: not a vehicle of this flight ({names})")
    out = {}
    for v in vehicles:
        for name in (str(v.get("name")), f"camera-{v['sysid']}", str(v["sysid"])):
            if (cards / name).is_dir():
                out[int(v["sysid"])] = cards / name
                break
    if not out:
        names = ", ".join(str(v.get("name")) for v in vehicles)
        raise PhotoTagError(f"{cards}: no folder named for a vehicle of this flight ({names}, or camera-N / N); "
                            "give --vehicle NAME for one vehicle's card")
    return out


def match_log(log_dir: Path, cards: Path | None = None, vehicle: str | None = None) -> list[CardMatch]:
    """Every vehicle's card (:func:`card_folders`) matched to its confirmed pictures."""
    rows = confirmed_rows(log_dir)
    return [match_card(s, f, rows.get(s, [])) for s, f in sorted(card_folders(log_dir, cards, vehicle).items())]


def _dms(deg: float) -> tuple[tuple[int, int], ...]:
    deg = abs(deg)
    d = int(deg)
    m = int((deg - d) * 60)
    s = Fraction((deg - d - m / 60) * 3600).limit_denominator(100000)
    return ((d, 1), (m, 1), (s.numerator, s.denominator))


def _rational(x: float, den: int = 1000) -> tuple[int, int]:
    return (int(round(abs(x) * den)), den)


def _f(row: dict, key: str) -> float:
    try:
        return float(row.get(key, ""))
    except ValueError:
        return math.nan


def gps_ifd(row: dict) -> dict:
    """The EXIF GPS block of a photos.csv row (WGS-84; altitude AMSL)."""
    import piexif

    G = piexif.GPSIFD
    lat, lon, alt = _f(row, "lat"), _f(row, "lon"), _f(row, "alt_msl_m")
    when = datetime.fromtimestamp(float(row["triggered_t"]), tz=timezone.utc)
    gps = {G.GPSVersionID: (2, 3, 0, 0), G.GPSMapDatum: b"WGS-84", G.GPSMeasureMode: b"3",
           G.GPSLatitudeRef: b"N" if lat >= 0 else b"S", G.GPSLatitude: _dms(lat),
           G.GPSLongitudeRef: b"E" if lon >= 0 else b"W", G.GPSLongitude: _dms(lon),
           G.GPSDateStamp: when.strftime("%Y:%m:%d").encode(),
           G.GPSTimeStamp: ((when.hour, 1), (when.minute, 1), _rational(when.second + when.microsecond / 1e6))}
    if math.isfinite(alt):
        gps[G.GPSAltitudeRef] = 0 if alt >= 0 else 1
        gps[G.GPSAltitude] = _rational(alt)
    yaw = _f(row, "yaw_deg")
    if math.isfinite(yaw):
        gps[G.GPSImgDirectionRef] = b"T"
        gps[G.GPSImgDirection] = _rational(yaw % 360.0, 100)
    h_acc = _f(row, "h_acc_m")
    if math.isfinite(h_acc):
        gps[G.GPSHPositioningError] = _rational(h_acc)
    fix = int(_f(row, "fix_type")) if math.isfinite(_f(row, "fix_type")) else -1
    if fix >= 0:
        gps[G.GPSDifferential] = 1 if fix >= 4 else 0
    return gps


def tag_image(path: Path, row: dict, label: str = "") -> None:
    """Write ``row``'s position and attitude into the EXIF of the JPEG at ``path`` (in place)."""
    import piexif
    import piexif.helper

    exif = piexif.load(str(path))
    exif["GPS"] = gps_ifd(row)
    who = label or f"vehicle {row['vehicle']}"
    exif["0th"][piexif.ImageIFD.ImageDescription] = (
        f"{row.get('surface') or 'no surface'}: picture {row['number']} of UAV {row['uav']} ({who})").encode()
    comment = {"vehicle": int(row["vehicle"]), "uav": int(row["uav"]), "picture": int(row["number"]),
               "surface": row.get("surface", ""), "roll_deg": _f(row, "roll_deg"), "pitch_deg": _f(row, "pitch_deg"),
               "yaw_deg": _f(row, "yaw_deg"), "gimbal_pitch_deg": _f(row, "gimbal_pitch_asked_deg"),
               "fix_type": int(_f(row, "fix_type")) if math.isfinite(_f(row, "fix_type")) else None,
               "h_acc_m": _f(row, "h_acc_m"), "standoff_m": _f(row, "planned_standoff_m"),
               "gsd_mm_px": _f(row, "planned_gsd_mm"), "incidence_deg": _f(row, "planned_incidence_deg")}
    comment = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in comment.items()}
    exif["Exif"][piexif.ExifIFD.UserComment] = piexif.helper.UserComment.dump(json.dumps(comment), encoding="ascii")
    exif.pop("thumbnail", None)
    exif["1st"] = {}
    piexif.insert(piexif.dump(exif), str(path))


def write_images_csv(log_dir: Path, cards: list[CardMatch]) -> Path:
    """``images.csv`` in the log: a row a matched file (vehicle, uav, picture, surface, file,
    camera time, residual s), which the report's contact sheet reads."""
    path = Path(log_dir) / IMAGES_CSV
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["vehicle", "uav", "number", "surface", "file", "camera_t", "residual_s"])
        for c in cards:
            for im, row in c.pairs:
                w.writerow([row["vehicle"], row["uav"], row["number"], row.get("surface", ""), str(im.path.resolve()),
                            f"{im.camera_t:.3f}", f"{im.camera_t - c.match.offset_s - float(row['triggered_t']):+.3f}"])
    return path


def tag_log(log_dir: Path, cards: Path | None = None, vehicle: str | None = None) -> list[CardMatch]:
    """Match every card to the log and tag every matched file; ``images.csv`` written."""
    names = {int(v["sysid"]): str(v.get("name", "")) for v in session_vehicles(log_dir)}
    matched = match_log(log_dir, cards, vehicle)
    for c in matched:
        for im, row in c.pairs:
            tag_image(im.path, row, names.get(c.sysid, ""))
    write_images_csv(log_dir, matched)
    return matched


def read_gps(path: Path) -> tuple[float, float, float] | None:
    """(lat, lon deg, alt m AMSL) from a JPEG's EXIF GPS block, or None."""
    import piexif

    gps = piexif.load(str(path)).get("GPS", {})
    G = piexif.GPSIFD
    if G.GPSLatitude not in gps:
        return None

    def deg(v):
        return sum(n / d / 60 ** k for k, (n, d) in enumerate(v))

    lat = deg(gps[G.GPSLatitude]) * (-1 if gps.get(G.GPSLatitudeRef) == b"S" else 1)
    lon = deg(gps[G.GPSLongitude]) * (-1 if gps.get(G.GPSLongitudeRef) == b"W" else 1)
    a = gps.get(G.GPSAltitude)
    alt = a[0] / a[1] * (-1 if gps.get(G.GPSAltitudeRef) == 1 else 1) if a else math.nan
    return lat, lon, alt


__all__ = ["PhotoTagError", "ImageFile", "CardMatch", "read_image", "read_images", "match_card", "match_log",
           "card_folders", "tag_image", "tag_log", "read_gps", "write_images_csv", "session_vehicles",
           "confirmed_rows", "gps_ifd", "IMAGES_CSV"]
