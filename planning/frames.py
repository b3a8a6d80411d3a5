"""Geodetic <-> local ENU conversion for a mission site.

The mission frame is East-North-Up (ENU), metres, with its origin at a stated geodetic point
(latitude/longitude in degrees, altitude in metres above the WGS-84 ellipsoid or AMSL; whatever
datum the origin's altitude uses, the output altitudes use too).  ``up`` is height above the
origin, which the missions treat as ground level (a flat site).

All conversions go through :mod:`pymap3d` (WGS-84), vectorised over numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d


@dataclass(frozen=True)
class LocalFrame:
    """An ENU frame anchored at ``(lat0, lon0, alt0)`` (degrees, degrees, metres)."""

    lat0: float
    lon0: float
    alt0: float = 0.0

    def to_enu(self, lat, lon, alt=None):
        """Geodetic (deg, deg, m) -> ENU (east, north, up) in metres, as arrays of the input shape."""
        lat = np.asarray(lat, dtype=float)
        lon = np.asarray(lon, dtype=float)
        alt = np.full_like(lat, self.alt0) if alt is None else np.asarray(alt, dtype=float)
        e, n, u = pymap3d.geodetic2enu(lat, lon, alt, self.lat0, self.lon0, self.alt0)
        return np.asarray(e), np.asarray(n), np.asarray(u)

    def to_geodetic(self, east, north, up):
        """ENU metres -> geodetic (lat deg, lon deg, alt m), as arrays of the input shape."""
        lat, lon, alt = pymap3d.enu2geodetic(
            np.asarray(east, dtype=float),
            np.asarray(north, dtype=float),
            np.asarray(up, dtype=float),
            self.lat0,
            self.lon0,
            self.alt0,
        )
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)

    def enu_to_geodetic_array(self, enu: np.ndarray) -> np.ndarray:
        """(..., 3) ENU metres -> (..., 3) [lat deg, lon deg, alt m]."""
        enu = np.asarray(enu, dtype=float)
        lat, lon, alt = self.to_geodetic(enu[..., 0], enu[..., 1], enu[..., 2])
        return np.stack([lat, lon, alt], axis=-1)
