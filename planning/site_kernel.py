"""The distances from many points to the site's cylinders in one compiled pass (numba).

:meth:`planning.site.SiteGeometry.surface_distance` measures every point of a flight against
every solid.  For the cylinders numpy broadcast (points, cylinders) planes through some ten
temporaries; the return proof does that for every paper flight of every abort point (thousands
of points each, about half the proof's time).  :func:`cylinder_distances` computes the same
values point by point with the same operations in the same order (``np.hypot``, then
:func:`planning.site.solid_distance`'s squares, sum, root and the depth inside), so it gives
the same distances bit for bit (tests/test_site.py).

Units: ENU metres; a cylinder row is [east, north, radius, top].  ``cache=True`` keeps the
machine code beside this file, as :mod:`planning.cost_kernel` does.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def cylinder_distances(x, y, z, rows, out):
    """Distance (m) from each point (x[i], y[i], z[i]) to each cylinder rows[j] (base 0) into
    ``out`` (M, Kc): negative inside, as :func:`planning.site.solid_distance`."""
    for i in range(x.size):
        xi = x[i]
        yi = y[i]
        zi = z[i]
        for j in range(rows.shape[0]):
            s_h = np.hypot(xi - rows[j, 0], yi - rows[j, 1]) - rows[j, 2]
            s_v = max(-zi, zi - rows[j, 3])
            a = max(s_h, 0.0)
            b = max(s_v, 0.0)
            out[i, j] = np.sqrt(a * a + b * b) + min(max(s_h, s_v), 0.0)
