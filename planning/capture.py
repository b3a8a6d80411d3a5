"""The capture plan: when each UAV takes a picture, where it looks, and what the pictures cover.

For every surface a mission inspects (:mod:`planning.inspection`) and every UAV:

1. **When.** A UAV may photograph a surface while its planned standoff to it lies inside
   [d_min + m, d_max - m] (m = ``standoff_margin``, so that the tracking error does not carry a
   picture out of the band), within the gap's reconfiguration window [t1, t4] for a gap's
   surface, anywhere after take-off for a top-level one.  It takes a picture every
   ``camera.interval_s`` while it may, and no sooner than the vehicle can turn from its last
   picture's heading to the next at ``yaw_rate_deg_s``.  Where several surfaces are within reach
   the UAVs share them out: in a gap that inspects k surfaces UAV n photographs the (n mod k)-th,
   so each camera keeps to one side (turning to and fro would cost the pictures the turns take);
   a gap's surface goes before a top-level one, and of several top-level ones the nearer.
2. **Where it looks.** At the nearest point of the surface's band: the vehicle yaws toward it
   (a Solo's gimbal has no yaw) and the gimbal pitches toward it, within the gimbal's range.
3. **What it sees.** The band is cut into cells of about :data:`CELL_M` (a cylinder's by
   bearing and height, a prism's walls along each wall and by height).  A picture sees a cell
   when the cell's centre projects inside the image (the camera as a pinhole), the cell faces
   the camera within ``max_incidence_deg``, its GSD (range x pixel pitch / focal length, over
   the cosine of the incidence) is at most ``gsd_max_mm``, and no other solid of the site stands
   between them.  A cell is **covered** when at least ``overlap.views`` pictures see it: the
   number of pictures every point lies in when pictures overlap by the asked front and side
   fractions.  Coverage is the covered share of the band's area.

Frames: mission ENU metres, mission-clock seconds; yaw is a compass bearing (deg, 0 north,
clockwise), pitch degrees above level (negative down).  Pure and deterministic: numpy only,
no I/O, and no BLAS (dot products are summed in index order, :func:`_dot`), so a plan's
pictures are the same on every processor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .geometry import compass_deg
from .inspection import InspectTarget
from .mission import Mission
from .site import SiteGeometry, Solid
from .trajectory import TAKEOFF, Trajectories

CELL_M = 0.25          # m: the size of a coverage cell on a surface
MIN_ROUND = 16         # cells at least around a cylinder
HALF_BELOW = 0.5       # a row or sector covered under this share is named as missing


@dataclass(frozen=True)
class Shot:
    """One planned picture: UAV ``uav`` (1-based), its ``number`` among that UAV's pictures."""

    uav: int
    number: int
    t: float                         # mission clock, s
    pos: tuple[float, float, float]  # ENU m, the planned position
    yaw_deg: float                   # compass bearing the vehicle faces
    pitch_deg: float                 # gimbal pitch, deg above level
    surface: str                     # label of the surface aimed at
    target: int                      # index into CapturePlan.surfaces
    standoff_m: float                # planned distance to that surface
    range_m: float                   # distance to the aim point
    gsd_mm: float                    # at the aim point, mm/px
    incidence_deg: float             # at the aim point, from the surface's normal

    def to_dict(self) -> dict:
        return {"uav": self.uav, "number": self.number, "t": round(self.t, 3),
                "pos": [round(v, 3) for v in self.pos], "yaw_deg": round(self.yaw_deg, 2),
                "pitch_deg": round(self.pitch_deg, 2), "surface": self.surface, "standoff_m": round(self.standoff_m, 3),
                "range_m": round(self.range_m, 3), "gsd_mm": round(self.gsd_mm, 3),
                "incidence_deg": round(self.incidence_deg, 2)}


