"""Centroid path encoding: fixed nodes, free waypoints and the spline through them.

The centroid path runs start -> [approach A_j, IWP_j, departure D_j for each gap j] -> goal.
A_j and D_j lie on the gap's passage axis ``approach_distance`` before and ``departure_distance``
after the IWP, so the formation crosses every gap straight and square, and they are the
waypoints at which the reconfiguration starts (t1) and ends (t4).

The ``waypoints`` free nodes (paper: 7) are shared out over the free legs (start -> A_1,
D_j -> A_{j+1}, D_M -> goal) in proportion to leg length, at evenly spaced stations along each
leg.  The decision vector holds, for each free node, its sideways offset from the leg (m,
positive to the left) and its altitude (m), then one altitude per gap (A, IWP and D share it).

The path is the natural cubic spline through all nodes with knots at the nominal chord lengths
(:mod:`planning.spline_basis`).
Because the knots are fixed, a sampled path is a fixed linear map of the nodes, and the nodes an
affine map of the decision vector: the swarm is decoded with two small products per component
(:meth:`PathLayout.sample`, :meth:`PathLayout.sample_major`), computed in one fixed order
(:mod:`planning.sampling_kernel`), not by BLAS, so that a seed plans the same path bit for bit
on any processor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.interpolate import make_interp_spline

from .geometry import smoothstep5
from .sampling_kernel import affine_path_major, affine_sample_major
from .scratch import Scratch, empty
from .spline_basis import natural_cubic_basis

ALONG_SHARE = 0.45  # a free waypoint slides along its leg at most this share of the spacing either way
# Two neighbours then stay at least 0.1 of their nominal spacing apart, so they cannot swap.  So
# close, the spline (its knots fixed at the nominal spacing) nearly stops and kinks there: J_T
# charges the braking that needs (planning.costs.turn_cost) and the trajectory flies it within
# the limits (planning.trajectory).  20 seeds of the five shipped missions: 100 of 100 plans pass
# the checker, the optimum 0.01-0.1 m shorter than at 0.2 (benchmarks/planner.py).


@dataclass(frozen=True)
class GapPlan:
    """A gap in the path: its geometry and chosen shape, with node indices and knot positions."""

    index: int
    labels: tuple[str, str]
    iwp: np.ndarray            # (2,) ENU
    axis: np.ndarray           # (2,) unit direction of travel through the gap
    width: float
    shape: object              # planning.formation.Shape
    inspect: tuple[int, ...]   # obstacle indices photographed while the shape is held
    node_a: int
    node_iwp: int
    node_d: int


@dataclass
class PathLayout:
    """Everything needed to turn a decision vector into a sampled centroid path."""

    nodes_fixed: np.ndarray      # (n_nodes, 3) with free entries as nominal values
    free_nodes: np.ndarray       # (F,) node indices of free waypoints
    free_base: np.ndarray        # (F, 2) station of each free waypoint on its leg
    free_left: np.ndarray        # (F, 2) unit left vector of its leg
    free_along: np.ndarray       # (F, 2) unit vector along its leg (the waypoint's second freedom)
    gap_nodes: np.ndarray        # (G, 3) node indices (A, IWP, D) of each gap
    lower: np.ndarray
    upper: np.ndarray
    knots: np.ndarray            # (n_nodes,) nominal chord length at each node (m)
    u_samples: np.ndarray        # (L+1,) spline parameter of each sample
    basis: np.ndarray            # (L+1, n_nodes): samples = basis @ nodes
    gaps: list[GapPlan]
    blend: np.ndarray            # (G, L+1) reconfiguration blend factor of each sample

    @property
    def dimension(self) -> int:
        return self.lower.size

    def decode(self, x: np.ndarray) -> np.ndarray:
        """Decision vectors (n, d) -> path nodes (n, n_nodes, 3), ENU metres."""
        x = np.atleast_2d(x)
        n = x.shape[0]
        f = self.free_nodes.size
        nodes = np.broadcast_to(self.nodes_fixed, (n, *self.nodes_fixed.shape)).copy()
        if f:
            lat, z, along = x[:, 0:3 * f:3], x[:, 1:3 * f:3], x[:, 2:3 * f:3]
            nodes[:, self.free_nodes, :2] = (self.free_base[None] + lat[..., None] * self.free_left[None]
                                             + along[..., None] * self.free_along[None])
            nodes[:, self.free_nodes, 2] = z
        if self.gap_nodes.size:
            nodes[:, self.gap_nodes, 2] = x[:, 3 * f:, None]
        return nodes

    def sample(self, x: np.ndarray) -> np.ndarray:
        """Decision vectors (n, d) -> sampled paths (n, L+1, 3), ENU metres.

        The result is a view of a component-major (3, n, L+1) array (:meth:`sample_path_major`),
        so ``paths[..., c]`` is contiguous: the cost terms work per component and run several
        times faster so."""
        return np.moveaxis(self.sample_path_major(x), 0, -1)

    @cached_property
    def _sample_map(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per ENU component, decoding being affine in x: the map A (d+1, k+1) from [x, 1] to
        the k distinct moving node coordinates and 1, W (L+1, k+1) from those to the samples
        (m), and W transposed (k+1, L+1), each C-contiguous.  Nodes that move alike (a gap's A, IWP and D share its altitude) are one
        column, their basis columns summed; W's last column is the nominal path (x = 0)."""
        d = self.dimension
        base = self.decode(np.zeros((1, d)))[0]                  # (n_nodes, 3)
        unit = self.decode(np.eye(d)) - base                      # (d, n_nodes, 3): each entry's effect
        out = []
        for c in range(3):
            moved = np.flatnonzero(np.any(unit[:, :, c] != 0.0, axis=0))
            cols, group = np.unique(unit[:, moved, c], axis=1, return_inverse=True)
            k = cols.shape[1]
            a = np.zeros((d + 1, k + 1))
            a[:d, :k] = cols
            a[d, k] = 1.0
            w = np.zeros((self.basis.shape[0], k + 1))
            np.add.at(w.T, np.ravel(group), self.basis[:, moved].T)
            # the nominal path: every node's nominal coordinate, each sample a correctly rounded
            # sum (not a BLAS product, whose rounding depends on the processor's kernel)
            w[:, k] = [math.fsum(row) for row in self.basis * base[:, c]]
            out.append((a, np.ascontiguousarray(w), np.ascontiguousarray(w.T)))
        return out

    def _augmented(self, x: np.ndarray) -> np.ndarray:
        """Decision vectors (n, d) with a trailing 1: (n, d+1)."""
        x = np.atleast_2d(x)
        n, d = x.shape
        xa = np.empty((n, d + 1))
        xa[:, :d] = x
        xa[:, d] = 1.0
        return xa

    def sample_major(self, x: np.ndarray, scratch: Scratch | None = None) -> np.ndarray:
        """Decision vectors (n, d) -> sampled paths, sample-major: (3, L+1, n), ENU m, [c, l, i]
        component c of sample l of path i.  The same values as :meth:`sample_path_major`, bit
        for bit (:mod:`planning.sampling_kernel`; :class:`planning.costs.Segments` takes the
        swarm's segments from it).  With a ``scratch``, the result is its array "samples"."""
        xa = self._augmented(x)
        p = empty(scratch, "samples", (3, self.basis.shape[0], xa.shape[0]))
        for c, (a, w, _wt) in enumerate(self._sample_map):
            affine_sample_major(xa, a, w, p[c])
        return p

    def sample_path_major(self, x: np.ndarray, scratch: Scratch | None = None) -> np.ndarray:
        """Decision vectors (n, d) -> sampled paths, path-major: (3, n, L+1), ENU m, [c, i, l]
        component c of sample l of path i (what :mod:`planning.cost_kernel` reads).  The same
        values as :meth:`sample_major`, transposed, bit for bit; with a ``scratch``, the result
        is its array "samples.path"."""
        xa = self._augmented(x)
        p = empty(scratch, "samples.path", (3, xa.shape[0], self.basis.shape[0]))
        for c, (a, _w, wt) in enumerate(self._sample_map):
            affine_path_major(xa, a, wt, p[c])
        return p

    def spline(self, x: np.ndarray):
        """The centroid path for one decision vector as a scipy BSpline of the chord parameter."""
        nodes = self.decode(x)[0]
        return make_interp_spline(self.knots, nodes, k=3, bc_type="natural")  # :attr:`basis`'s spline


