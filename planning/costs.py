"""Cost terms of the formation path (paper, Section II and Eq. 9/11), vectorised over a swarm.

Every function takes ``paths`` of shape (n, L+1, 3): n candidate centroid paths, each sampled
at L+1 nodes P_{i,0..L} in ENU metres, and returns an (n,) array.  The terms only need the
paths' segments (:class:`Segments`): given ``seg``, ``paths`` may be None.

A planner evaluates the same site thousands of times: :class:`CostModel` holds what J needs,
prepared once, and :meth:`CostModel.total` skips the dear terms of a path whose cheap ones
already reach a bound (the optimiser's personal best), with the same values where it does not.
This module defines J; the optimisers evaluate the same J, bit for bit, compiled
(:meth:`CostModel.total_of_samples`, :mod:`planning.cost_kernel`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .geometry import cylinder_distance
from .scratch import Scratch, empty
from .site import Solid
from .turn_angle import turn_angles


@dataclass(frozen=True)
class Segments:
    """The L segments of n sampled paths, computed once for every term, stored sample-major (the
    swarm as the last, contiguous axis): ``d`` (3, L, n) the components dx, dy, dz and ``m``
    (3, L, n) the midpoints, ENU m; ``hs`` (2, L, n) the horizontal and 3-D lengths h, s (m).
    The attributes dx ... s are the same as (n, L) views.

    Sample-major, each term is a few numpy calls over whole blocks, and gives a path the same
    value bit for bit whichever other paths share the swarm (:meth:`take`).  A block not taken
    is None.  With a ``scratch`` (:mod:`planning.scratch`) the blocks, those taken from them and
    the terms' working planes live in its arrays, valid until the swarm's next evaluation."""

    d: np.ndarray | None
    m: np.ndarray | None
    hs: np.ndarray | None
    scratch: Scratch | None = field(default=None, compare=False, repr=False)

    @classmethod
    def from_samples(cls, p: np.ndarray, scratch: Scratch | None = None) -> "Segments":
        """From sample-major samples (3, L+1, n), ENU m
        (:meth:`planning.path.PathLayout.sample_major`); with a ``scratch``, in its arrays "d",
        "m", "hs" (valid until they are next written)."""
        shape = (3, p.shape[1] - 1, p.shape[2])
        d = np.subtract(p[:, 1:], p[:, :-1], out=empty(scratch, "d", shape))
        m = np.add(p[:, 1:], p[:, :-1], out=empty(scratch, "m", shape))
        m *= 0.5
        hs = empty(scratch, "hs", (2, *shape[1:]))
        tmp = empty(scratch, "plane", shape[1:])
        np.multiply(d[0], d[0], out=hs[0])
        hs[0] += np.multiply(d[1], d[1], out=tmp)
        np.multiply(d[2], d[2], out=tmp)
        np.add(tmp, hs[0], out=hs[1])
        np.sqrt(hs, out=hs)
        return cls(d=d, m=m, hs=hs, scratch=scratch)

    @classmethod
    def of(cls, paths: np.ndarray) -> "Segments":
        """From sampled paths (n, L+1, 3), ENU m."""
        return cls.from_samples(np.ascontiguousarray(np.transpose(np.asarray(paths, dtype=float), (2, 1, 0))))

    dx = property(lambda self: self.d[0].T)
    dy = property(lambda self: self.d[1].T)
    dz = property(lambda self: self.d[2].T)
    mx = property(lambda self: self.m[0].T)
    my = property(lambda self: self.m[1].T)
    mz = property(lambda self: self.m[2].T)
    h = property(lambda self: self.hs[0].T)
    s = property(lambda self: self.hs[1].T)

    @property
    def _block(self) -> np.ndarray:
        return next(b for b in (self.d, self.m, self.hs) if b is not None)

    @property
    def n(self) -> int:
        """Number of paths."""
        return self._block.shape[2]

    @property
    def L(self) -> int:
        """Number of segments per path."""
        return self._block.shape[1]

    def unflat(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat indices into an (L, n) plane (``m.reshape(3, -1)``'s columns) -> (path, segment)."""
        seg_index, path_index = np.divmod(f, self.n)
        return path_index, seg_index

    def take(self, rows: np.ndarray, blocks: dict[str, int] | None = None) -> "Segments":
        """The segments of the paths ``rows`` only: of each block named in ``blocks``, its first
        so many planes (e.g. {"d": 2, "hs": 1}: dx, dy and h, what J_T needs); None: all."""
        blocks = {"d": 3, "m": 3, "hs": 2} if blocks is None else blocks
        out = {}
        for b in ("d", "m", "hs"):
            a = getattr(self, b)
            k = blocks.get(b, 0)
            # mode "clip": rows are valid, and "raise" would buffer the result
            out[b] = (np.take(a[:k], rows, axis=2, out=self.empty(f"take.{b}", (k, a.shape[1], len(rows))), mode="clip")
                      if k else None)
        return Segments(**out, scratch=self.scratch)

    def empty(self, name: str, shape: tuple[int, ...], dtype=float) -> np.ndarray:
        """A working array: the scratch's ``name`` if there is a scratch, else a new one."""
        return empty(self.scratch, name, shape, dtype)