@dataclass
class Band:
    """A surface's band cut into cells: centres (M, 3) ENU m, outward normals (M, 3), areas (M,)
    m^2, each cell's height (m) and the bearing (deg) it faces."""

    solid: Solid
    heights: tuple[float, float]
    centres: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    along: np.ndarray                # (M,) m round the band: a cylinder's arc clockwise from north (or
                                     # from its first bearing), a prism's walls in turn

    @property
    def z(self) -> np.ndarray:
        return self.centres[:, 2]

    @property
    def bearing(self) -> np.ndarray:
        return _bearings(self.normals)


@dataclass
class SurfaceCoverage:
    """What the planned pictures cover of one inspected band."""

    surface: str
    where: str                       # the YAML field that asks for it
    heights: tuple[float, float]
    area_m2: float
    pictures: int
    views_needed: int
    coverage: float                  # covered share of the band's area (0..1)
    seen: float                      # share seen by at least one picture
    gsd_median_mm: float
    standoff_range_m: tuple[float, float]
    front_overlap_min: float         # smallest share two consecutive pictures of one UAV share
    missing: str                     # where it falls short, in words ("" when covered)
    views: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, dtype=int))  # pictures per cell
    band: Band | None = field(repr=False, default=None)

    def describe(self) -> str:
        if not self.pictures:
            return f"{self.surface}: no picture (no UAV passes within the standoff band): 0 % covered"
        lo, hi = self.standoff_range_m
        text = (f"{self.surface} ({self.heights[0]:g}-{self.heights[1]:g} m, {self.area_m2:.0f} m^2): "
                f"{self.coverage:.0%} covered with {self.views_needed} views per point, {self.seen:.0%} seen; "
                f"{self.pictures} pictures, GSD median {self.gsd_median_mm:.1f} mm/px, standoff {lo:.1f}-{hi:.1f} m")
        return text + (f"; short: {self.missing}" if self.missing else "")

    def to_dict(self) -> dict:
        return {"surface": self.surface, "where": self.where, "heights_m": list(self.heights),
                "area_m2": round(self.area_m2, 2), "pictures": self.pictures, "views_needed": self.views_needed,
                "coverage": round(self.coverage, 4), "seen": round(self.seen, 4),
                "gsd_median_mm": round(self.gsd_median_mm, 3) if math.isfinite(self.gsd_median_mm) else None,
                "standoff_range_m": [round(v, 3) for v in self.standoff_range_m],
                "front_overlap_min": round(self.front_overlap_min, 3), "missing": self.missing}


@dataclass
class CapturePlan:
    """Every UAV's pictures (in time order per UAV) and the coverage of every inspected band."""

    shots: list[Shot]
    surfaces: list[SurfaceCoverage]
    target: float                    # inspection.target_coverage: below it, a warning
    required: float | None           # inspection.required_coverage: below it, a refusal

    @property
    def bar(self) -> float:
        return self.target if self.required is None else self.required

    @property
    def short(self) -> list[SurfaceCoverage]:
        """The surfaces below the required coverage, or below the target when none is required."""
        return [s for s in self.surfaces if s.coverage < self.bar - 1e-12]

    @property
    def feasible(self) -> bool:
        """False only when a required coverage is not reached."""
        return self.required is None or not self.short

    def _shortfall(self, s: SurfaceCoverage, word: str) -> str:
        return (f"inspection: surface {s.surface!r} is {s.coverage:.0%} covered, {word} {self.bar:.0%} "
                f"({self.bar - s.coverage:.0%} short; {s.where}){': ' + s.missing if s.missing else ''}")

    @property
    def violations(self) -> list[str]:
        return [] if self.required is None else [self._shortfall(s, "required") for s in self.short]

    @property
    def warnings(self) -> list[str]:
        return [] if self.required is not None else [self._shortfall(s, "target") for s in self.short]

    def for_uav(self, uav: int) -> list[Shot]:
        return [s for s in self.shots if s.uav == uav]

    def to_dict(self) -> dict:
        return {"target_coverage": self.target, "required_coverage": self.required,
                "surfaces": [s.to_dict() for s in self.surfaces], "shots": [s.to_dict() for s in self.shots]}