def _allocate(counts_total: int, lengths: list[float]) -> list[int]:
    """Share ``counts_total`` waypoints over legs in proportion to length (largest remainder)."""
    if not lengths:
        return []
    total = sum(lengths)
    raw = [counts_total * L / total if total > 0 else 0 for L in lengths]
    out = [int(np.floor(r)) for r in raw]
    rest = counts_total - sum(out)
    order = sorted(range(len(raw)), key=lambda i: raw[i] - out[i], reverse=True)
    for i in order[:rest]:
        out[i] += 1
    return out


def _lateral_bounds(base: np.ndarray, left: np.ndarray, box: tuple[float, float, float, float],
                    limit: float) -> tuple[float, float]:
    """Symmetric interval [-r, r] of t with base + t*left inside the box (e0, e1, n0, n1) and
    r <= limit.  Symmetric, so the straight leg is the centre of the angle encoding (theta = 0),
    where x = f(theta) is steepest; a lopsided box would put the arcsine-shaped density of
    theta-PSO's initial swarm far off to one side."""
    lo, hi = -limit, limit
    for k, (a, b) in enumerate(((box[0], box[1]), (box[2], box[3]))):
        if abs(left[k]) < 1e-12:
            continue
        t1, t2 = (a - base[k]) / left[k], (b - base[k]) / left[k]
        lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
    r = max(0.0, min(-lo, hi))
    return -r, r