_SWARM_TOTAL = None  # planning.cost_kernel.swarm_total, once loaded


def _kernel():
    """:func:`planning.cost_kernel.swarm_total`, loaded on first use (numba loads with the first
    plan, not with planning), once its screen flags are checked against this module's."""
    global _SWARM_TOTAL
    if _SWARM_TOTAL is None:
        from . import cost_kernel

        if (cost_kernel.NEAR_CYLINDER, cost_kernel.NEAR_STRUCTURE) != (int(NEAR_CYLINDER), int(NEAR_STRUCTURE)):
            raise ImportError("planning.cost_kernel's screen flags differ from planning.costs' NEAR_CYLINDER, "
                              "NEAR_STRUCTURE: make them the same")
        _SWARM_TOTAL = cost_kernel.swarm_total
    return _SWARM_TOTAL


def _writeable(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous, writeable float64 array (itself if it is one)."""
    a = np.ascontiguousarray(a, dtype=float)
    return a if a.flags.writeable else a.copy()


def path_length(paths: np.ndarray | None, seg: Segments | None = None) -> np.ndarray:
    """J1 (Eq. 3): sum of the L segment lengths, metres."""
    seg = seg or Segments.of(paths)
    return seg.hs[1].sum(axis=0)


@dataclass(frozen=True)
class CylinderClearance:
    """What J2 needs of the vertical cylinders: each one's [east, north, radius, height] (K, 4)
    and the safe radius r^S_{l,k} (L, K) m, with what the screen of every evaluation derives
    from them (below)."""

    cylinders: np.ndarray
    safe_radius: np.ndarray

    @classmethod
    def of(cls, cylinders: np.ndarray, safe_radius: np.ndarray, L: int) -> "CylinderClearance | None":
        """``safe_radius`` broadcast to (L, K); None when there are no cylinders."""
        cylinders = np.asarray(cylinders, dtype=float).reshape(-1, 4)
        if cylinders.shape[0] == 0:
            return None
        return cls(cylinders, np.ascontiguousarray(np.broadcast_to(safe_radius, (L, cylinders.shape[0])), dtype=float))

    @property
    def K(self) -> int:
        return self.cylinders.shape[0]

    @cached_property
    def screen_rows(self) -> np.ndarray:
        """(K, 4) rows o with o . [m_x, m_y, m_x^2 + m_y^2, 1] = h^2 - R_k^2 - 1e-6 for a midpoint m
        at horizontal distance h from cylinder k's axis, R_k its largest safe radius (m^2)."""
        o = self.cylinders
        r_max = self.safe_radius.max(axis=0)
        return np.column_stack([-2.0 * o[:, 0], -2.0 * o[:, 1], np.ones(self.K),
                                o[:, 0] ** 2 + o[:, 1] ** 2 - r_max * r_max - 1e-6])


@dataclass(frozen=True)
class StructureClearance:
    """What J2 needs of the polygon solids (prisms, slabs): the solids, the horizontal clearance
    c_h,l the centroid must keep from a footprint at segment l ((L,) m: r_Q + the formation's
    half-width there, + the planning margin) and the vertical clearance c_v (m: r_Q + the
    formation's vertical half-extent, + the margin)."""

    solids: tuple[Solid, ...]
    clear_h: np.ndarray
    clear_v: float

    @cached_property
    def boxes(self) -> tuple[tuple[float, float, float, float, float, float], ...]:
        """Each solid's footprint box grown by the largest c_h and height interval grown by c_v:
        (east_min, north_min, east_max, north_max, z_min, z_max), m; outside it a midpoint clears
        the solid."""
        grow = float(np.max(self.clear_h))
        return tuple((s.bounds[0] - grow, s.bounds[1] - grow, s.bounds[2] + grow, s.bounds[3] + grow,
                      s.base - self.clear_v, s.top + self.clear_v) for s in self.solids)


def structure_violation(paths: np.ndarray | None, sc: StructureClearance | None, seg: Segments | None = None,
                        flags: np.ndarray | None = None) -> np.ndarray:
    """The polygon solids' share of J2's sum (not yet divided by L K), dimensionless, (n,).

    The formation fits in a vertical cylinder of radius c_h,l - r_Q and half-height c_v - r_Q
    about its centroid, so it clears a solid F x [base, top] with r_Q to spare unless the
    segment midpoint lies in the solid grown by that cylinder (F grown by c_h,l, times
    [base - c_v, top + c_v]), where s_h < c_h,l and s_v < c_v (:mod:`planning.site`).  The
    violation there is the depth into the grown solid relative to its margin,
    min((c_h,l - s_h) / c_h,l, (c_v - s_v) / c_v): 1 when the midpoint reaches the solid's
    surface, 0 when it is clear (Eq. 4's 1 - d / r^S for a cylinder of radius 0).

    ``flags``: the :class:`SiteScreen` flags of the midpoints (``seg.m.reshape(3, -1)``'s
    columns); only those with NEAR_STRUCTURE are evaluated.  None: all."""
    seg = seg or Segments.of(paths)
    n = seg.n
    out = np.zeros(n)
    if sc is None or not sc.solids:
        return out
    # a solid no path reaches the height of costs nothing: the deck above a low path
    z = seg.m[2]
    z_lo, z_hi = float(z.min()), float(z.max())
    solids = [(solid, box) for solid, box in zip(sc.solids, sc.boxes) if box[5] > z_lo and box[4] < z_hi]
    if not solids:
        return out
    flat = seg.m.reshape(3, -1)
    cand = None if flags is None else np.flatnonzero(flags & NEAR_STRUCTURE)
    mc = flat if cand is None else flat[:, cand]
    if mc.shape[1] == 0:
        return out
    mx, my, mz = mc
    for solid, (x0, y0, x1, y1, z0, z1) in solids:
        near = np.flatnonzero((mz > z0) & (mz < z1) & (mx > x0) & (mx < x1) & (my > y0) & (my < y1))
        if near.size == 0:
            continue
        i, l = seg.unflat(near if cand is None else cand[near])
        ch = sc.clear_h[l]
        pen_h = ch - solid.horizontal_distance(mx[near], my[near])
        pen_v = sc.clear_v - solid.vertical_distance(mz[near])
        v = np.where((pen_h > 0.0) & (pen_v > 0.0), np.minimum(pen_h / ch, pen_v / sc.clear_v), 0.0)
        out += np.bincount(i, weights=v, minlength=n)
    return out


NEAR_CYLINDER = np.uint8(1)   # SiteScreen flag: the cell may lie within a cylinder's safe radius
NEAR_STRUCTURE = np.uint8(2)  # ... or within a polygon solid's grown footprint


@dataclass(frozen=True)
class SiteScreen:
    """A raster of the ENU plane (square cells of ``cell`` m, the first with its south-west corner
    at (x0, y0)) flagging every cell some part of which lies within a cylinder's largest safe
    radius (NEAR_CYLINDER) or within a polygon solid's footprint grown by its largest horizontal
    clearance (NEAR_STRUCTURE; its bounding box, grown): a segment midpoint in a cell without the
    flag clears every such solid, so J2 evaluates only the flagged ones.  Midpoints off the
    raster are always evaluated.  Built once per problem."""

    x0: float
    y0: float
    cell: float
    near: np.ndarray  # (nx, ny) uint8 flags
    structures: bool = False  # whether NEAR_STRUCTURE was drawn (else only the ring carries it)
    _corner: np.ndarray = field(init=False, repr=False, compare=False)
    _last: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "_corner", np.array([[self.x0], [self.y0]]))
        object.__setattr__(self, "_last", np.array([[self.near.shape[0] - 1], [self.near.shape[1] - 1]], dtype=np.intp))

    @classmethod
    def build(cls, obstacles: np.ndarray, r_max: np.ndarray, bounds: tuple[float, float, float, float],
              cell: float = 0.5, pad: float = 10.0, structures: "StructureClearance | None" = None) -> "SiteScreen":
        """``r_max`` (K,): each cylinder's largest safe radius r^S (m); ``structures``: the polygon
        solids with their largest clearances; ``bounds`` (east_min, east_max, north_min,
        north_max) of the region to cover, grown by ``pad`` m.  The outer ring of cells carries
        every flag: a point off the raster is looked up in the ring cell nearest to it, and so is
        always evaluated."""
        x0, y0 = bounds[0] - pad, bounds[2] - pad
        nx = int(np.ceil((bounds[1] - bounds[0] + 2 * pad) / cell))
        ny = int(np.ceil((bounds[3] - bounds[2] + 2 * pad) / cell))
        cx = x0 + (np.arange(nx) + 0.5) * cell
        cy = y0 + (np.arange(ny) + 0.5) * cell
        near = np.zeros((nx, ny), dtype=np.uint8)
        half_diag = cell * np.sqrt(0.5)
        for (ox, oy, _r, _h), rk in zip(obstacles, r_max):
            reach = rk + half_diag + 1e-6  # only the cells within reach on both axes can be flagged
            i0, i1 = np.searchsorted(cx, [ox - reach, ox + reach])
            j0, j1 = np.searchsorted(cy, [oy - reach, oy + reach])
            win = near[i0:i1, j0:j1]
            win[np.hypot(cx[i0:i1, None] - ox, cy[None, j0:j1] - oy) < reach] |= NEAR_CYLINDER
        if structures is not None and structures.solids:
            grow = float(np.max(structures.clear_h)) + half_diag + 1e-6
            for solid in structures.solids:
                bx0, by0, bx1, by1 = solid.bounds
                near[np.ix_((cx > bx0 - grow) & (cx < bx1 + grow), (cy > by0 - grow) & (cy < by1 + grow))] |= NEAR_STRUCTURE
        near[[0, -1], :] = NEAR_CYLINDER | NEAR_STRUCTURE
        near[:, [0, -1]] = NEAR_CYLINDER | NEAR_STRUCTURE
        return cls(x0=float(x0), y0=float(y0), cell=float(cell), near=near,
                   structures=structures is not None and bool(structures.solids))

    def flags_xy(self, xy: np.ndarray, scratch: Scratch | None = None) -> np.ndarray:
        """The flags of the cells holding the points (2, N) (east, north; m); ``scratch`` for
        the working arrays."""
        f = np.subtract(xy, self._corner, out=empty(scratch, "screen.f", xy.shape))
        f *= 1.0 / self.cell
        ij = empty(scratch, "screen.ij", xy.shape, np.intp)
        ij[...] = f  # truncation: the floor on the raster
        # off it, the clipped index is the ring cell nearest to the point (every flag is set there)
        np.maximum(ij, 0, out=ij)
        np.minimum(ij, self._last, out=ij)
        idx = np.multiply(ij[0], self.near.shape[1], out=ij[0])
        idx += ij[1]
        return self.near.reshape(-1)[idx]


