"""Cost terms of the formation path (paper, Section II and Eq. 9/11), vectorised over a swarm.

Every function takes ``paths`` of shape (n, L+1, 3): n candidate centroid paths, each sampled
at L+1 nodes P_{i,0..L} in ENU metres, and returns an (n,) array.  The terms only need the
paths' segments (:class:`Segments`): given ``seg``, ``paths`` may be None.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import cylinder_distance
from .site import Solid


@dataclass(frozen=True)
class Segments:
    """The L segments of n sampled paths, computed once for every term: components dx, dy, dz,
    midpoints mx, my, mz (ENU m) and horizontal / 3-D lengths h, s (m); each (n, L)."""

    dx: np.ndarray
    dy: np.ndarray
    dz: np.ndarray
    mx: np.ndarray
    my: np.ndarray
    mz: np.ndarray
    h: np.ndarray
    s: np.ndarray

    @classmethod
    def of(cls, paths: np.ndarray) -> "Segments":
        x, y, z = paths[..., 0], paths[..., 1], paths[..., 2]
        return cls.from_components((x[:, 1:] - x[:, :-1], y[:, 1:] - y[:, :-1], z[:, 1:] - z[:, :-1],
                                    0.5 * (x[:, 1:] + x[:, :-1]), 0.5 * (y[:, 1:] + y[:, :-1]),
                                    0.5 * (z[:, 1:] + z[:, :-1])))

    @classmethod
    def from_components(cls, comp) -> "Segments":
        """From dx, dy, dz, mx, my, mz ((6, n, L) or six (n, L) arrays; e.g.
        :meth:`planning.path.PathLayout.segment_components`)."""
        dx, dy, dz, mx, my, mz = comp
        h2 = dx * dx + dy * dy
        s2 = dz * dz
        s2 += h2
        return cls(dx=dx, dy=dy, dz=dz, mx=mx, my=my, mz=mz, h=np.sqrt(h2, out=h2), s=np.sqrt(s2, out=s2))

    @property
    def n(self) -> int:
        """Number of paths."""
        return self.dx.shape[0]

    @property
    def L(self) -> int:
        """Number of segments per path."""
        return self.dx.shape[1]


def path_length(paths: np.ndarray | None, seg: Segments | None = None) -> np.ndarray:
    """J1 (Eq. 3): sum of the L segment lengths, metres."""
    seg = seg or Segments.of(paths)
    return seg.s.sum(axis=1)


@dataclass(frozen=True)
class StructureClearance:
    """What J2 needs of the polygon solids (prisms, slabs): the solids, the horizontal clearance
    c_h,l the centroid must keep from a footprint at segment l ((L,) m: r_Q + the formation's
    half-width there, + the planning margin) and the vertical clearance c_v (m: r_Q + the
    formation's vertical half-extent, + the margin)."""

    solids: tuple[Solid, ...]
    clear_h: np.ndarray
    clear_v: float


def structure_violation(paths: np.ndarray | None, sc: StructureClearance | None, seg: Segments | None = None,
                        cand: np.ndarray | None = None) -> np.ndarray:
    """The polygon solids' share of J2's sum (not yet divided by L K), dimensionless, (n,).

    The formation fits in a vertical cylinder of radius c_h,l - r_Q and half-height c_v - r_Q
    about its centroid, so it clears a solid F x [base, top] with r_Q to spare unless the
    segment midpoint lies in the solid grown by that cylinder (F grown by c_h,l, times
    [base - c_v, top + c_v]), where s_h < c_h,l and s_v < c_v (:mod:`planning.site`).  The
    violation there is the depth into the grown solid relative to its margin,
    min((c_h,l - s_h) / c_h,l, (c_v - s_v) / c_v): 1 when the midpoint reaches the solid's
    surface, 0 when it is clear (Eq. 4's 1 - d / r^S for a cylinder of radius 0).

    ``cand``: flat indices (into the n x L midpoints) of the only midpoints that may be near a
    solid (:meth:`SiteScreen.flags`); None: all."""
    seg = seg or Segments.of(paths)
    n, L = seg.n, seg.L
    out = np.zeros(n)
    if sc is None or not sc.solids:
        return out
    if cand is None:
        cand = np.arange(n * L)
    if cand.size == 0:
        return out
    mx, my, mz = seg.mx.ravel()[cand], seg.my.ravel()[cand], seg.mz.ravel()[cand]
    grow = float(np.max(sc.clear_h))
    for solid in sc.solids:
        x0, y0, x1, y1 = solid.bounds
        near = np.flatnonzero((mz > solid.base - sc.clear_v) & (mz < solid.top + sc.clear_v) & (mx > x0 - grow)
                              & (mx < x1 + grow) & (my > y0 - grow) & (my < y1 + grow))
        if near.size == 0:
            continue
        i, l = np.divmod(cand[near], L)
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
            near[np.hypot(cx[:, None] - ox, cy[None, :] - oy) < rk + half_diag + 1e-6] |= NEAR_CYLINDER
        if structures is not None and structures.solids:
            grow = float(np.max(structures.clear_h)) + half_diag + 1e-6
            for solid in structures.solids:
                bx0, by0, bx1, by1 = solid.bounds
                near[np.ix_((cx > bx0 - grow) & (cx < bx1 + grow), (cy > by0 - grow) & (cy < by1 + grow))] |= NEAR_STRUCTURE
        near[[0, -1], :] = NEAR_CYLINDER | NEAR_STRUCTURE
        near[:, [0, -1]] = NEAR_CYLINDER | NEAR_STRUCTURE
        return cls(x0=float(x0), y0=float(y0), cell=float(cell), near=near,
                   structures=structures is not None and bool(structures.solids))

    def flags(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The flags of the cells holding the points (1-D x, y, m)."""
        nx, ny = self.near.shape
        inv = 1.0 / self.cell
        fx = (x - self.x0) * inv
        fy = (y - self.y0) * inv
        # clipped into the raster, a point off it lands in the (flagged) outer ring; on it,
        # truncation is the floor
        np.clip(fx, 0.0, nx - 0.5, out=fx)
        np.clip(fy, 0.0, ny - 0.5, out=fy)
        idx = fx.astype(np.intp)
        idx *= ny
        idx += fy.astype(np.intp)
        return self.near.ravel()[idx]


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
    n, L = seg.n, seg.L
    n_struct = len(structures.solids) if structures is not None else 0
    mx, my = seg.mx.ravel(), seg.my.ravel()
    flags = screen.flags(mx, my) if screen is not None else None
    extra = np.zeros(n)
    if n_struct:
        screened = flags is not None and screen.structures
        extra = structure_violation(None, structures, seg, np.flatnonzero(flags & NEAR_STRUCTURE) if screened else None)
    if obstacles.shape[0] == 0:
        return extra / (L * n_struct) if n_struct else extra
    K = obstacles.shape[0] + n_struct
    sr = np.broadcast_to(safe_radius, (L, obstacles.shape[0]))
    # d_{l,k} >= the horizontal distance h, so only pairs with h < r^S can be violations.
    # Screen every (obstacle, particle, sample) triple against the largest safe radius R_k of
    # each obstacle with one small matrix product,
    #   h^2 - R_k^2 = [-2 o_x, -2 o_y, 1, |o|^2 - R_k^2] . [m_x, m_y, m_x^2 + m_y^2, 1]
    # (m the segment midpoint), then evaluate Eq. 4 exactly on the few candidates only.  With a
    # ``screen`` only the midpoints in its cylinder-flagged cells take part.
    cand = None
    if flags is not None:
        cand = np.flatnonzero(flags & NEAR_CYLINDER)
        if cand.size == 0:
            return extra / (L * K)
        mx, my = mx[cand], my[cand]
    m_aug = np.empty((4, mx.size))
    m_aug[0] = mx
    m_aug[1] = my
    np.multiply(m_aug[0], m_aug[0], out=m_aug[2])
    m_aug[2] += m_aug[1] * m_aug[1]
    m_aug[3] = 1.0
    o = obstacles
    r_max = sr.max(axis=0)
    o_aug = np.column_stack([-2.0 * o[:, 0], -2.0 * o[:, 1], np.ones(o.shape[0]),
                             o[:, 0] ** 2 + o[:, 1] ** 2 - r_max * r_max - 1e-6])
    flat = np.flatnonzero(o_aug @ m_aug < 0.0)
    if flat.size == 0:
        return extra / (L * K)
    k, il = np.divmod(flat, m_aug.shape[1])
    if cand is not None:
        il = cand[il]
    i, l = np.divmod(il, L)
    ok = o[k]
    d = cylinder_distance(seg.mx[i, l], seg.my[i, l], seg.mz[i, l], ok[:, 0], ok[:, 1], ok[:, 2], ok[:, 3])
    v = np.maximum(1.0 - d / sr[l, k], 0.0)
    return (np.bincount(i, weights=v, minlength=n) + extra) / (L * K)


def altitude_cost(paths: np.ndarray | None, z_min: float, z_max: float, seg: Segments | None = None) -> np.ndarray:
    """J3 (Eq. 5): sum over segments of the altitude-band excess of the segment midpoint (m);
    +inf when any midpoint is at or below the ground (z <= 0)."""
    z = (seg or Segments.of(paths)).mz
    lo, hi = z.min(axis=1), z.max(axis=1)
    out = np.zeros(z.shape[0])
    rows = np.flatnonzero((lo < z_min) | (hi > z_max))  # the others are in the band throughout
    if rows.size:
        zr = z[rows]
        out[rows] = (np.maximum(zr - z_max, 0.0) + np.maximum(z_min - zr, 0.0)).sum(axis=1)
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
    if iwps_xy.shape[0] == 0:
        return np.zeros(seg.n)
    x, y = seg.mx, seg.my  # segment midpoints: the midpoint rule of the mean along the path
    acc = None
    for cx, cy in iwps_xy:
        ex, ey = x - cx, y - cy
        ex *= ex
        ey *= ey
        ex += ey
        np.sqrt(ex, out=ex)
        if acc is None:
            acc = ex
        else:
            acc += ex
    acc *= seg.h
    total = np.maximum(seg.h.sum(axis=1), 1e-12)
    return acc.sum(axis=1) / total / iwps_xy.shape[0]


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
    dx, dy, h = seg.dx, seg.dy, seg.h
    ha, hb = h[:, :-1], h[:, 1:]
    # in place where it can be: this runs on every swarm evaluation
    cross = dx[:, :-1] * dy[:, 1:]
    tmp = dy[:, :-1] * dx[:, 1:]
    cross -= tmp
    dot = np.multiply(dx[:, :-1], dx[:, 1:])
    dot += np.multiply(dy[:, :-1], dy[:, 1:], out=tmp)
    ds = ha + hb
    ds *= 0.5
    V = limits.v_nom
    k_star = min(limits.a_turn / (V * V), (limits.v_outer / V - 1.0) / limits.r_f if limits.r_f > 0 else np.inf)
    if k_star <= 0.0:
        i, j = np.nonzero(np.ones_like(ds, dtype=bool))
    else:
        bound = np.multiply(ha, hb, out=tmp)
        bound *= ds
        bound *= k_star / (0.5 * np.pi)
        turning = np.abs(cross) > bound
        turning |= dot <= 0.0
        i, j = np.nonzero(turning)
    if i.size == 0:
        return np.zeros(n)
    d = ds[i, j]
    kappa = np.abs(np.arctan2(cross[i, j], dot[i, j])) / np.maximum(d, 1e-9)
    v = np.minimum(np.sqrt(limits.a_turn / np.maximum(kappa, 1e-12)), limits.v_outer / (1.0 + kappa * limits.r_f))
    np.minimum(v, V, out=v)
    out = np.bincount(i, weights=d * np.maximum(V / np.maximum(v, 1e-6) - 1.0, 0.0), minlength=n)
    if limits.a_ramp:
        # the slowest turn of each path: i is sorted (np.nonzero goes row by row)
        starts = np.flatnonzero(np.r_[True, i[1:] != i[:-1]])
        v_min = np.full(n, V)
        v_min[i[starts]] = np.minimum.reduceat(v, starts)
        out += (V - v_min) ** 2 / limits.a_ramp
    return out


def total_cost(terms: dict[str, np.ndarray], beta: tuple[float, float, float], beta_r: float,
               beta_t: float = 0.0) -> np.ndarray:
    """J = beta1 J1 + beta2 J2 + beta3 J3 + beta_R J_R (Eq. 2 and 9) + beta_T J_T.  ``terms``
    holds J1, J2, J3, JR (and JT) arrays; a zero weight on an infinite term counts as zero, not NaN."""
    out = np.zeros_like(terms["J1"], dtype=float)
    for weight, key in zip((*beta, beta_r, beta_t), ("J1", "J2", "J3", "JR", "JT")):
        if weight and key in terms:
            out = out + weight * terms[key]
    return out


def cost_terms(paths: np.ndarray | None, obstacles: np.ndarray, safe_radius: np.ndarray,
               z_band: tuple[float, float], iwps_xy: np.ndarray, turns: TurnLimits | None = None,
               structures: StructureClearance | None = None, screen: SiteScreen | None = None,
               seg: Segments | None = None) -> dict[str, np.ndarray]:
    """All the terms for a swarm of sampled paths (the segments computed once for all, unless
    given as ``seg``)."""
    seg = seg or Segments.of(paths)
    return {
        "J1": path_length(None, seg),
        "J2": obstacle_violation(None, obstacles, safe_radius, structures, seg, screen),
        "J3": altitude_cost(None, *z_band, seg),
        "JR": iwp_attraction(None, iwps_xy, seg),
        "JT": turn_cost(None, turns, seg),
    }
