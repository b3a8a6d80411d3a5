"""The angle a path turns between two segments, |atan2(cross, dot)| in [0, pi] radians, the same
on any processor.

J_T (:func:`planning.costs.turn_cost`) and its compiled twin (:mod:`planning.cost_kernel`) need
this angle and must agree bit for bit.  numpy's ``arctan2`` does not give one answer: on a
processor with AVX-512 it runs its own vector code (on an AMD EPYC with AVX-512 it differed from
the C library's atan2 in 7 % of 100 000 random pairs), elsewhere the C library's; numba calls
the C library's.  So both sides call this one function, written with +, -, *, / and sqrt only
(each one IEEE operation, in a fixed order): :func:`turn_angle` compiled for the kernel, and
:data:`turn_angles`, the same source compiled as a numpy ufunc, for planning.costs.  It is
within 4 ulps of the C library's atan2, and equal to it for most arguments
(tests/test_turn_angle.py).  numba's cache keys the kernel on its own file only: after an edit
here, delete planning/__pycache__ so the kernel is compiled again with it.
"""

from __future__ import annotations

import math

from numba import float64, njit, vectorize

PI = 3.141592653589793
HALF_PI = 1.5707963267948966
QUARTER_PI = 0.7853981633974483
TAN_PI_8 = 0.41421356237309503
# atan(a) = a (1 - z/3 + z^2/5 - ...), z = a^2: the series' coefficients, highest power first.
# After the reductions |a| <= tan(pi/16) < 0.2, so z < 0.04 and the 13 terms leave 0.04^13 / 27 < 1e-19.
_SERIES = tuple((-1.0) ** k / (2 * k + 1) for k in range(12, -1, -1))


@njit(cache=True, nogil=True, fastmath=False)
def _atan_unit(a: float) -> float:
    """atan(a) for a in [0, 1] (rad): above tan(pi/8), atan(a) = pi/4 + atan((a - 1) / (a + 1));
    then atan(a) = 2 atan(a / (1 + sqrt(1 + a^2))); then the series."""
    off = 0.0
    if a > TAN_PI_8:
        a = (a - 1.0) / (a + 1.0)
        off = QUARTER_PI
    a = a / (1.0 + math.sqrt(1.0 + a * a))
    z = a * a
    s = 0.0
    for c in _SERIES:
        s = s * z + c
    return off + 2.0 * (a * s)


def _turn_angle(cross: float, dot: float) -> float:
    c = abs(cross)
    d = abs(dot)
    if c == 0.0:
        return 0.0 if dot >= 0.0 else PI
    if c <= d:
        t = _atan_unit(c / d)
        return t if dot > 0.0 else PI - t
    t = _atan_unit(d / c)
    return HALF_PI - t if dot >= 0.0 else HALF_PI + t


turn_angle = njit(cache=True, nogil=True, fastmath=False)(_turn_angle)
"""|atan2(cross, dot)| (rad, in [0, pi]) of a turn whose cross and dot products of the two
segments' directions are ``cross`` and ``dot``: compiled, for :mod:`planning.cost_kernel`."""

turn_angles = vectorize([float64(float64, float64)], cache=True, nopython=True)(_turn_angle)
"""The same as a numpy ufunc: ``turn_angles(cross, dot)`` elementwise over arrays, for
:func:`planning.costs.turn_cost`."""