def site_violation(seg: Segments, cyl: CylinderClearance | None, structures: StructureClearance | None = None,
                   screen: SiteScreen | None = None) -> np.ndarray:
    """J2 (Eq. 4) of the segments ``seg`` among the cylinders ``cyl`` and the polygon solids
    ``structures``: see :func:`obstacle_violation`."""
    n, L = seg.n, seg.L
    k_cyl = cyl.K if cyl is not None else 0
    n_struct = len(structures.solids) if structures is not None else 0
    if k_cyl + n_struct == 0:
        return np.zeros(n)
    flat = seg.m.reshape(3, -1)  # (3, L n) midpoints, flat index l n + i
    flags = screen.flags_xy(flat[:2], seg.scratch) if screen is not None else None
    extra = np.zeros(n)
    if n_struct:
        screened = flags is not None and screen.structures
        extra = structure_violation(None, structures, seg, flags if screened else None)
    K = k_cyl + n_struct
    if k_cyl == 0:
        return extra / (L * K)
    # d_{l,k} >= the horizontal distance h, so only pairs with h < r^S can be violations.
    # Screen every (obstacle, particle, sample) triple against the largest safe radius R_k of
    # each obstacle with one small matrix product,
    #   h^2 - R_k^2 = [-2 o_x, -2 o_y, 1, |o|^2 - R_k^2] . [m_x, m_y, m_x^2 + m_y^2, 1]
    # (m the segment midpoint), then evaluate Eq. 4 exactly on the few candidates only.  With a
    # ``screen`` only the midpoints in its cylinder-flagged cells take part.
    cand = None
    mc = flat
    if flags is not None:
        cand = np.flatnonzero(flags & NEAR_CYLINDER)
        if cand.size == 0:
            return extra / (L * K)
        mc = np.take(flat, cand, axis=1, out=seg.empty("j2.mc", (3, cand.size)), mode="clip")
    m_aug = seg.empty("j2.maug", (4, mc.shape[1]))
    m_aug[:2] = mc[:2]
    np.multiply(mc[0], mc[0], out=m_aug[2])
    m_aug[3] = mc[1]
    m_aug[3] *= mc[1]
    m_aug[2] += m_aug[3]
    m_aug[3] = 1.0
    pair = np.flatnonzero(np.matmul(cyl.screen_rows, m_aug, out=seg.empty("j2.screen", (cyl.K, mc.shape[1]))) < 0.0)
    if pair.size == 0:
        return extra / (L * K)
    k, j = np.divmod(pair, m_aug.shape[1])
    i, l = seg.unflat(j if cand is None else cand[j])
    p = mc[:, j]
    o = cyl.cylinders[k]
    # beside a cylinder (the usual case) d is the horizontal distance to its axis; above its top,
    # cylinder_distance's rim distance
    ex = p[0] - o[:, 0]
    ey = p[1] - o[:, 1]
    ex *= ex
    ey *= ey
    ex += ey
    d = np.sqrt(ex, out=ex)
    above = np.flatnonzero(p[2] > o[:, 3])
    if above.size:
        oa = o[above]
        d[above] = cylinder_distance(p[0, above], p[1, above], p[2, above], oa[:, 0], oa[:, 1], oa[:, 2], oa[:, 3])
    d /= cyl.safe_radius[l, k]
    v = np.maximum(1.0 - d, 0.0)
    return (np.bincount(i, weights=v, minlength=n) + extra) / (L * K)