# --------------------------------------------------------------------------- the bands
def default_heights(m: Mission, solid: Solid) -> tuple[float, float]:
    """A band's default heights: the solid's walls within the mission's altitude band (or its
    whole walls when the band misses them)."""
    lo, hi = max(solid.base, m.constraints.z_min), min(solid.top, m.constraints.z_max)
    return (lo, hi) if lo < hi else (solid.base, solid.top)


def band_cells(solid: Solid, heights: tuple[float, float], target: InspectTarget) -> Band:
    """Cut the band of ``solid`` between ``heights`` (clipped to its walls) into cells, keeping
    the faces and bearings ``target`` asks for."""
    z0, z1 = max(heights[0], solid.base), min(heights[1], solid.top)
    nz = max(1, math.ceil((z1 - z0) / CELL_M - 1e-9))
    dz = (z1 - z0) / nz
    zs = z0 + dz * (np.arange(nz) + 0.5)
    cols_c, cols_n, cols_w, cols_a = [], [], [], []  # per column: (x, y), normal (nx, ny), width m, way round m
    if solid.shape == "cylinder":
        n = max(MIN_ROUND, math.ceil(2 * math.pi * solid.radius / CELL_M))
        cx, cy = solid.centre
        for k in range(n):  # scalar libm (math), not numpy's vector kernels, which differ by CPU
            th = 2 * math.pi * (k + 0.5) / n
            nx, ny = math.cos(th), math.sin(th)
            cols_c.append((cx + solid.radius * nx, cy + solid.radius * ny))
            cols_n.append((nx, ny))
            cols_w.append(2 * math.pi * solid.radius / n)
            cols_a.append(solid.radius * (math.atan2(nx, ny) % (2 * math.pi)))
    else:
        ring = np.asarray(solid.polygon.exterior.coords)
        ccw = _signed_area(ring) > 0
        faces = range(len(ring) - 1) if target.faces is None else target.faces
        walked = 0.0
        for k in faces:
            a, b = ring[k], ring[k + 1]
            e = b - a
            length = math.hypot(float(e[0]), float(e[1]))
            if length <= 0:
                continue
            out = np.array([e[1], -e[0]]) / length if ccw else np.array([-e[1], e[0]]) / length
            ns = max(1, math.ceil(length / CELL_M - 1e-9))
            for j in range(ns):
                p = a + e * (j + 0.5) / ns
                cols_c.append((float(p[0]), float(p[1])))
                cols_n.append((float(out[0]), float(out[1])))
                cols_w.append(length / ns)
                cols_a.append(walked + length * (j + 0.5) / ns)
            walked += length
    c = np.asarray(cols_c, dtype=float).reshape(-1, 2)
    nrm = np.asarray(cols_n, dtype=float).reshape(-1, 2)
    w = np.asarray(cols_w, dtype=float)
    way = np.asarray(cols_a, dtype=float)
    if target.bearings_deg is not None:
        brg = _bearings(nrm)
        a, b = target.bearings_deg
        keep = (brg >= a) & (brg <= b) if a <= b else (brg >= a) | (brg <= b)
        c, nrm, w, way = c[keep], nrm[keep], w[keep], way[keep]
        if solid.shape == "cylinder":  # round from the band's first bearing, clockwise
            way = solid.radius * ((brg[keep] - a) % 360.0) * (math.pi / 180.0)
    ncol = c.shape[0]
    centres = np.column_stack([np.repeat(c, nz, axis=0), np.tile(zs, ncol)])
    normals = np.column_stack([np.repeat(nrm, nz, axis=0), np.zeros(ncol * nz)])
    areas = np.repeat(w, nz) * dz
    return Band(solid=solid, heights=(z0, z1), centres=centres, normals=normals, areas=areas,
                along=np.repeat(way, nz))


