"""The site's solids and the distance from any point to their true surfaces (ENU metres).

Three kinds of obstacle, all right prisms standing vertically between a base and a top height
(metres above the ENU origin):

- ``cylinder``: a disc footprint (centre, radius), base 0 (piers, poles, trees: the paper's);
- ``prism``: a polygon footprint from ``base`` (usually 0) to ``top`` (walls, box piers, buildings);
- ``slab``: a polygon footprint from ``base`` > 0 to ``top``: an overhead such as a bridge deck,
  which a path may pass *under*.

A solid is the product F x [base, top] of its 2-D footprint F and its height interval, so the
Euclidean distance from a point (x, y, z) to it is exactly

    d = sqrt(max(s_h, 0)^2 + max(s_v, 0)^2) + min(max(s_h, s_v), 0),

with s_h the signed horizontal distance from (x, y) to F (negative inside) and s_v =
max(base - z, z - top) (negative within the height interval): positive outside, the depth to
the nearest face (negative) inside.  Polygon distances come from shapely; the disc's is exact
arithmetic.  Pure; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.ops import nearest_points


@dataclass(frozen=True)
class Solid:
    """One obstacle as a solid: its footprint (ENU m), base and top heights (m)."""

    label: str
    kind: str
    shape: str                 # "cylinder", "prism" or "slab"
    base: float
    top: float
    centre: tuple[float, float] | None = None   # cylinder only
    radius: float = 0.0                           # cylinder only
    polygon: Polygon | None = field(default=None, compare=False)  # prism and slab
    edges: tuple = field(default=(), init=False, compare=False, repr=False)
    """The outline's edges as (a_x, a_y, e_x, e_y, 1/|e|^2): start point and edge vector (m)."""

    def __post_init__(self):
        if self.polygon is not None:
            object.__setattr__(self, "edges", _edges(self.polygon))

    @property
    def core(self):
        """The footprint less the cylinder's radius: a Point for a cylinder, the polygon otherwise."""
        return Point(self.centre) if self.polygon is None else self.polygon

    def footprint(self, resolution: int = 16) -> Polygon:
        """The footprint as a shapely polygon (a cylinder's disc approximated, for drawing only)."""
        return Point(self.centre).buffer(self.radius, resolution) if self.polygon is None else self.polygon

    def horizontal_distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed horizontal distance s_h (m) from points to the footprint: negative inside."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if self.polygon is None:
            return np.hypot(x - self.centre[0], y - self.centre[1]) - self.radius
        flat_x, flat_y = np.broadcast_arrays(x, y)
        fx, fy = flat_x.ravel(), flat_y.ravel()
        d = outline_distance(self.edges, fx, fy)
        inside = shapely.contains_xy(self.polygon, fx, fy)
        return np.where(inside, -d, d).reshape(flat_x.shape)

    def vertical_distance(self, z: np.ndarray) -> np.ndarray:
        """s_v = max(base - z, z - top) (m): negative within the solid's height interval."""
        z = np.asarray(z, dtype=float)
        return np.maximum(self.base - z, z - self.top)

    def surface_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) from points (..., 3) to this solid; negative inside.  Returns (...)."""
        p = np.asarray(points, dtype=float)
        return solid_distance(self.horizontal_distance(p[..., 0], p[..., 1]), self.vertical_distance(p[..., 2]))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(east_min, north_min, east_max, north_max) of the footprint (m)."""
        if self.polygon is None:
            (x, y), r = self.centre, self.radius
            return x - r, y - r, x + r, y + r
        return tuple(float(v) for v in self.polygon.bounds)

    @property
    def overhead(self) -> bool:
        """True for a solid that does not stand on the ground (a slab)."""
        return self.base > 0.0