def obstacle_violation(paths: np.ndarray | None, obstacles: np.ndarray, safe_radius: np.ndarray,
                       structures: StructureClearance | None = None, seg: Segments | None = None,
                       screen: SiteScreen | None = None) -> np.ndarray:
    """J2 (Eq. 4): (1 / (L K)) sum_l sum_k max(1 - d_{l,k} / r^S_{l,k}, 0), dimensionless.

    d_{l,k} is the distance from the midpoint of segment l to cylinder k
    (:func:`planning.geometry.centre_distance`); ``safe_radius`` r^S_{l,k} broadcasts to (L, K)
    (metres, from the obstacle's axis).  The polygon solids add their terms
    (:func:`structure_violation`) and count in K.  Zero exactly when every midpoint clears every
    safe radius and grown solid.  A ``screen`` (:class:`SiteScreen`, built from clearances no
    smaller than these) only saves work: J2 is the same with or without it.
    """
    seg = seg or Segments.of(paths)
    return site_violation(seg, CylinderClearance.of(obstacles, safe_radius, seg.L), structures, screen)


def altitude_cost(paths: np.ndarray | None, z_min: float, z_max: float, seg: Segments | None = None) -> np.ndarray:
    """J3 (Eq. 5): sum over segments of the altitude-band excess of the segment midpoint (m);
    +inf when any midpoint is at or below the ground (z <= 0)."""
    z = (seg or Segments.of(paths)).m[2]  # (L, n)
    lo, hi = z.min(axis=0), z.max(axis=0)
    out = np.zeros(z.shape[1])
    rows = np.flatnonzero((lo < z_min) | (hi > z_max))  # the others are in the band throughout
    if rows.size:
        zr = z[:, rows]
        # cumsum adds the segments in turn whatever the number of rows (sum would add a single
        # row pairwise): the same value bit for bit as with the whole swarm, and as the kernel's
        out[rows] = np.cumsum(np.maximum(zr - z_max, 0.0) + np.maximum(z_min - zr, 0.0), axis=0)[-1]
    out[lo <= 0.0] = np.inf
    return out


