"""Reading a mission: its YAML file (``yaml.safe_load``) and the site file it names (``site:``,
YAML or GeoJSON), merged and then validated (:func:`planning.mission_checks.parse_mission`).
The only file I/O in :mod:`planning`; a file that cannot be read or parsed is a
:class:`MissionError` naming the file and where in it.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from .geojson import site_from_geojson
from .mission import Mission
from .mission_checks import parse_mission
from .problems import MissionError, MissionProblem


def load_mission(path: str | Path, *, site_path: str | Path | None = None) -> Mission:
    """Read and validate a mission YAML file (``yaml.safe_load``).  ``site_path`` reads the site
    from that file instead of the one the mission's ``site:`` names (a plan bundle's copy)."""
    path = Path(path)
    data = load_yaml_file(path)
    if isinstance(data, dict) and "site" in data:
        data = _merge_site(path, data, Path(site_path) if site_path is not None else None)
    return parse_mission(data, source=str(path))


def site_file(path: str | Path) -> Path | None:
    """The site file a mission file names (``site:``, relative to the mission), or None."""
    path = Path(path)
    data = load_yaml_file(path)
    if not isinstance(data, dict) or "site" not in data:
        return None
    return _site_path(path, data["site"])


def _site_path(path: Path, site_ref) -> Path:
    if not isinstance(site_ref, str):
        raise MissionError(str(path), [MissionProblem(field="site", value=site_ref,
                                                      rule="must be the path of a site file")])
    return path.parent / site_ref


SITE_KEYS = ("workspace", "obstacles", "structures")


def _merge_site(path: Path, data: dict, site_path: Path | None = None) -> dict:
    """Resolve ``site: FILE`` (relative to the mission): the site file gives ``workspace``,
    ``obstacles`` and ``structures``, which the mission itself must then not repeat.  A
    ``.geojson`` (or ``.json``) site file is read as GeoJSON (:mod:`planning.geojson`)."""
    site_ref = data["site"]
    named = _site_path(path, site_ref)  # also checks that site: is a path
    site_at = site_path if site_path is not None else named
    if site_at.suffix.lower() in (".geojson", ".json"):
        site = site_from_geojson(load_yaml_file(site_at, "GeoJSON site"), str(site_at))
    else:
        site = load_yaml_file(site_at)
    problems = []
    if not isinstance(site, dict):
        problems.append(MissionProblem(field="site", value=site_ref, rule="the site file must be a YAML mapping"))
        site = {}
    for k in site:
        if k not in SITE_KEYS + ("description",):
            problems.append(MissionProblem(field=f"site:{k}", value=k,
                                           rule="unknown key in site file (allowed: workspace, obstacles, structures, "
                                                "description)"))
    for k in SITE_KEYS:
        if k in data and k in site:
            problems.append(MissionProblem(field=k, value="(both)", rule=f"is given by the site file {site_ref!r}; remove it from the mission"))
    if problems:
        raise MissionError(str(path), problems)
    merged = {k: v for k, v in data.items() if k != "site"}
    for k in SITE_KEYS:
        if k in site:
            merged[k] = site[k]
    return merged


def load_yaml_file(path: Path, kind: str = "mission"):
    """``yaml.safe_load`` a file, turning I/O, encoding and syntax errors into :class:`MissionError`
    (``kind`` says what the file is meant to be, for the message)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise MissionError(str(path), [MissionProblem(
            field="<file>", value=None,
            rule=f"is not a text file (byte 0x{exc.object[exc.start]:02x} at offset {exc.start} is not UTF-8)")],
            kind) from None
    except OSError as exc:
        raise MissionError(str(path), [MissionProblem(field="<file>", value=None,
                                                      rule=f"cannot be read: {exc.strerror}")], kind) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "<file>"
        raise MissionError(str(path), [MissionProblem(field=where, value=None,
                                                      rule=f"is not valid YAML: {getattr(exc, 'problem', exc)}")],
                           kind) from None