def build_layout(*, start: np.ndarray, goal: np.ndarray, gaps: list[dict], waypoints: int,
                 z_band: tuple[float, float], box: tuple[float, float, float, float],
                 lateral_range: float, transition: float, sample_spacing: float) -> PathLayout:
    """Lay out the path nodes and the search box.

    ``gaps`` is an ordered list of dicts with keys iwp, axis (already pointing the way of
    travel), width, labels, shape, inspect, approach and departure (distances, m).  ``box`` is the region waypoints must stay in
    (the workspace shrunk by the formation radius), ENU metres.
    """
    anchors = [("start", start[:2])]
    for g in gaps:
        a = g["iwp"] - g["approach"] * g["axis"]
        d = g["iwp"] + g["departure"] * g["axis"]
        anchors += [("A", a), ("IWP", g["iwp"]), ("D", d)]
    anchors.append(("goal", goal[:2]))
    # free legs: between consecutive anchors except A->IWP and IWP->D
    free_legs = [i for i in range(len(anchors) - 1) if anchors[i][0] in ("start", "D")]
    lengths = [float(np.linalg.norm(anchors[i + 1][1] - anchors[i][1])) for i in free_legs]
    counts = dict(zip(free_legs, _allocate(waypoints, lengths)))

    nodes_xy, kinds, free_nodes, free_base, free_left, free_along, bounds, slides = [], [], [], [], [], [], [], []
    for i, (kind, p) in enumerate(anchors):
        nodes_xy.append(p)
        kinds.append(kind)
        k = counts.get(i, 0)
        if k:
            q = anchors[i + 1][1]
            leg = q - p
            length = float(np.linalg.norm(leg))
            direction = leg / length if length > 0 else np.array([1.0, 0.0])
            left = np.array([-direction[1], direction[0]])
            for s in range(1, k + 1):
                base = p + leg * s / (k + 1)
                free_nodes.append(len(nodes_xy))
                free_base.append(base)
                free_left.append(left)
                free_along.append(direction)
                bounds.append(_lateral_bounds(base, left, box, lateral_range))
                slides.append(ALONG_SHARE * length / (k + 1))
                nodes_xy.append(base)
                kinds.append("free")
    nodes_xy = np.array(nodes_xy)

    # nominal altitude: linear from start to goal along the chain
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(nodes_xy, axis=0), axis=1))])
    z_nom = np.interp(chord, [0, chord[-1]], [start[2], goal[2]])
    nodes_fixed = np.column_stack([nodes_xy, z_nom])
    nodes_fixed[0, 2], nodes_fixed[-1, 2] = start[2], goal[2]
    knots = chord
    if np.any(np.diff(knots) <= 1e-6):
        raise ValueError("two path nodes coincide (a gap's approach or departure point lies on another node)")

    gap_nodes = []
    idx = 0
    gap_plans = []
    for j, g in enumerate(gaps):
        ia = kinds.index("A", idx)
        gap_nodes.append((ia, ia + 1, ia + 2))
        idx = ia + 3
        gap_plans.append(GapPlan(index=j, labels=tuple(g["labels"]), iwp=g["iwp"], axis=g["axis"],
                                 width=g["width"], shape=g["shape"], inspect=tuple(g["inspect"]),
                                 node_a=ia, node_iwp=ia + 1, node_d=ia + 2))
    gap_nodes = np.array(gap_nodes, dtype=int).reshape(-1, 3)

    lower = []
    upper = []
    for (lo, hi), slide in zip(bounds, slides):
        lower += [lo, z_band[0], -slide]
        upper += [hi, z_band[1], slide]
    for _ in gaps:
        lower.append(z_band[0])
        upper.append(z_band[1])

    n_samples = max(int(np.ceil(knots[-1] / sample_spacing)), 4)
    u = np.union1d(np.linspace(0.0, knots[-1], n_samples + 1), knots)
    basis = natural_cubic_basis(knots, u)  # elementwise, not LAPACK: the same on any processor

    blend = np.zeros((len(gap_plans), u.size))
    for j, gp in enumerate(gap_plans):
        ua, ui, ud = knots[gp.node_a], knots[gp.node_iwp], knots[gp.node_d]
        u2, u3 = ui - transition, ui + transition
        rise = smoothstep5((u - ua) / max(u2 - ua, 1e-9))
        fall = 1.0 - smoothstep5((u - u3) / max(ud - u3, 1e-9))
        blend[j] = np.where(u < ui, rise, fall) * ((u >= ua) & (u <= ud))

    return PathLayout(nodes_fixed=nodes_fixed, free_nodes=np.array(free_nodes, dtype=int),
                      free_base=np.array(free_base).reshape(-1, 2), free_left=np.array(free_left).reshape(-1, 2),
                      free_along=np.array(free_along).reshape(-1, 2),
                      gap_nodes=gap_nodes, lower=np.array(lower, dtype=float), upper=np.array(upper, dtype=float),
                      knots=knots, u_samples=u, basis=basis, gaps=gap_plans, blend=blend)
