"""The swarm's sampled paths from its decision vectors, in one fixed order of operations (numba).

A sampled path is an affine map of the decision vector (:attr:`planning.path.PathLayout._sample_map`:
per ENU component, [x, 1] -> the moving node coordinates by a matrix A, then -> the samples by a
matrix W).  Computed with numpy's matrix products, the rounding depends on which BLAS kernel
OpenBLAS picks for the processor and for the shapes at hand (measured: 1.4e-14 m between a
machine's own kernel and OPENBLAS_CORETYPE=Haswell, and between the sample-major and the
path-major products on the same machine), so a plan was only *nearly* the same plan on another
computer.  Here every sample is

    q_k  = sum_j xa_j A_jk          (j = 0, 1, ... in turn)
    s_l  = sum_k q_k W_lk           (k = 0, 1, ... in turn)

in IEEE double arithmetic with no reassociation and no fused multiply-add (numba's default,
``fastmath=False``), whatever the processor and whichever layout is written: so the
sample-major and path-major arrays hold the same numbers bit for bit, and a seed gives the same
plan on every machine.  The inner loops run along the output's contiguous axis, where they
compile to vector instructions without changing any element's order of operations.

Units: whatever A and W map (ENU metres for the planner's layouts).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def _node_coordinates(xa, a, q):
    """q (n, k) = xa (n, d) @ a (d, k), each entry summed over j in turn."""
    n, d = xa.shape
    k1 = a.shape[1]
    for i in range(n):
        for k in range(k1):
            s = xa[i, 0] * a[0, k]
            for j in range(1, d):
                s += xa[i, j] * a[j, k]
            q[i, k] = s


@njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def affine_path_major(xa, a, wt, out):
    """out (n, L+1) [i, l] = sum_k (xa @ a)[i, k] wt[k, l], summed over k in turn.

    xa (n, d): decision vectors with a trailing 1; a (d, k); wt (k, L+1): W transposed,
    C-contiguous."""
    n = xa.shape[0]
    k1, m = wt.shape
    q = np.empty((n, k1))
    _node_coordinates(xa, a, q)
    for i in range(n):
        q0 = q[i, 0]
        for l in range(m):
            out[i, l] = q0 * wt[0, l]
        for k in range(1, k1):
            qk = q[i, k]
            for l in range(m):
                out[i, l] += qk * wt[k, l]


@njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def affine_sample_major(xa, a, w, out):
    """out (L+1, n) [l, i]: the same numbers as :func:`affine_path_major`'s [i, l], bit for bit
    (the same products, summed over k in the same turn).  w (L+1, k): W, C-contiguous."""
    n = xa.shape[0]
    m, k1 = w.shape
    q = np.empty((n, k1))
    _node_coordinates(xa, a, q)
    qt = np.ascontiguousarray(q.T)
    for l in range(m):
        w0 = w[l, 0]
        for i in range(n):
            out[l, i] = qt[0, i] * w0
        for k in range(1, k1):
            wk = w[l, k]
            for i in range(n):
                out[l, i] += qt[k, i] * wk
