"""J for a whole swarm in one compiled pass (numba), path by path.

:class:`planning.costs.CostModel` defines J, term by term over numpy blocks.  An optimiser
evaluates it 15 100 times a plan, and there numpy's cost per call (some 120 calls an
evaluation, over (L, n) planes) was most of the planning time.  :func:`swarm_total` computes
the same J from the same samples in one compiled loop: each path's segments once, J1, J3 and
J_R, then J_T only while the path is still below its bound, then J2 only while it still is
(:meth:`planning.costs.CostModel.total`'s early stop).  Every operation is the one numpy does,
in the same order: the sums run over the segments in turn, as numpy's reductions over the
swarm's non-contiguous axis do, and J2 sums its cylinder pairs cylinder by cylinder, then adds
each polygon solid's own sum, as its ``bincount``s do.  So it gives the same J bit for bit
(tests/test_cost_kernel.py), and a plan is the same plan either way.

Units: ENU metres, m/s, m/s^2; each term as in :mod:`planning.costs`.  It takes arrays only
(:meth:`planning.costs.CostModel.kernel_arrays` makes them once per problem), so that it
compiles once: ``cache=True`` keeps the machine code in ``__pycache__`` beside this file (or
numba's user-wide cache where that is not writable), and a process loads it in about half a
second the first time it plans.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .turn_angle import turn_angle

# The screen's flags, as literals: numba freezes a global's value into the cached machine code
# and would not see a change made in another file; planning.costs checks them against its own
# (NEAR_CYLINDER, NEAR_STRUCTURE) when it first loads this module, and refuses to go on if they differ.
NEAR_CYLINDER = 1
NEAR_STRUCTURE = 2


@njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def _inside(edges, e0, e1, x, y):
    """Whether the point (x, y) lies inside the polygon whose rings' edges (outline and holes) are
    ``edges[e0:e1]``: the even-odd rule, as shapely.contains_xy away from the outline (on it,
    the distance is 0 and the sign does not matter)."""
    inside = False
    for e in range(e0, e1):
        ax = edges[e, 0]
        ay = edges[e, 1]
        bx = ax + edges[e, 2]
        by = ay + edges[e, 3]
        if (ay > y) != (by > y):
            xc = ax + (y - ay) * (bx - ax) / (by - ay)
            if x < xc:
                inside = not inside
    return inside


@njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def swarm_total(p, bound, weights, z_band, iwps, turn, cyl, safe_radius, near, screen,
                edges, solids, clear_h, clear_v, out):
    """J of every path of the swarm into ``out`` (n,).

    p (3, n, L+1): samples, path-major (component, path, sample), ENU m
    (:meth:`planning.path.PathLayout.sample_path_major`).
    bound (n,): a path whose partial sum reaches its bound stops there (some value >= it);
    +inf everywhere: J of every path.
    weights (5,): beta1, beta3, beta_R, beta_T, beta2 (J1, J3, J_R, J_T, J2: the order J sums
    its terms in); a zero weight leaves its term out.
    z_band (2,): z_min, z_max.  iwps (M, 2).
    turn (6,): enabled (0/1), V, v_outer, a_turn, r_F, a_ramp (0: no ramp term).
    cyl (K, 4) east, north, radius, height; safe_radius (L, K).
    near (nx, ny) uint8 screen flags; screen (5,): x0, y0, cell, used (0/1), structures (0/1).
    edges (E, 5) every polygon solid's edges (a_x, a_y, e_x, e_y, 1/|e|^2);
    solids (S, 10): first edge, end edge, base, top, then the grown box x0, y0, x1, y1, z0, z1
    (as in StructureClearance.boxes: outside it a midpoint clears the solid); clear_h (L,),
    clear_v: the clearances of planning.costs.StructureClearance.
    """
    L = p.shape[2] - 1
    n = p.shape[1]
    K = cyl.shape[0]
    S = solids.shape[0]
    M = iwps.shape[0]
    w1, w3, wr, wt, w2 = weights[0], weights[1], weights[2], weights[3], weights[4]
    z_min, z_max = z_band[0], z_band[1]
    nx, ny = near.shape[0], near.shape[1]
    inv_cell = 1.0 / screen[2]
    use_screen = screen[3] != 0.0
    screen_structures = screen[4] != 0.0
    # J_T's constants, as planning.costs.turn_cost has them
    V, v_out, a_turn, r_f, a_ramp = turn[1], turn[2], turn[3], turn[4], turn[5]
    if turn[0] != 0.0:
        k_star = a_turn / (V * V)
        if r_f > 0:
            k_star = min(k_star, (v_out / V - 1.0) / r_f)
        c_bound = k_star / (0.5 * np.pi)
        c_sqrt = V / math.sqrt(a_turn)
        c_lin = V * r_f / v_out
        c_off = V / v_out
    else:
        k_star = c_bound = c_sqrt = c_lin = c_off = 0.0
    r_max2 = np.empty(K)
    for k in range(K):
        r = 0.0
        for l in range(L):
            r = max(r, safe_radius[l, k])
        r_max2[k] = r * r + 1e-6
    dx = np.empty(L)
    dy = np.empty(L)
    mx = np.empty(L)
    my = np.empty(L)
    mz = np.empty(L)
    h = np.empty(L)
    s3 = np.empty(L)
    acc = np.empty(L)
    flag = np.empty(L, dtype=np.uint8)
    cand = np.empty(L, dtype=np.int64)
    want_jr = wr != 0.0 and M > 0
    for i in range(n):
        # the segments, in loops without sums (so that they compile to vector instructions)
        for l in range(L):
            ax = p[0, i, l + 1] - p[0, i, l]
            ay = p[1, i, l + 1] - p[1, i, l]
            az = p[2, i, l + 1] - p[2, i, l]
            dx[l] = ax
            dy[l] = ay
            mx[l] = (p[0, i, l + 1] + p[0, i, l]) * 0.5
            my[l] = (p[1, i, l + 1] + p[1, i, l]) * 0.5
            mz[l] = (p[2, i, l + 1] + p[2, i, l]) * 0.5
            h2 = ax * ax + ay * ay
            h[l] = math.sqrt(h2)
            s3[l] = math.sqrt(az * az + h2)
        if want_jr:
            for k in range(M):
                cx, cy = iwps[k, 0], iwps[k, 1]
                for l in range(L):
                    ex = mx[l] - cx
                    ey = my[l] - cy
                    r = math.sqrt(ex * ex + ey * ey)
                    acc[l] = r if k == 0 else acc[l] + r
        # then J1, J3 and J_R, each summed over the segments in turn
        j1 = 0.0
        j3 = 0.0  # exactly 0 for a path in the band throughout (every excess 0)
        lo = np.inf
        jr = 0.0
        hsum = 0.0
        for l in range(L):
            z = mz[l]
            j1 += s3[l]
            j3 += max(z - z_max, 0.0) + max(z_min - z, 0.0)
            lo = min(lo, z)
        if want_jr:
            for l in range(L):
                jr += acc[l] * h[l]
                hsum += h[l]
        if lo <= 0.0:
            j3 = np.inf
        if want_jr:
            jr = jr / max(hsum, 1e-12) / M
        # J = beta1 J1 + beta3 J3 + beta_R J_R + ..., a term with a zero weight left out (0.0 + a
        # is a, bit for bit, as numpy's sum starting from its first term)
        total = 0.0
        if w1 != 0.0:
            total += w1 * j1
        if w3 != 0.0:
            total += w3 * j3
        if wr != 0.0:
            total += wr * jr
        if not total < bound[i]:
            out[i] = total
            continue
        if wt != 0.0:
            jt = 0.0
            if turn[0] != 0.0 and L >= 2:
                q_max = 1.0
                for l in range(L - 1):
                    cross = dx[l] * dy[l + 1] - dy[l] * dx[l + 1]
                    dot = dx[l] * dx[l + 1] + dy[l] * dy[l + 1]
                    ds = (h[l] + h[l + 1]) * 0.5
                    if k_star > 0.0 and dot > 0.0 and not (abs(cross) > h[l] * h[l + 1] * ds * c_bound):
                        continue
                    kappa = turn_angle(cross, dot) / max(ds, 1e-9)
                    q = math.sqrt(kappa) * c_sqrt
                    q = max(q, kappa * c_lin + c_off)
                    q = max(q, 1.0)
                    jt += (q - 1.0) * ds
                    q_max = max(q_max, q)
                if a_ramp != 0.0:
                    dv = V - V / q_max
                    jt += dv * dv / a_ramp
            total = wt * jt + total
            if not total < bound[i]:
                out[i] = total
                continue
        if w2 != 0.0 and K + S > 0:
            nc = 0  # the midpoints the screen flags near a cylinder, in order
            for l in range(L):
                if use_screen:
                    fi = min(max(int((mx[l] - screen[0]) * inv_cell), 0), nx - 1)
                    fj = min(max(int((my[l] - screen[1]) * inv_cell), 0), ny - 1)
                    flag[l] = near[fi, fj]
                else:
                    flag[l] = NEAR_CYLINDER | NEAR_STRUCTURE
                if flag[l] & NEAR_CYLINDER:
                    cand[nc] = l
                    nc += 1
            cyl_sum = 0.0
            for k in range(K):
                ox, oy, rad, top = cyl[k, 0], cyl[k, 1], cyl[k, 2], cyl[k, 3]
                for c in range(nc):
                    l = cand[c]
                    ex = mx[l] - ox
                    ey = my[l] - oy
                    ex = ex * ex
                    ey = ey * ey
                    ex += ey
                    if not (ex < r_max2[k]):
                        continue
                    d = math.sqrt(ex)
                    if mz[l] > top:
                        over = max(mz[l] - top, 0.0)
                        rim = max(d - rad, 0.0)
                        d = rad + math.sqrt(rim * rim + over * over)
                    d = d / safe_radius[l, k]
                    cyl_sum += max(1.0 - d, 0.0)
            extra = 0.0
            for s in range(S):
                bx0, by0, bx1, by1, bz0, bz1 = solids[s, 4], solids[s, 5], solids[s, 6], solids[s, 7], solids[s, 8], solids[s, 9]
                e0, e1 = int(solids[s, 0]), int(solids[s, 1])
                base, topz = solids[s, 2], solids[s, 3]
                part = 0.0
                for l in range(L):
                    if screen_structures and not (flag[l] & NEAR_STRUCTURE):
                        continue
                    x, y, z = mx[l], my[l], mz[l]
                    if not (z > bz0 and z < bz1 and x > bx0 and x < bx1 and y > by0 and y < by1):
                        continue
                    best = np.inf
                    for e in range(e0, e1):
                        px = x - edges[e, 0]
                        py = y - edges[e, 1]
                        ex, ey = edges[e, 2], edges[e, 3]
                        t = min(max((px * ex + py * ey) * edges[e, 4], 0.0), 1.0)
                        px -= t * ex
                        py -= t * ey
                        best = min(best, px * px + py * py)
                    s_h = math.sqrt(best)
                    if _inside(edges, e0, e1, x, y):
                        s_h = -s_h
                    ch = clear_h[l]
                    pen_h = ch - s_h
                    pen_v = clear_v - max(base - z, z - topz)
                    if pen_h > 0.0 and pen_v > 0.0:
                        part += min(pen_h / ch, pen_v / clear_v)
                extra += part
            j2 = (cyl_sum + extra) / (L * (K + S))
            total = w2 * j2 + total
        out[i] = total