def iwp_attraction(paths: np.ndarray | None, iwps_xy: np.ndarray, seg: Segments | None = None) -> np.ndarray:
    """J_R (Eq. 11): mean horizontal distance (m) from the path to the M IWPs, divided by M as in
    the paper.  The mean is taken along the path (the segment midpoints, weighted by segment
    length): with the paper's evenly spaced nodes it is the paper's mean over nodes, but with
    nodes at fixed spline parameters an optimiser could otherwise lower J_R by bunching the
    waypoints (and so the nodes) near an IWP, or stretching the segments that approach one,
    without a better path (measured: SPSO did both).  Zero when there are no IWPs."""
    seg = seg or Segments.of(paths)
    iwps_xy = np.asarray(iwps_xy, dtype=float).reshape(-1, 2)
    if iwps_xy.shape[0] == 0:
        return np.zeros(seg.n)
    xy = seg.m[:2]  # segment midpoints: the midpoint rule of the mean along the path
    e = seg.empty("jr.e", xy.shape)
    acc = seg.empty("jr.acc", xy.shape[1:])
    for k, c in enumerate(iwps_xy[:, :, None, None]):
        np.subtract(xy, c, out=e)
        e *= e
        r = np.add(e[0], e[1], out=acc if k == 0 else e[0])
        np.sqrt(r, out=r)
        if k:
            acc += r
    h = seg.hs[0]
    total = np.maximum(h.sum(axis=0), 1e-12)
    return np.einsum("ln,ln->n", acc, h) / total / iwps_xy.shape[0]


