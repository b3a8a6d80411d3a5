"""Spherical vector-based PSO (SPSO; Phung & Ha, "Safety-enhanced UAV path planning with
spherical vector-based particle swarm optimization", Applied Soft Computing 107, 2021): a
baseline for θ-PSO in ``benchmarks/planner.py`` (issue 11, point 5).

SPSO encodes a path as a chain of spherical vectors: each free waypoint is the previous one plus
(r cos ψ sin φ, r cos ψ cos φ, r sin ψ) (φ the bearing from north, ψ the elevation, r the
length), and the swarm moves in (r, ψ, φ).  As in the authors' code: r in [0, 2 |leg| / n_leg],
ψ in ±π/4, φ within ±π/4 of the leg's bearing, velocities start at zero and are clamped to half
of each range, a particle leaving the range has that velocity component reversed ("mirroring"),
inertia 1 damped by 0.98 an iteration, c1 = c2 = 1.5; waypoints are clipped to the workspace box
and the altitude band.

Here each free leg of the mission's layout (start → A₁, D_j → A_{j+1}, D_M → goal) is one chain
from its first anchor, with the layout's number of free waypoints on it; the gaps' shared
altitudes are further, Cartesian, dimensions moved by the same update.  The nodes go through the
same spline basis and the same cost as θ-PSO's, so the two are compared on one cost at one
number of evaluations.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .path import PathLayout
from .pso import PSOResult, run_swarm

ANGLE_RANGE = np.pi / 4
VEL_FRACTION = 0.5
W0, W_DAMP, C1, C2 = 1.0, 0.98, 1.5, 1.5


class SphericalEncoding:
    """Decodes SPSO particles (n, 3F + G) — (r, ψ, φ) of each of the F free waypoints, then the
    G gap altitudes — into path nodes of ``layout`` (n, n_nodes, 3), ENU metres."""

    def __init__(self, layout: PathLayout, box: tuple[float, float, float, float], z_band: tuple[float, float]):
        self.layout, self.box, self.z_band = layout, box, z_band
        free = list(layout.free_nodes)
        self.chains: list[tuple[int, list[int], int]] = []  # (anchor node, free nodes in order, end node)
        i = 0
        while i < len(free):
            j = i
            while j + 1 < len(free) and free[j + 1] == free[j] + 1:
                j += 1
            self.chains.append((free[i] - 1, free[i:j + 1], free[j] + 1))
            i = j + 1
        f = len(free)
        lo, hi = [], []
        for anchor, nodes, end in self.chains:
            p, q = layout.nodes_fixed[anchor, :2], layout.nodes_fixed[end, :2]
            bearing = float(np.arctan2(q[0] - p[0], q[1] - p[1]))
            r_max = 2.0 * float(np.linalg.norm(q - p)) / (len(nodes) + 1)
            for _ in nodes:
                lo += [0.0, -ANGLE_RANGE, bearing - ANGLE_RANGE]
                hi += [r_max, ANGLE_RANGE, bearing + ANGLE_RANGE]
        g = layout.gap_nodes.shape[0]
        lo += [z_band[0]] * g
        hi += [z_band[1]] * g
        self.lower, self.upper = np.array(lo, dtype=float), np.array(hi, dtype=float)
        self.f, self.g = f, g

    def nodes(self, y: np.ndarray) -> np.ndarray:
        y = np.atleast_2d(y)
        n = y.shape[0]
        lay = self.layout
        out = np.broadcast_to(lay.nodes_fixed, (n, *lay.nodes_fixed.shape)).copy()
        if self.g:
            out[:, lay.gap_nodes, 2] = y[:, 3 * self.f:, None]
        e0, e1, n0, n1 = self.box
        k = 0
        for anchor, nodes, _ in self.chains:
            prev = out[:, anchor].copy()
            for node in nodes:
                r, psi, phi = y[:, 3 * k], y[:, 3 * k + 1], y[:, 3 * k + 2]
                step = np.stack([r * np.cos(psi) * np.sin(phi), r * np.cos(psi) * np.cos(phi), r * np.sin(psi)], axis=1)
                nxt = prev + step
                nxt[:, 0] = np.clip(nxt[:, 0], e0, e1)
                nxt[:, 1] = np.clip(nxt[:, 1], n0, n1)
                nxt[:, 2] = np.clip(nxt[:, 2], *self.z_band)
                out[:, node] = nxt
                prev = nxt
                k += 1
        return out


def spso(cost_of_nodes: Callable[..., np.ndarray], encoding: SphericalEncoding, *, particles: int,
         iterations: int, rng: np.random.Generator, bounded: bool = False) -> tuple[PSOResult, np.ndarray]:
    """Minimise ``cost_of_nodes`` (nodes (n, n_nodes, 3) -> (n,)) with SPSO; the result (its
    ``x`` in SPSO's own coordinates) and the best path's nodes.  ``bounded``: after the first
    swarm, call ``cost_of_nodes(nodes, bound)`` with the personal bests, as
    :func:`planning.pso.theta_pso` does."""
    lo, hi = encoding.lower, encoding.upper
    n, d = int(particles), lo.size
    vmax = VEL_FRACTION * (hi - lo)
    x = rng.uniform(lo, hi, size=(n, d))
    v = np.zeros((n, d))
    damp = [W0]  # the inertia weight, damped after every iteration

    def move(it, x, v, pbest, pcost, g):
        w = damp[0]
        v = w * v + C1 * rng.random((n, d)) * (pbest - x) + C2 * rng.random((n, d)) * (pbest[g] - x)
        np.clip(v, -vmax, vmax, out=v)
        x = x + v
        out = (x < lo) | (x > hi)
        v[out] = -v[out]
        np.clip(x, lo, hi, out=x)
        damp[0] = w * W_DAMP
        return x, v

    res, best = run_swarm(lambda z, *b: cost_of_nodes(encoding.nodes(z), *b), lambda y: y, x, v, move,
                          iterations=int(iterations), bounded=bounded)
    return res, encoding.nodes(best)[0]
