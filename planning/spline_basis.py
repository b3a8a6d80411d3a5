"""The natural cubic spline through a path's nodes as a fixed linear map: basis[l, j] is the
value at parameter u[l] of the natural cubic spline through the unit data e_j at the knots.

Computed with elementwise operations only (a tridiagonal solve by elimination, then the cubic's
own formula), not a LAPACK solve: LAPACK's banded solver calls BLAS, whose kernel OpenBLAS picks
for the processor, and the kernels round differently (the basis of the three-gap mission
differed by 5.6e-16 between OpenBLAS's SkylakeX and Haswell kernels on an AMD EPYC with
AVX-512).  Every operation here is one IEEE operation in a fixed order, so the basis, and with
it every sampled path of a seed, is the same on any processor.

Units: the knots and u are chord lengths (m); the basis is dimensionless.
"""

from __future__ import annotations

import numpy as np


def second_derivatives(knots: np.ndarray) -> np.ndarray:
    """(n, n) M[i, j]: the second derivative at knot i of the natural cubic spline through e_j
    (zero at both ends), by forward elimination and back substitution of the tridiagonal system
    h[i-1] M[i-1] + 2 (h[i-1] + h[i]) M[i] + h[i] M[i+1] = 6 (slope[i] - slope[i-1])."""
    x = np.asarray(knots, dtype=float)
    n = x.size
    m = np.zeros((n, n))
    if n < 3:
        return m  # a straight line: no curvature
    h = x[1:] - x[:-1]
    eye = np.eye(n)
    slope = (eye[1:] - eye[:-1]) / h[:, None]          # (n-1, n): slope of segment i for each e_j
    rhs = 6.0 * (slope[1:] - slope[:-1])                # (n-2, n): equation of interior knot i+1
    diag = 2.0 * (h[:-1] + h[1:])
    sub, sup = h[:-1], h[1:]                            # M[i-1] and M[i+1] coefficients of equation i
    c = np.empty(n - 2)
    d = np.empty((n - 2, n))
    c[0] = sup[0] / diag[0]
    d[0] = rhs[0] / diag[0]
    for i in range(1, n - 2):
        denom = diag[i] - sub[i] * c[i - 1]
        c[i] = sup[i] / denom
        d[i] = (rhs[i] - sub[i] * d[i - 1]) / denom
    m[n - 2] = d[n - 3]
    for i in range(n - 4, -1, -1):
        m[i + 1] = d[i] - c[i] * m[i + 2]
    return m


def natural_cubic_basis(knots: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(len(u), n) basis of the natural cubic spline through n nodes at ``knots`` (strictly
    increasing, n >= 2), evaluated at ``u`` in [knots[0], knots[-1]]: samples = basis @ nodes.
    The same spline as ``scipy.interpolate.make_interp_spline(knots, nodes, k=3,
    bc_type="natural")``, to rounding."""
    x = np.asarray(knots, dtype=float)
    u = np.asarray(u, dtype=float)
    n = x.size
    if n < 2 or np.any(x[1:] <= x[:-1]):
        raise ValueError(f"natural_cubic_basis needs at least two strictly increasing knots, got {x!r}")
    m = second_derivatives(x)
    k = np.clip(np.searchsorted(x, u, side="right") - 1, 0, n - 2)  # segment of each sample
    x0, x1 = x[k], x[k + 1]
    h = x1 - x0
    a = (x1 - u) / h                                    # weight of the left node
    b = (u - x0) / h                                    # and of the right
    eye = np.eye(n)
    # S(u) = a y_k + b y_k+1 + ((a^3 - a) M_k + (b^3 - b) M_k+1) h^2 / 6
    ca = ((a * a * a - a) * (h * h) / 6.0)[:, None]
    cb = ((b * b * b - b) * (h * h) / 6.0)[:, None]
    return a[:, None] * eye[k] + b[:, None] * eye[k + 1] + ca * m[k] + cb * m[k + 1]
