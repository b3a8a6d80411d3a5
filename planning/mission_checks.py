"""The mission's rules that involve more than one field -- altitude band, speeds, formation
spacing, the inspection band and targets, structures within the workspace, the fence and the
staggered RTL heights (:func:`planning.fence.fence_problems`) -- and :func:`parse_mission`, which
validates a parsed YAML document against the schema (:mod:`planning.mission`) and then these
rules.  Every problem names the YAML field, the value and the rule broken (:class:`MissionError`).
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from pydantic import ValidationError

from .fence import fence_problems
from .mission import Mission, Point3
from .problems import MissionError, MissionProblem
from .site import SiteGeometry


def _semantic_problems(m: Mission) -> list[MissionProblem]:
    """Rules that involve more than one field."""
    p: list[MissionProblem] = []
    c = m.constraints
    if c.z_min >= c.z_max:
        p.append(MissionProblem(field="constraints.z_min", value=c.z_min,
                                rule=f"must be below constraints.z_max ({c.z_max})"))
    if c.d_com < 2 * c.r_q:
        p.append(MissionProblem(field="constraints.d_com", value=c.d_com,
                                rule=f"must be at least 2*constraints.r_q ({2 * c.r_q})"))
    if c.ground_speed > c.max_speed:
        p.append(MissionProblem(field="constraints.ground_speed", value=c.ground_speed,
                                rule=f"must not exceed constraints.max_speed ({c.max_speed})"))
    if m.inspection.d_min >= m.inspection.d_max:
        p.append(MissionProblem(field="inspection.d_min", value=m.inspection.d_min,
                                rule=f"must be below inspection.d_max ({m.inspection.d_max})"))
    if c.formation_safe_radius is not None and c.formation_safe_radius < m.formation_radius + c.r_q:
        p.append(MissionProblem(
            field="constraints.formation_safe_radius", value=c.formation_safe_radius,
            rule=f"must be at least r_F + r_Q = {m.formation_radius + c.r_q:.3f} m"))

    # formation: centroid at the origin, UAVs apart, within communication range
    off = m.offsets
    centroid = off.mean(axis=0)
    if np.linalg.norm(centroid) > 1e-6:
        p.append(MissionProblem(field="formation.offsets", value=[list(o) for o in off],
                                rule=f"must have their centroid at [0,0,0] (is {centroid.round(3).tolist()})"))
    for i, j in itertools.combinations(range(len(off)), 2):
        d = float(np.linalg.norm(off[i] - off[j]))
        if d < 2 * c.r_q:
            p.append(MissionProblem(field=f"formation.offsets[{j}]", value=list(off[j]),
                                    rule=f"is {d:.2f} m from UAV{i + 1}; must be at least 2*r_q = {2 * c.r_q} m"))
        if d > c.d_com:
            p.append(MissionProblem(field=f"formation.offsets[{j}]", value=list(off[j]),
                                    rule=f"is {d:.2f} m from UAV{i + 1}; must be within d_com = {c.d_com} m"))

    e0, e1, n0, n1 = m.workspace.bounds_enu()
    if e1 - e0 < 1 or n1 - n0 < 1:
        p.append(MissionProblem(field="workspace.corners", value=None,
                                rule="the rectangle must be at least 1 m on each side"))
    labels = m.labels
    for i, o in enumerate(m.obstacles):
        x, y = m.enu_xy(o)
        if labels.count(o.label) > 1 and labels.index(o.label) != i:
            p.append(MissionProblem(field=f"obstacles[{i}].label", value=o.label, rule="labels must be unique"))
        if not (e0 <= x <= e1 and n0 <= y <= n1):
            p.append(MissionProblem(
                field=f"obstacles[{i}]", value={"label": o.label, "east": round(float(x), 2), "north": round(float(y), 2)},
                rule=f"centre must lie inside the workspace (east {e0:.1f}..{e1:.1f}, north {n0:.1f}..{n1:.1f} m)"))

    site = m.site()
    p += _structure_problems(m, site, labels, (e0, e1, n0, n1))

    rs = m.formation_safe_radius
    for name in ("start", "goal"):
        pt: Point3 = getattr(m, name)
        x, y = m.enu_xy(pt)
        margin = m.formation_radius
        if not (e0 + margin <= x <= e1 - margin and n0 + margin <= y <= n1 - margin):
            p.append(MissionProblem(
                field=name, value={"east": round(float(x), 2), "north": round(float(y), 2)},
                rule=f"the whole formation (radius {margin:.2f} m) must fit inside the workspace"))
        if not (c.z_min <= pt.up <= c.z_max):
            p.append(MissionProblem(field=f"{name}.up", value=pt.up,
                                    rule=f"must lie in [z_min, z_max] = [{c.z_min}, {c.z_max}]"))
        for o in m.obstacles:
            ox, oy = m.enu_xy(o)
            d = math.hypot(x - ox, y - oy)
            if d < o.radius + rs and pt.up <= o.height + rs:
                p.append(MissionProblem(
                    field=name, value={"east": round(float(x), 2), "north": round(float(y), 2)},
                    rule=f"is inside obstacle {o.label!r}'s safe radius ({d:.2f} m from its centre, "
                         f"needs {o.radius + rs:.2f} m)"))
        for st in site.structures:
            d = float(st.surface_distance(np.array([x, y, pt.up])))
            if d < rs:
                p.append(MissionProblem(
                    field=name, value={"east": round(float(x), 2), "north": round(float(y), 2), "up": pt.up},
                    rule=f"is {d:.2f} m from structure {st.label!r} ({st.shape}); the formation needs its safe "
                         f"radius {rs:.2f} m"))

    x = m.execution
    tallest = max([o.height for o in m.obstacles] + [st.top for st in m.structures], default=0.0)
    if x.rtl_altitude < max(tallest, c.z_max) + 2.0:
        p.append(MissionProblem(field="execution.rtl_altitude", value=x.rtl_altitude,
                                rule=f"must clear the tallest obstacle and z_max by 2 m (at least "
                                     f"{max(tallest, c.z_max) + 2.0:.1f} m): returns fly straight home at it"))
    if x.tracking_abort <= x.tracking_tolerance:
        p.append(MissionProblem(field="execution.tracking_abort", value=x.tracking_abort,
                                rule=f"must exceed execution.tracking_tolerance ({x.tracking_tolerance})"))
    if x.battery_critical_pct >= x.battery_reserve_pct:
        p.append(MissionProblem(field="execution.battery_critical_pct", value=x.battery_critical_pct,
                                rule=f"must be below execution.battery_reserve_pct ({x.battery_reserve_pct})"))

    p += _inspection_problems(m, labels)

    p += [MissionProblem(field=f, value=v, rule=r) for f, v, r in fence_problems(m)]

    for gi, g in enumerate(m.reconfiguration.gaps):
        for lbl in g.between:
            if lbl not in labels:
                p.append(MissionProblem(field=f"reconfiguration.gaps[{gi}]", value=lbl,
                                        rule=f"names no obstacle (known: {', '.join(labels)})"))
        for lbl in g.between:
            st = next((x for x in m.structures if x.label == lbl), None)
            if st is not None and st.shape == "slab":
                p.append(MissionProblem(field=f"reconfiguration.gaps[{gi}].between", value=lbl,
                                        rule=f"is an overhead slab (base {st.base:g} m): a gap is flown between two "
                                             "obstacles standing on the ground; the path passes under a slab anyway"))
        if g.between[0] == g.between[1]:
            p.append(MissionProblem(field=f"reconfiguration.gaps[{gi}].between", value=list(g.between),
                                    rule="must name two different obstacles"))
    return p


def _inspection_problems(m: Mission, labels: list[str]) -> list[MissionProblem]:
    """The surfaces to photograph exist, their bands lie on them, and pictures have room."""
    p: list[MissionProblem] = []
    insp = m.inspection
    if insp.d_min < insp.d_max and insp.d_min + 2 * insp.standoff_margin >= insp.d_max:
        p.append(MissionProblem(field="inspection.standoff_margin", value=insp.standoff_margin,
                                rule=f"leaves no standoff for pictures: d_min + 2 x margin must stay below d_max "
                                     f"({insp.d_min:g} + 2 x {insp.standoff_margin:g} >= {insp.d_max:g} m)"))
    site = None
    for where, _gi, t in m.inspect_targets():
        if t.surface not in labels:
            p.append(MissionProblem(field=f"{where}.surface", value=t.surface,
                                    rule=f"names no obstacle or structure of the site (known: {', '.join(labels)})"))
            continue
        site = site or m.site()
        solid = site.solids[m.obstacle_index(t.surface)]
        if t.heights is not None and (t.heights[0] >= solid.top or t.heights[1] <= solid.base):
            p.append(MissionProblem(field=f"{where}.heights", value=list(t.heights),
                                    rule=f"lies off {t.surface!r}, whose walls run from {solid.base:g} to "
                                         f"{solid.top:g} m"))
        if t.faces is not None:
            if solid.shape == "cylinder":
                p.append(MissionProblem(field=f"{where}.faces", value=t.faces,
                                        rule=f"{t.surface!r} is a cylinder: choose its side with bearings_deg"))
            else:
                n = len(solid.edges)
                bad = [f for f in t.faces if f >= n]
                if bad:
                    p.append(MissionProblem(field=f"{where}.faces", value=t.faces,
                                            rule=f"{t.surface!r} has walls 0..{n - 1} (wall k from footprint "
                                                 "vertex k to k + 1)"))
    return p


def _structure_problems(m: Mission, site: SiteGeometry, labels: list[str], bounds) -> list[MissionProblem]:
    """Structures: unique labels, a simple polygon footprint of some area, inside the workspace."""
    from shapely.validation import explain_validity

    e0, e1, n0, n1 = bounds
    out = []
    kc = len(m.obstacles)
    for i, st in enumerate(m.structures):
        where = f"structures[{i}]"
        if labels.index(st.label) != kc + i:
            out.append(MissionProblem(field=f"{where}.label", value=st.label,
                                      rule="labels must be unique among obstacles and structures"))
        xy = np.array([m.enu_xy(v) for v in st.footprint])
        poly = site.solids[kc + i].polygon
        if not poly.is_valid or poly.area < 0.01:
            why = explain_validity(poly) if not poly.is_valid else f"area {poly.area:.3f} m^2"
            out.append(MissionProblem(field=f"{where}.footprint", value=xy.round(2).tolist(),
                                      rule=f"must be a simple polygon of at least 0.01 m^2 ({why})"))
        bad = [k for k, (x, y) in enumerate(xy) if not (e0 <= x <= e1 and n0 <= y <= n1)]
        if bad:
            k = bad[0]
            out.append(MissionProblem(
                field=f"{where}.footprint[{k}]", value={"east": round(float(xy[k, 0]), 2), "north": round(float(xy[k, 1]), 2)},
                rule=f"must lie inside the workspace (east {e0:.1f}..{e1:.1f}, north {n0:.1f}..{n1:.1f} m)"))
    return out


def _format_loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "<root>"


def parse_mission(data: Any, source: str = "<mission>") -> Mission:
    """Validate an already-parsed YAML document and return the :class:`Mission`.

    Raises :class:`MissionError` listing every problem (field, value, rule).
    """
    if not isinstance(data, dict):
        raise MissionError(source, [MissionProblem(field="<root>", value=type(data).__name__,
                                                   rule="a mission must be a YAML mapping")])
    try:
        m = Mission.model_validate(data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            loc = tuple(x for x in err["loc"] if not (isinstance(x, str) and x.startswith("function-")))
            rule = err["msg"]
            if err["type"] == "extra_forbidden":
                rule = "unknown key (check spelling; see missions/README.md for the schema)"
            problems.append(MissionProblem(field=_format_loc(loc), value=err.get("input"), rule=rule))
        raise MissionError(source, problems) from None
    problems = _semantic_problems(m)
    if problems:
        raise MissionError(source, problems)
    return m