@dataclass(frozen=True)
class TurnLimits:
    """What the turn cost needs: the nominal speed V and the outer UAV's speed limit v_out (m/s),
    the turn's share of the acceleration budget a_turn (m/s^2), the formation radius r_F (m) and
    the path acceleration a_ramp the formation slows and speeds up at (m/s^2; None: the time
    lost braking is not charged)."""

    v_nom: float
    v_outer: float
    a_turn: float
    r_f: float
    a_ramp: float | None = None


def turn_cost(paths: np.ndarray | None, limits: TurnLimits | None, seg: Segments | None = None) -> np.ndarray:
    """J_T (not in the paper): the length the turns cost in time, metres.

    The time law (:mod:`planning.time_law`) slows the formation where its outer UAV would exceed
    max_speed or its turn would take more than its share of max_accel.  At each interior sample
    the horizontal curvature κ (turn angle over the mean of the two segments, 1/m) gives the
    speed the turn allows, v(κ) = min(V, sqrt(a_turn / κ), v_out / (1 + κ r_F)), and J_T =
    Σ ds (V / v(κ) − 1): the extra metres the path would be at the nominal speed V.  So J1 + J_T
    is the flight time times V, and a path with a hairpin the checker would refuse at V costs
    what flying it slowly costs.  Slowing from V to v and back at a_ramp loses (V − v)² / (a_ramp V)
    seconds, so J_T adds (V − v_min)² / a_ramp for the slowest point of the path: without it a
    kink a few centimetres long (two waypoints slid together, the spline nearly stopping) cost
    next to nothing however slowly it must be flown.  Zero when ``limits`` is None or every turn
    is gentle.

    Only the samples where v(κ) can fall below V are evaluated: below κ* = min(a_turn / V²,
    (v_out / V − 1) / r_F) nothing binds, and for a turn of less than 90 degrees θ ≤ (π/2) sin θ,
    so a sample with dot > 0 and (π/2)|cross| ≤ κ* |a| |b| ds costs nothing."""
    seg = seg or Segments.of(paths)
    n = seg.n
    if limits is None or seg.L < 2:
        return np.zeros(n)
    dx, dy, h = seg.d[0], seg.d[1], seg.hs[0]  # (L, n): segment l of path i at [l, i]
    ha, hb = h[:-1], h[1:]
    # in place where it can be: this runs on every swarm evaluation
    plane = ha.shape
    cross = np.multiply(dx[:-1], dy[1:], out=seg.empty("jt.cross", plane))
    tmp = np.multiply(dy[:-1], dx[1:], out=seg.empty("jt.tmp", plane))
    cross -= tmp
    dot = np.multiply(dx[:-1], dx[1:], out=seg.empty("jt.dot", plane))
    dot += np.multiply(dy[:-1], dy[1:], out=tmp)
    ds = np.add(ha, hb, out=seg.empty("jt.ds", plane))
    ds *= 0.5
    V = limits.v_nom
    k_star = min(limits.a_turn / (V * V), (limits.v_outer / V - 1.0) / limits.r_f if limits.r_f > 0 else np.inf)
    if k_star <= 0.0:
        j, i = np.nonzero(np.ones_like(ds, dtype=bool))
    else:
        bound = np.multiply(ha, hb, out=tmp)
        bound *= ds
        bound *= k_star / (0.5 * np.pi)
        turning = np.greater(np.abs(cross, out=seg.empty("jt.abs", plane)), bound,
                             out=seg.empty("jt.turning", plane, bool))
        turning |= np.less_equal(dot, 0.0, out=seg.empty("jt.back", plane, bool))
        j, i = np.nonzero(turning)
    if i.size == 0:
        return np.zeros(n)
    d = ds[j, i]
    kappa = turn_angles(cross[j, i], dot[j, i])  # |atan2|, one answer on any processor
    kappa /= np.maximum(d, 1e-9)
    # q = V / v(κ) = max(1, V sqrt(κ / a_turn), V (1 + κ r_F) / v_out)
    q = np.sqrt(kappa)
    q *= V / np.sqrt(limits.a_turn)
    kappa *= V * limits.r_f / limits.v_outer
    kappa += V / limits.v_outer
    np.maximum(q, kappa, out=q)
    np.maximum(q, 1.0, out=q)
    out = np.bincount(i, weights=(q - 1.0) * d, minlength=n)
    if limits.a_ramp:
        q_max = np.ones(n)  # the slowest turn of each path: v_min = V / q_max
        np.maximum.at(q_max, i, q)
        out += (V - V / q_max) ** 2 / limits.a_ramp
    return out


