"""A site as GeoJSON (RFC 7946: WGS-84, coordinates [longitude, latitude]) and back.

A site's FeatureCollection holds:

- the workspace: a Polygon feature with ``"role": "workspace"`` (its bounding box gives the two
  corners) and optionally ``"origin": {"lat", "lon", "alt"}``, the ENU origin;
- each cylinder: a Point with ``label``, ``kind``, ``radius`` (m) and ``height`` (m);
- each structure: a Polygon (outer ring only) with ``label``, ``kind``, ``shape`` ("prism" or
  "slab"; default: "slab" when ``base`` > 0, else "prism"), ``base`` (m, default 0) and ``top``
  (m; ``height`` is taken for it when ``top`` is absent).

Heights are metres above the ENU origin, as in the mission file; a third coordinate, if any, is
ignored.  :func:`site_from_geojson` gives the site in the mission file's own schema (points as
lat/lon), so the mission model validates it like any other site; every problem names the feature
and property.  Pure: the file is read by :mod:`planning.mission`'s loader.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .problems import MissionError, MissionProblem

if TYPE_CHECKING:  # the mission's loader calls site_from_geojson: the model is only read here
    from .mission import Mission

CYLINDER_KINDS = ("pier", "pole", "light_pole", "power_pole", "tree", "other")


def site_to_geojson(m: Mission) -> dict:
    """The mission's workspace, obstacles and structures as a GeoJSON FeatureCollection."""
    f = m.frame
    ws = m.workspace
    lats = sorted(c.lat for c in ws.corners)
    lons = sorted(c.lon for c in ws.corners)
    ring = [[lons[0], lats[0]], [lons[1], lats[0]], [lons[1], lats[1]], [lons[0], lats[1]], [lons[0], lats[0]]]
    props: dict[str, Any] = {"role": "workspace"}
    if ws.origin is not None:
        props["origin"] = {"lat": ws.origin.lat, "lon": ws.origin.lon, "alt": ws.origin.alt}
    features = [{"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [ring]}}]

    def lonlat(p) -> list[float]:
        e, n = m.enu_xy(p)
        lat, lon, _ = f.to_geodetic(float(e), float(n), 0.0)
        return [float(lon), float(lat)]

    for o in m.obstacles:
        features.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": lonlat(o)},
                         "properties": {"label": o.label, "kind": o.kind, "shape": "cylinder", "radius": o.radius,
                                        "height": o.height}})
    for s in m.structures:
        pts = [lonlat(v) for v in s.footprint]
        features.append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [pts + [pts[0]]]},
                         "properties": {"label": s.label, "kind": s.kind, "shape": s.shape, "base": s.base,
                                        "top": s.top}})
    return {"type": "FeatureCollection", "features": features}


def site_from_geojson(data: Any, source: str = "<geojson>") -> dict:
    """A site dict (``workspace``, ``obstacles``, ``structures``; mission-file schema) from a
    GeoJSON FeatureCollection.  Raises :class:`MissionError` naming each bad feature."""
    problems: list[MissionProblem] = []

    def bad(field: str, value, rule: str) -> None:
        problems.append(MissionProblem(field=field, value=value, rule=rule))

    if not isinstance(data, dict) or data.get("type") != "FeatureCollection" or not isinstance(data.get("features"), list):
        raise MissionError(source, [MissionProblem(field="<root>", value=None if not isinstance(data, dict) else data.get("type"),
                                                   rule="a GeoJSON site must be a FeatureCollection with a features list")],
                           "GeoJSON site")
    site: dict[str, Any] = {"obstacles": [], "structures": []}
    for i, feat in enumerate(data["features"]):
        where = f"features[{i}]"
        geom = feat.get("geometry") if isinstance(feat, dict) else None
        props = feat.get("properties") or {} if isinstance(feat, dict) else {}
        if not isinstance(geom, dict) or not isinstance(props, dict):
            bad(where, None, "must be a Feature with a geometry and properties")
            continue
        kind = geom.get("type")
        coords = geom.get("coordinates")
        label = props.get("label", props.get("name", props.get("id")))
        try:
            if props.get("role") == "workspace":
                ring = _outer_ring(coords, f"{where}.geometry", bad)
                if ring is None:
                    continue
                lons = [p[0] for p in ring]
                lats = [p[1] for p in ring]
                site["workspace"] = {"corners": [{"lat": min(lats), "lon": min(lons)}, {"lat": max(lats), "lon": max(lons)}]}
                if "origin" in props:
                    site["workspace"]["origin"] = props["origin"]
            elif kind == "Point":
                lon, lat = _lonlat(coords)
                entry = {"label": None if label is None else str(label), "kind": props.get("kind", "other"),
                         "lat": lat, "lon": lon, "radius": props.get("radius"), "height": props.get("height", props.get("top"))}
                if entry["kind"] not in CYLINDER_KINDS:
                    bad(f"{where}.properties.kind", entry["kind"], f"a Point is a cylinder: kind must be one of {', '.join(CYLINDER_KINDS)}")
                    continue
                site["obstacles"].append(entry)
            elif kind == "Polygon":
                ring = _outer_ring(coords, f"{where}.geometry", bad)
                if ring is None:
                    continue
                base = props.get("base", 0.0)
                top = props.get("top", props.get("height"))
                shape = props.get("shape") or ("slab" if isinstance(base, (int, float)) and base > 0 else "prism")
                site["structures"].append({"label": None if label is None else str(label), "kind": props.get("kind", "other"),
                                           "shape": shape, "base": base, "top": top,
                                           "footprint": [{"lat": p[1], "lon": p[0]} for p in ring[:-1]]})
            else:
                bad(f"{where}.geometry.type", kind, "must be Point (a cylinder) or Polygon (a prism, a slab or the workspace)")
        except (TypeError, ValueError, IndexError):
            bad(f"{where}.geometry.coordinates", coords, "must be [longitude, latitude] numbers (a Point) or a list "
                                                         "of such rings (a Polygon)")
    if "workspace" not in site:
        bad("features", None, 'no workspace: add a Polygon feature with "role": "workspace"')
    if problems:
        raise MissionError(source, problems, "GeoJSON site")
    return site


def _lonlat(p) -> tuple[float, float]:
    lon, lat = float(p[0]), float(p[1])
    return lon, lat


def _outer_ring(coords, field: str, bad) -> list[tuple[float, float]] | None:
    """The closed outer ring of a Polygon's coordinates as (lon, lat); refuses holes."""
    if not isinstance(coords, list) or not coords:
        raise ValueError("no rings")
    if len(coords) > 1:
        bad(field, f"{len(coords) - 1} hole(s)", "footprints with holes are not supported: split the structure into "
                                                  "simple polygons")
        return None
    ring = [_lonlat(p) for p in coords[0]]
    if len(ring) < 4 or ring[0] != ring[-1]:
        bad(field, len(ring), "a Polygon ring must be closed (first point = last point) with at least 3 corners")
        return None
    return ring