def _bearings(normals: np.ndarray) -> np.ndarray:
    """Compass bearing (deg) each horizontal normal faces, by scalar libm (the same on every CPU)."""
    return np.array([compass_deg(math.degrees(math.atan2(float(x), float(y)))) for x, y in normals[:, :2]])


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


# --------------------------------------------------------------------------- aiming
def aim_point(solid: Solid, heights: tuple[float, float], p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The band's point nearest to ``p`` (ENU m) and the surface's outward normal there."""
    z = min(max(float(p[2]), heights[0]), heights[1])
    if solid.shape == "cylinder":
        d = np.asarray(p[:2], dtype=float) - np.asarray(solid.centre)
        r = math.hypot(float(d[0]), float(d[1]))
        u = d / r if r > 1e-9 else np.array([1.0, 0.0])
        q = np.asarray(solid.centre) + solid.radius * u
        return np.array([q[0], q[1], z]), np.array([u[0], u[1], 0.0])
    best = None
    for ax, ay, ex, ey, inv in solid.edges:
        t = min(max(((p[0] - ax) * ex + (p[1] - ay) * ey) * inv, 0.0), 1.0)
        q = np.array([ax + t * ex, ay + t * ey])
        d2 = float((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2)
        if best is None or d2 < best[0]:
            best = (d2, q)
    q = best[1]
    d = np.asarray(p[:2], dtype=float) - q
    r = math.hypot(float(d[0]), float(d[1]))
    u = d / r if r > 1e-9 else np.array([1.0, 0.0])
    return np.array([q[0], q[1], z]), np.array([u[0], u[1], 0.0])


def camera_axes(yaw_deg: float, pitch_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward, right and up unit vectors (ENU) of a camera at compass ``yaw_deg`` and
    ``pitch_deg`` above level (no roll: the gimbal keeps the image level)."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    fwd = np.array([math.sin(y) * math.cos(p), math.cos(y) * math.cos(p), math.sin(p)])
    right = np.array([math.cos(y), -math.sin(y), 0.0])
    return fwd, right, np.cross(right, fwd)


def look_at(cam: np.ndarray, point: np.ndarray, pitch_range: tuple[float, float]) -> tuple[float, float]:
    """Yaw (compass deg) and pitch (deg, clipped to the gimbal's range) from ``cam`` to ``point``."""
    d = point - cam
    yaw = compass_deg(math.degrees(math.atan2(d[0], d[1])))
    pitch = math.degrees(math.atan2(d[2], math.hypot(d[0], d[1])))
    return yaw, min(max(pitch, pitch_range[0]), pitch_range[1])


# --------------------------------------------------------------------------- seeing
def sees(m: Mission, site: SiteGeometry, band: Band, target_index: int, cam: np.ndarray, yaw_deg: float,
         pitch_deg: float) -> np.ndarray:
    """(M,) bool: which of the band's cells one picture from ``cam`` (ENU m) at ``yaw_deg`` /
    ``pitch_deg`` counts (inside the image, facing it within max incidence, GSD within
    gsd_max, not hidden behind another solid)."""
    insp = m.inspection
    cam_model = insp.camera
    fwd, right, up = camera_axes(yaw_deg, pitch_deg)
    v = band.centres - cam
    rng = np.sqrt(_dot(v, v))
    x = _dot(v, fwd)
    th, tv = cam_model.half_tan
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (x > 1e-6) & (np.abs(_dot(v, right)) <= th * x) & (np.abs(_dot(v, up)) <= tv * x)
        cos_i = -_dot(v, band.normals) / rng
        gsd = rng * 1000.0 * cam_model.pixel_mm / cam_model.focal_length_mm / cos_i
    ok = inside & (cos_i >= math.cos(math.radians(insp.max_incidence_deg))) & (gsd <= insp.gsd_max_mm)
    if ok.any():
        ok &= ~_hidden(site, target_index, cam, band.centres, ok)
    return ok


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (..., k) arrays, summed in index order with no BLAS: the same bits
    on every processor (OpenBLAS's kernels round products differently from one CPU to another)."""
    out = a[..., 0] * b[..., 0]
    for i in range(1, a.shape[-1]):
        out = out + a[..., i] * b[..., i]
    return out


def _hidden(site: SiteGeometry, target_index: int, cam: np.ndarray, pts: np.ndarray, which: np.ndarray) -> np.ndarray:
    """(M,) bool: the segment from ``cam`` to each point (only where ``which``) passes through a
    solid other than the target.  Cylinders exactly (closest approach of the segment to the
    axis, at that point's height); prisms and slabs by sampling the segment every 0.1 m."""
    out = np.zeros(pts.shape[0], dtype=bool)
    idx = np.flatnonzero(which)
    q = pts[idx]
    d = q - cam
    reach = float(np.sqrt(np.max(_dot(d, d)))) + 0.5
    for k, s in enumerate(site.solids):
        if k == target_index:
            continue
        x0, y0, x1, y1 = s.bounds
        if (cam[0] < x0 - reach or cam[0] > x1 + reach or cam[1] < y0 - reach or cam[1] > y1 + reach
                or cam[2] < s.base - reach or cam[2] > s.top + reach):
            continue
        if s.shape == "cylinder":
            c = np.asarray(s.centre)
            dxy = d[:, :2]
            den = _dot(dxy, dxy)
            num = (c[0] - cam[0]) * dxy[:, 0] + (c[1] - cam[1]) * dxy[:, 1]
            t = np.clip(np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0), 0.0, 1.0)
            px = cam[:2] + t[:, None] * dxy
            z = cam[2] + t * d[:, 2]
            hit = ((px[:, 0] - c[0]) ** 2 + (px[:, 1] - c[1]) ** 2 < s.radius ** 2) & (z >= s.base) & (z <= s.top)
        else:
            n = max(2, int(math.ceil(reach / 0.1)))
            ts = (np.arange(1, n) / n)[None, :, None]
            samples = cam + ts * d[:, None, :]
            hit = (s.surface_distance(samples) < 0).any(axis=1)
        out[idx[hit]] = True
    return out


# --------------------------------------------------------------------------- the plan
def capture_plan(traj: Trajectories, m: Mission, site: SiteGeometry | None = None) -> CapturePlan:
    """Plan every UAV's pictures of every inspected surface and what they cover (module doc)."""
    site = site or m.site()
    insp = m.inspection
    targets = m.inspect_targets()
    if not targets:
        return CapturePlan(shots=[], surfaces=[], target=insp.target_coverage, required=insp.required_coverage)
    lo, hi = insp.d_min + insp.standoff_margin, insp.d_max - insp.standoff_margin
    t = traj.t
    N = traj.n_uavs
    windows = {tr.gap_index: (tr.t1, tr.t4) for tr in traj.transitions}
    solids = [m.obstacle_index(tg.surface) for _, _, tg in targets]
    heights = [tg.heights if tg.heights is not None else default_heights(m, site.solids[k])
               for (_, _, tg), k in zip(targets, solids)]
    bands = [band_cells(site.solids[k], h, tg) for (_, _, tg), k, h in zip(targets, solids, heights)]
    flying = traj.phase != TAKEOFF
    shots: list[Shot] = []
    views = [np.zeros(b.centres.shape[0], dtype=int) for b in bands]
    seen_by: list[list[tuple[int, np.ndarray]]] = [[] for _ in bands]  # (uav, cells seen) per picture
    for n in range(N):
        sd = np.full((len(targets), t.size), np.inf)
        for j, ((_, gi, _tg), k) in enumerate(zip(targets, solids)):
            if gi is None:
                window = flying
            else:
                mine = [jj for jj, (_, g2, _) in enumerate(targets) if g2 == gi]
                if gi not in windows or mine[n % len(mine)] != j:
                    continue  # in a gap, UAV n photographs the gap's n-th surface (module doc)
                a, b = windows[gi]
                window = (t >= a) & (t <= b)
            d = site.solids[k].surface_distance(traj.pos[n])
            sd[j] = np.where(window & (d >= lo) & (d <= hi), d, np.inf)
        gap_rows = np.array([gi is not None for _, gi, _ in targets])
        reach = np.isfinite(sd)
        last_t, last_yaw, number = -math.inf, None, 0
        for i in np.flatnonzero(reach.any(axis=0)):
            here = reach[:, i] & gap_rows if (reach[:, i] & gap_rows).any() else reach[:, i]
            j = int(np.argmin(np.where(here, sd[:, i], np.inf)))
            p = traj.pos[n, i]
            q, nrm = aim_point(bands[j].solid, bands[j].heights, p)
            yaw, pitch = look_at(p, q, insp.gimbal_pitch_deg)
            turn = 0.0 if last_yaw is None else abs((yaw - last_yaw + 180.0) % 360.0 - 180.0)
            if t[i] < last_t + max(insp.camera.interval_s, turn / insp.yaw_rate_deg_s) - 1e-9:
                continue
            v = q - p
            rng = math.sqrt(float(_dot(v, v)))
            cos_i = max(1e-9, float(-_dot(v, nrm) / rng)) if rng > 0 else 1.0
            number += 1
            shots.append(Shot(uav=n + 1, number=number, t=float(t[i]), pos=tuple(float(x) for x in p), yaw_deg=yaw,
                              pitch_deg=pitch, surface=targets[j][2].surface, target=j, standoff_m=float(sd[j, i]),
                              range_m=rng, gsd_mm=insp.camera.gsd_mm(rng) / cos_i,
                              incidence_deg=math.degrees(math.acos(min(1.0, cos_i)))))
            last_t, last_yaw = float(t[i]), yaw
    need = insp.overlap.views
    surfaces = []
    for j, ((where, _gi, tg), band) in enumerate(zip(targets, bands)):
        mine = [s for s in shots if s.target == j]
        views[j], oks = band_views(m, site, band, solids[j], [(s.pos, s.yaw_deg, s.pitch_deg) for s in mine])
        seen_by[j] = [(s.uav, ok) for s, ok in zip(mine, oks)]
        cov, seen = band_coverage(band, views[j], need)
        area = float(band.areas.sum())
        surfaces.append(SurfaceCoverage(
            surface=tg.surface, where=where, heights=band.heights, area_m2=area, pictures=len(mine),
            views_needed=need, coverage=cov, seen=seen,
            gsd_median_mm=float(np.median([s.gsd_mm for s in mine])) if mine else math.nan,
            standoff_range_m=((min(s.standoff_m for s in mine), max(s.standoff_m for s in mine)) if mine
                              else (math.nan, math.nan)),
            front_overlap_min=_front_overlap_min(seen_by[j]), missing=where_short(band, views[j] >= need),
            views=views[j], band=band))
    return CapturePlan(shots=shots, surfaces=surfaces, target=insp.target_coverage, required=insp.required_coverage)


def band_views(m: Mission, site: SiteGeometry, band: Band, solid_index: int,
               pictures) -> tuple[np.ndarray, list[np.ndarray]]:
    """How many of ``pictures`` ((position ENU m, yaw deg, pitch deg) each) count each of the
    band's cells (:func:`sees`), and which cells each one counts.  The plan's coverage and the
    coverage of the pictures a flight took are both this."""
    views = np.zeros(band.centres.shape[0], dtype=int)
    oks = []
    for pos, yaw, pitch in pictures:
        ok = sees(m, site, band, solid_index, np.asarray(pos, dtype=float), float(yaw), float(pitch))
        views += ok
        oks.append(ok)
    return views, oks


def band_coverage(band: Band, views: np.ndarray, need: int) -> tuple[float, float]:
    """(covered, seen): the band's area share counted by at least ``need`` pictures, and by one."""
    area = float(band.areas.sum())
    if area <= 0:
        return 0.0, 0.0
    return float(band.areas[views >= need].sum() / area), float(band.areas[views >= 1].sum() / area)


def achieved_coverage(m: Mission, capture: CapturePlan, pictures: dict[int, list],
                      site: SiteGeometry | None = None) -> list[float]:
    """The coverage (0..1) of each of ``capture``'s surfaces by the pictures a flight took:
    ``pictures`` maps a surface's index in ``capture.surfaces`` to (position ENU m, yaw deg, pitch
    deg) of each picture of it, as the vehicle reported them or as ground truth has them."""
    site = site or m.site()
    out = []
    for j, sc in enumerate(capture.surfaces):
        if sc.band is None:
            out.append(0.0)
            continue
        views, _ = band_views(m, site, sc.band, m.obstacle_index(sc.surface), pictures.get(j, []))
        out.append(band_coverage(sc.band, views, sc.views_needed)[0])
    return out


def _front_overlap_min(pictures: list[tuple[int, np.ndarray]]) -> float:
    """The smallest share of a picture's cells its UAV's next picture of the surface also sees."""
    out = math.inf
    last: dict[int, np.ndarray] = {}
    for uav, ok in pictures:
        prev = last.get(uav)
        if prev is not None and prev.any():
            out = min(out, float((prev & ok).sum() / prev.sum()))
        last[uav] = ok
    return out if math.isfinite(out) else 0.0


def where_short(band: Band, covered: np.ndarray) -> str:
    """Where a band falls short, in words: the heights whose rows, and the bearings whose
    columns, are less than half covered."""
    if covered.all():
        return ""
    parts = []
    z = np.round(band.z, 6)
    rows = np.unique(z)
    half = np.diff(rows).min() / 2 if rows.size > 1 else (band.heights[1] - band.heights[0]) / 2
    low = [r for r in rows if covered[z == r].mean() < HALF_BELOW]
    if low:
        parts.append("heights " + _ranges(low, half, "m"))
    b = np.round(band.bearing, 3)
    cols = np.unique(b)
    weak = [c for c in cols if covered[b == c].mean() < HALF_BELOW]
    if weak and (len(weak) < cols.size or not low):
        step = float(np.diff(cols).min()) / 2 if band.solid.shape == "cylinder" and cols.size > 1 else 0.0
        parts.append("facing " + _ranges(weak, step, "deg", wrap=band.solid.shape == "cylinder"))
    return "; ".join(parts) if parts else f"{1 - covered.mean():.0%} of the cells, scattered"


def _ranges(values, half: float, unit: str, wrap: bool = False) -> str:
    """Sorted values as merged ranges ("7.0-8.5 m, 14.0-15.0 m"), each value +/- ``half``."""
    vals = sorted(float(v) for v in values)
    runs: list[list[float]] = []
    for v in vals:
        if runs and v - runs[-1][1] <= 2 * half * 1.01 + 1e-3:
            runs[-1][1] = v
        else:
            runs.append([v, v])
    if wrap and len(runs) > 1 and runs[0][0] - half <= 1e-6 and runs[-1][1] + half >= 360 - 1e-6:
        runs[0][0] = runs[-1][0] - 360.0
        runs.pop()
    fmt = "{:.1f}" if unit == "m" else "{:.0f}"

    def edge(v: float) -> str:
        return fmt.format(v % 360 if wrap else v)

    return ", ".join(f"{edge(a - half)}-{edge(b + half)} {unit}" for a, b in runs)


__all__ = ["Band", "CapturePlan", "Shot", "SurfaceCoverage", "achieved_coverage", "aim_point", "band_coverage",
           "band_cells", "band_views", "camera_axes", "capture_plan", "default_heights", "look_at", "sees",
           "where_short"]