TAKE_SHARE = 0.75
"""CostModel.total evaluates a term for the whole swarm, not a copy of the paths left, when
more than this share of them is left."""

TERM_ORDER = ("J1", "J3", "JR", "JT", "J2")
"""The order J sums its terms in: the cheap ones first, so :meth:`CostModel.total` can stop early."""


def total_cost(terms: dict[str, np.ndarray], beta: tuple[float, float, float], beta_r: float,
               beta_t: float = 0.0) -> np.ndarray:
    """J = beta1 J1 + beta2 J2 + beta3 J3 + beta_R J_R (Eq. 2 and 9) + beta_T J_T, summed in
    :data:`TERM_ORDER`.  ``terms`` holds J1, J2, J3, JR (and JT) arrays; a term left out, or
    with a zero weight (even an infinite one), counts as zero."""
    weights = {"J1": beta[0], "J2": beta[1], "J3": beta[2], "JR": beta_r, "JT": beta_t}
    out = None
    for key in TERM_ORDER:
        if weights[key] and key in terms:
            part = weights[key] * terms[key]
            out = part if out is None else out + part
    return np.zeros_like(terms["J1"], dtype=float) if out is None else out


@dataclass(frozen=True)
class CostModel:
    """Everything J needs of a mission's site, band, IWPs and limits, prepared once for the
    thousands of swarm evaluations of a plan (and the weights of Eq. 9, + beta_T J_T)."""

    cylinders: CylinderClearance | None
    structures: StructureClearance | None
    z_band: tuple[float, float]
    iwps_xy: np.ndarray
    turns: TurnLimits | None = None
    screen: SiteScreen | None = None
    beta: tuple[float, float, float] = (1.0, 0.0, 0.0)
    beta_r: float = 0.0
    beta_t: float = 0.0

    @cached_property
    def kernel_arrays(self) -> tuple:
        """This model as the arrays :func:`planning.cost_kernel.swarm_total` takes, after the
        samples and bounds: fresh C-contiguous, writeable copies (float64, the screen's flags
        uint8), so that every call has the one signature the kernel is compiled (and cached) for;
        a read-only array (a broadcast view) would compile it again, for seconds."""
        def f(a, dtype=float):
            return np.array(a, dtype=dtype, order="C")

        weights = f([self.beta[0], self.beta[2], self.beta_r, self.beta_t, self.beta[1]], dtype=float)
        t = self.turns
        turn = np.zeros(6) if t is None else f([1.0, t.v_nom, t.v_outer, t.a_turn, t.r_f, t.a_ramp or 0.0], dtype=float)
        c = self.cylinders
        cyl = np.zeros((0, 4)) if c is None else f(c.cylinders, dtype=float)
        safe = np.zeros((1, 0)) if c is None else f(c.safe_radius, dtype=float)
        sc = self.screen
        near = np.zeros((1, 1), dtype=np.uint8) if sc is None else f(sc.near, dtype=np.uint8)
        screen = (f([0.0, 0.0, 1.0, 0.0, 0.0]) if sc is None else
                  f([sc.x0, sc.y0, sc.cell, 1.0, float(sc.structures)], dtype=float))
        st = self.structures
        edges, rows = [], []
        for solid, box in zip(st.solids, st.boxes) if st is not None else ():
            rows.append([len(edges), len(edges) + len(solid.edges), solid.base, solid.top, *box])
            edges += solid.edges
        clear_h = np.zeros(1) if st is None else f(st.clear_h, dtype=float)
        clear_v = 1.0 if st is None else float(st.clear_v)
        return (weights, f(self.z_band, dtype=float), f(np.reshape(self.iwps_xy, (-1, 2)), dtype=float), turn, cyl,
                safe, near, screen, f(np.reshape(edges, (-1, 5)), dtype=float), f(np.reshape(rows, (-1, 10)), dtype=float),
                clear_h, clear_v)

    def total_of_samples(self, p: np.ndarray, bound: np.ndarray | None = None,
                         out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`total` of path-major samples ``p`` (3, n, L+1), ENU m
        (:meth:`planning.path.PathLayout.sample_path_major`), by the compiled kernel
        (:mod:`planning.cost_kernel`): the same values bit for bit, some times faster.  ``out``:
        an (n,) array to write J into."""
        swarm_total = _kernel()
        p = _writeable(p)
        n = p.shape[1]
        b = np.full(n, np.inf) if bound is None else _writeable(bound)
        if b.shape != (n,):
            raise ValueError(f"bound must have shape ({n},), got {b.shape}")
        out = np.empty(n) if out is None else out
        swarm_total(p, b, *self.kernel_arrays, out)
        return out

    def term(self, key: str, seg: Segments) -> np.ndarray:
        """One term, "J1" ... "JT", of the segments ``seg``."""
        if key == "J1":
            return path_length(None, seg)
        if key == "J2":
            return site_violation(seg, self.cylinders, self.structures, self.screen)
        if key == "J3":
            return altitude_cost(None, *self.z_band, seg)
        if key == "JR":
            return iwp_attraction(None, self.iwps_xy, seg)
        if key == "JT":
            return turn_cost(None, self.turns, seg)
        raise KeyError(key)

    def terms(self, seg: Segments) -> dict[str, np.ndarray]:
        """J1, J2, J3, JR, JT of the segments ``seg``, (n,) each."""
        return {key: self.term(key, seg) for key in ("J1", "J2", "J3", "JR", "JT")}

    def total(self, seg: Segments, bound: np.ndarray | None = None) -> np.ndarray:
        """J of the segments ``seg`` (n,), as :func:`total_cost` of :meth:`terms`.

        With ``bound`` ((n,); a particle's personal best): J, bit for bit, for every path whose J
        is below its bound, and for the others some value >= the bound.  Every term is >= 0 and
        rounding is monotonic, so a partial sum that reaches the bound proves the whole does:
        the cheap terms (J1, J3, J_R) are summed for every path, J_T only for the paths still
        below their bound, and J2, the dearest, only for those still below it after J_T.  A term
        gives a path the same value whichever paths it is evaluated with (:meth:`Segments.take`),
        so an optimiser that only compares costs with personal bests runs exactly as on J."""
        w = (self.beta, self.beta_r, self.beta_t)
        if bound is None:
            return total_cost(self.terms(seg), *w)
        bound = np.asarray(bound, dtype=float)
        out = total_cost({key: self.term(key, seg) for key in ("J1", "J3", "JR")}, *w)
        idx = np.flatnonzero(out < bound)  # the paths still below their bound
        # then J_T and J2, in TERM_ORDER, each for the paths still below
        for key, weight, blocks in (("JT", self.beta_t, {"d": 2, "hs": 1}), ("J2", self.beta[1], {"m": 3})):
            if idx.size == 0:
                break
            if weight:
                # most paths left: the term for all of them is cheaper than copying those out
                part = (self.term(key, seg)[idx] if idx.size > TAKE_SHARE * seg.n else
                        self.term(key, seg.take(idx, blocks)))
                part *= weight
                part += out[idx]
                out[idx] = part
                idx = idx[part < bound[idx]]
        return out

