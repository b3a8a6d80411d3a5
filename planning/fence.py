"""The on-vehicle fence of a mission (ArduCopter AC_Fence): what preflight uploads to every
vehicle, and how far inside it the plan stays.

* The inclusion polygon is the workspace rectangle shrunk by ``execution.fence.margin`` on every
  side (ENU metres, then WGS-84 for the upload, 1e-7 degree as the firmware stores it).
* FENCE_MARGIN is the same margin: the plan must keep every UAV at least that far inside the
  polygon (so a UAV that tracks its plan within the margin never breaches), and below
  FENCE_ALT_MAX - FENCE_MARGIN.
* FENCE_ALT_MAX (m above home) must leave room for the staggered RTL heights: ArduCopter lowers
  an RTL's return altitude to FENCE_ALT_MAX - FENCE_MARGIN (mode_rtl.cpp, compute_return_target),
  which would bring the slots back to one height.  By default it is the higher of z_max and the
  highest RTL height, plus the margin and :data:`CLIMB_ROOM_M` for the climb's overshoot.
* FENCE_TYPE is 5 (maximum altitude + polygon); FENCE_ACTION 1 (RTL, LAND where RTL cannot be
  flown) or 2 (LAND) as the mission says.

The return home is a straight line at the RTL height between two points inside the polygon;
the polygon is convex (a rectangle), so the return never leaves it.  Pure functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

if TYPE_CHECKING:  # the mission's own checks call fence_problems: the model is only read here
    from .mission import Mission

CLIMB_ROOM_M = 1.0     # m between the highest RTL height and FENCE_ALT_MAX - FENCE_MARGIN
TYPE_ALT_MAX_POLYGON = 5  # FENCE_TYPE bits: 1 maximum altitude, 4 polygon
ACTIONS = {"rtl": 1, "land": 2}  # FENCE_ACTION values
ACTION_NAMES = {0: "report only", 1: "RTL (LAND if RTL is not possible)", 2: "LAND", 3: "SmartRTL or RTL or LAND",
                4: "BRAKE or LAND", 5: "SmartRTL or LAND"}


@dataclass(frozen=True)
class FencePlan:
    """The fence every vehicle of the mission holds.

    ``polygon_enu``: (K, 2) east, north of the vertices (m, mission ENU), counter-clockwise;
    ``polygon_geo``: the same as (lat, lon) degrees; ``alt_max_m``, ``margin_m`` in metres."""

    polygon_enu: np.ndarray
    polygon_geo: tuple[tuple[float, float], ...]
    alt_max_m: float
    margin_m: float
    action: int
    fence_type: int = TYPE_ALT_MAX_POLYGON

    @property
    def shape(self) -> Polygon:
        return Polygon(self.polygon_enu)

    def params(self) -> list[tuple[str, float]]:
        """The FENCE_* parameters, in the order to set them (FENCE_ENABLE last: the fence goes
        live only once the polygon and its limits are in place)."""
        return [("FENCE_TYPE", float(self.fence_type)), ("FENCE_ACTION", float(self.action)),
                ("FENCE_ALT_MAX", self.alt_max_m), ("FENCE_MARGIN", self.margin_m), ("FENCE_ENABLE", 1.0)]

    def describe(self) -> str:
        return (f"inclusion polygon of {len(self.polygon_geo)} vertices ({self.margin_m:g} m inside the workspace), "
                f"FENCE_ALT_MAX {self.alt_max_m:g} m, FENCE_MARGIN {self.margin_m:g} m, FENCE_ACTION {self.action} "
                f"({ACTION_NAMES.get(self.action, '?')})")

    def to_dict(self) -> dict:
        return {"polygon_enu": np.round(self.polygon_enu, 3).tolist(), "polygon_geo": [list(p) for p in self.polygon_geo],
                "alt_max_m": self.alt_max_m, "margin_m": self.margin_m, "action": self.action,
                "fence_type": self.fence_type}


def staggered_heights(m: Mission, n: int) -> np.ndarray:
    """The N staggered RTL heights (m above home), lowest first: ``execution.rtl_altitude`` and
    ``rtl_altitude_step`` more for each next slot."""
    return m.execution.rtl_altitude + m.execution.rtl_altitude_step * np.arange(n)


def highest_return_m(m: Mission) -> float:
    """The highest staggered RTL height of the mission's formation (m above home)."""
    return float(staggered_heights(m, len(m.formation.offsets)).max())


def default_alt_max(m: Mission) -> float:
    """FENCE_ALT_MAX when the mission gives none (m above home)."""
    return max(m.constraints.z_max, highest_return_m(m)) + m.execution.fence.margin + CLIMB_ROOM_M


def fence_problems(m: Mission) -> list[tuple[str, object, str]]:
    """(field, value, rule) of every reason the mission's fence cannot be set as written."""
    f = m.execution.fence
    if not f.enabled:
        return []
    out = []
    e0, e1, n0, n1 = m.workspace.bounds_enu()
    if min(e1 - e0, n1 - n0) <= 4 * f.margin:
        out.append(("execution.fence.margin", f.margin, f"leaves no room: the workspace is {e1 - e0:.1f} x "
                    f"{n1 - n0:.1f} m and the plan must stay 2 x margin inside each side"))
    need = max(m.constraints.z_max, highest_return_m(m)) + f.margin
    if f.alt_max is not None and f.alt_max < need:
        out.append(("execution.fence.alt_max", f.alt_max,
                    f"must be at least {need:g} m: the highest RTL height / z_max ({need - f.margin:g} m) plus "
                    f"FENCE_MARGIN ({f.margin:g} m); ArduCopter lowers an RTL to FENCE_ALT_MAX - FENCE_MARGIN"))
    return out


def fence_for(m: Mission) -> FencePlan | None:
    """The fence of the mission, or None when ``execution.fence.enabled`` is false."""
    f = m.execution.fence
    if not f.enabled:
        return None
    e0, e1, n0, n1 = m.workspace.bounds_enu()
    inner = box(e0, n0, e1, n1).buffer(-f.margin, join_style="mitre")
    xy = np.asarray(shapely.get_coordinates(orient(inner, sign=1.0)))[:-1]  # counter-clockwise, not closed
    lat, lon, _ = m.frame.to_geodetic(xy[:, 0], xy[:, 1], np.zeros(len(xy)))
    geo = tuple((round(float(a), 7), round(float(b), 7)) for a, b in zip(np.atleast_1d(lat), np.atleast_1d(lon)))
    return FencePlan(xy, geo, float(f.alt_max if f.alt_max is not None else default_alt_max(m)), float(f.margin),
                     ACTIONS[f.action])


def inside_distance(fence: FencePlan, east: np.ndarray, north: np.ndarray) -> np.ndarray:
    """Signed horizontal distance (m) of points to the fence boundary: positive inside."""
    poly = fence.shape
    d = shapely.distance(poly.exterior, shapely.points(east, north))
    return np.where(shapely.contains_xy(poly, east, north), d, -d)