def _edges(poly: Polygon) -> tuple:
    """Every ring's edges (outline and holes) as (a_x, a_y, e_x, e_y, 1/|e|^2)."""
    rings = [np.asarray(poly.exterior.coords)] + [np.asarray(r.coords) for r in poly.interiors]
    return tuple((float(a[0]), float(a[1]), float(b[0] - a[0]), float(b[1] - a[1]),
                  1.0 / max(float((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2), 1e-300))
                 for ring in rings for a, b in zip(ring[:-1], ring[1:]))


def outline_distance(edges, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance (m) from points (1-D x, y) to a polygon's outline: the smallest point-to-segment
    distance over its edges (:attr:`Solid.edges`).  The same values as
    ``shapely.distance(points, polygon.boundary)`` to rounding, about ten times faster, which
    the return proof needs (it measures thousands of points per abort point)."""
    best = None
    for ax, ay, ex, ey, inv in edges:
        px = x - ax
        py = y - ay
        t = np.clip((px * ex + py * ey) * inv, 0.0, 1.0)
        px -= t * ex
        py -= t * ey
        d2 = px * px + py * py
        best = d2 if best is None else np.minimum(best, d2, out=best)
    return np.sqrt(best)


def solid_distance(s_h: np.ndarray, s_v: np.ndarray) -> np.ndarray:
    """Distance to a prism from its signed horizontal and vertical distances (see the module)."""
    s_h = np.asarray(s_h, dtype=float)
    s_v = np.asarray(s_v, dtype=float)
    out = np.sqrt(np.maximum(s_h, 0.0) ** 2 + np.maximum(s_v, 0.0) ** 2)
    return out + np.minimum(np.maximum(s_h, s_v), 0.0)


def cylinder(label: str, kind: str, east: float, north: float, radius: float, height: float) -> Solid:
    return Solid(label=label, kind=kind, shape="cylinder", base=0.0, top=float(height),
                 centre=(float(east), float(north)), radius=float(radius))


def polygon_solid(label: str, kind: str, shape: str, vertices, base: float, top: float) -> Solid:
    poly = Polygon([(float(x), float(y)) for x, y in vertices])
    shapely.prepare(poly)
    return Solid(label=label, kind=kind, shape=shape, base=float(base), top=float(top), polygon=poly)


@dataclass(frozen=True)
class SiteGeometry:
    """Every obstacle of a mission, cylinders first (in the mission's order), then structures."""

    solids: tuple[Solid, ...]

    @classmethod
    def from_cylinders(cls, rows: np.ndarray, kind: str = "other") -> "SiteGeometry":
        """A site of cylinders given as (K, 4) rows [east, north, radius, height], labelled 1..K."""
        return cls(tuple(cylinder(str(i + 1), kind, *r) for i, r in enumerate(np.asarray(rows, dtype=float))))

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(s.label for s in self.solids)

    def __len__(self) -> int:
        return len(self.solids)

    def index(self, label: str) -> int:
        for i, s in enumerate(self.solids):
            if s.label == label:
                return i
        raise KeyError(label)

    @property
    def cylinders(self) -> np.ndarray:
        """(Kc, 4) rows [east, north, radius, height] of the cylinders (the first Kc solids)."""
        rows = [[*s.centre, s.radius, s.top] for s in self.solids if s.shape == "cylinder"]
        return np.array(rows, dtype=float).reshape(-1, 4)

    @property
    def structures(self) -> tuple[Solid, ...]:
        """The polygon solids (prisms and slabs), after the cylinders."""
        return tuple(s for s in self.solids if s.shape != "cylinder")

    def surface_distance(self, points: np.ndarray, which: list[int] | None = None) -> np.ndarray:
        """Distance (m) from points (..., 3) to each solid's surface (negative inside): (..., K),
        or (..., len(which)) for the solids listed."""
        p = np.asarray(points, dtype=float)
        ks = list(range(len(self.solids)) if which is None else which)
        if not ks:
            return np.zeros(p.shape[:-1] + (0,))
        out = np.empty(p.shape[:-1] + (len(ks),))
        cyl = [j for j, k in enumerate(ks) if self.solids[k].shape == "cylinder"]
        if cyl:  # all cylinders in one compiled pass (the same values as solid_distance's): (..., Kc)
            from .site_kernel import cylinder_distances

            rows = np.array([[*self.solids[ks[j]].centre, self.solids[ks[j]].radius, self.solids[ks[j]].top]
                             for j in cyl])
            flat = np.ascontiguousarray(p.reshape(-1, 3).T)  # x, y, z rows, each contiguous
            d = np.empty((flat.shape[1], len(cyl)))
            cylinder_distances(flat[0], flat[1], flat[2], rows, d)
            out[..., cyl] = d.reshape(p.shape[:-1] + (len(cyl),))
        for j, k in enumerate(ks):
            if self.solids[k].shape != "cylinder":
                out[..., j] = self.solids[k].surface_distance(p)
        return out

    def nearest_clearance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per point, the smallest surface distance (m) and the index of that solid."""
        d = self.surface_distance(points)
        if d.shape[-1] == 0:
            return np.full(d.shape[:-1], np.inf), np.zeros(d.shape[:-1], dtype=int)
        return d.min(axis=-1), d.argmin(axis=-1)


def gap_points(a: Solid, b: Solid) -> tuple[np.ndarray, np.ndarray]:
    """The nearest points of two footprints' surfaces (ENU m, (2,) each), from a to b.

    For two discs they lie on the line of centres (the paper's P_p, P_q of Eq. 10); for polygons
    they are shapely's nearest points.  Raises ValueError when the footprints touch or overlap."""
    pa, pb = nearest_points(a.core, b.core)
    pa, pb = np.array(pa.coords[0]), np.array(pb.coords[0])
    delta = pb - pa
    dist = float(np.linalg.norm(delta))
    if dist <= a.radius + b.radius:
        raise ValueError(f"the footprints of {a.label!r} and {b.label!r} touch or overlap")
    u = delta / dist
    return pa + a.radius * u, pb - b.radius * u
