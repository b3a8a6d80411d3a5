"""The polygon fence through FENCE_POINT + FENCE_TOTAL: ArduCopter 3.4 to 4.6, and the only way a
polygon reaches a vehicle over MAVLink 1 (the mission protocol's ``mission_type`` is a MAVLink 2
extension field).

The protocol, as ArduCopter's AC_PolyFence_loader and MAVProxy's fence module have it: set
FENCE_TOTAL to the number of points, then send each FENCE_POINT (no answer comes); point 0 is
the return point (ArduCopter does not fly to it but requires it), points 1..n the vertices,
point n+1 the first vertex again (ArduCopter checks the polygon is closed; at least 5 points).
Read back with FENCE_FETCH_POINT, point by point (each answered by a FENCE_POINT).  Latitudes and
longitudes are float32 degrees on this path, so a vertex comes back rounded to the float32 grid
(about 0.2 m at most here), not to the mission protocol's 1e-7 degree.
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

import numpy as np

from ..tasks import loop_now, with_timeout

if TYPE_CHECKING:
    from .vehicle_core import VehicleCore as VehicleLink

FETCH_S = 1.0      # s one FENCE_FETCH_POINT waits for its FENCE_POINT before it is asked again
TRIES = 3          # asks per point
PARAM_S = 5.0      # s a FENCE_TOTAL write or read may take
MIN_POINTS = 5     # ArduCopter: a triangle + the return point + the closing point


def fence_points(polygon_geo) -> list[tuple[float, float]]:
    """The FENCE_POINT items of one inclusion polygon of (lat, lon) degrees: the return point
    (the vertices' mean), the vertices, the first vertex again."""
    verts = [(float(a), float(b)) for a, b in polygon_geo]
    if len(verts) < 3:
        raise ValueError(f"a fence polygon needs at least 3 vertices, not {len(verts)}")
    ret = (float(np.mean([v[0] for v in verts])), float(np.mean([v[1] for v in verts])))
    return [ret, *verts, verts[0]]


def as_sent(polygon_geo) -> list[tuple[float, float]]:
    """The vertices as FENCE_POINT carries them (float32 degrees)."""
    return [(float(np.float32(a)), float(np.float32(b))) for a, b in polygon_geo]


def float32_tolerance_deg(polygon_geo) -> float:
    """The largest float32 rounding step among the polygon's coordinates (degrees)."""
    return float(max(np.spacing(np.float32(abs(x))) for p in polygon_geo for x in p))


async def upload(v: "VehicleLink", polygon_geo) -> None:
    """Replace the vehicle's fence by one inclusion polygon (FENCE_TOTAL, then every point)."""
    pts = fence_points(polygon_geo)
    await with_timeout(v.set_param("FENCE_TOTAL", len(pts)), PARAM_S)
    for i, (lat, lon) in enumerate(pts):
        await v.send_direct("FENCE_POINT", {"idx": i, "count": len(pts), "lat": lat, "lng": lon})
        await asyncio.sleep(0.01)  # as MAVProxy paces them: a burst can overrun a 57600 baud radio


async def download(v: "VehicleLink") -> list[list[tuple[float, float]]]:
    """The inclusion polygon the vehicle holds, as [(lat, lon) degrees] (empty list: none).
    RuntimeError naming what is wrong when FENCE_TOTAL or the points do not make one."""
    _, total_f = await with_timeout(v.get_param("FENCE_TOTAL"), PARAM_S)
    total = int(round(total_f))
    if total == 0:
        return []
    if total < MIN_POINTS:
        raise RuntimeError(f"FENCE_TOTAL is {total}: not a polygon (at least {MIN_POINTS} points)")
    pts: list[tuple[float, float]] = []
    async with v.receive_direct("FENCE_POINT") as queue:
        for idx in range(total):
            pts.append(await _fetch(v, queue, idx, total))
    if pts[-1] != pts[1]:
        raise RuntimeError(f"the polygon is not closed: point {total - 1} is {pts[-1][0]:.7f}, {pts[-1][1]:.7f}, "
                           f"point 1 is {pts[1][0]:.7f}, {pts[1][1]:.7f}")
    return [pts[1:-1]]


async def clear(v: "VehicleLink") -> None:
    """No polygon on the vehicle (FENCE_TOTAL 0: ArduCopter clears its stored points)."""
    await with_timeout(v.set_param("FENCE_TOTAL", 0), PARAM_S)


async def _fetch(v: "VehicleLink", queue: asyncio.Queue, idx: int, total: int) -> tuple[float, float]:
    for _ in range(TRIES):
        await v.send_direct("FENCE_FETCH_POINT", {"idx": idx})
        deadline = loop_now() + FETCH_S
        while (left := deadline - loop_now()) > 0:
            try:
                f = await asyncio.wait_for(queue.get(), left)
            except asyncio.TimeoutError:
                break
            if int(f.get("idx", -1)) == idx:
                return float(f["lat"]), float(f["lng"])
    raise RuntimeError(f"fence point {idx} of {total} not returned ({TRIES} asks, {FETCH_S:g} s each)")
