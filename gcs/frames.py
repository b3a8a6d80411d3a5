"""Frame conversions between the mission's ENU frame and each vehicle's own frames.

* **Mission frame**: ENU metres about the workspace origin (:class:`planning.frames.LocalFrame`,
  WGS-84 through pymap3d).  ``up`` is height above ground on a flat site.
* **Vehicle LOCAL_NED**: NED metres about the vehicle's EKF origin (GPS_GLOBAL_ORIGIN), which
  differs per vehicle.  ArduPilot converts between it and latitude/longitude with its own
  flat-earth formula (``Location::get_distance_NE``: 1e-7 deg = 0.011131884502145034 m north,
  times cos(mean latitude) east).  Setpoints use the same formula, so a setpoint lands on the
  geodetic point the mission meant, to well under a centimetre over a site.
* **Heights**: the GCS flies *height above the vehicle's home* (barometric, what ArduPilot's
  ``relative_alt`` reports), not GPS altitude, whose error between vehicles is metres.  The home
  is the ground below the vehicle's start slot, so mission ``up`` = height above home.
  NED down = -(up + home_alt - origin_alt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planning.frames import LocalFrame

LATLON_TO_M = 0.011131884502145034  # metres per 1e-7 degree of latitude (ArduPilot)


@dataclass(frozen=True)
class VehicleFrame:
    """One vehicle's LOCAL_NED frame: EKF origin (deg, deg, m AMSL) and home altitude (m AMSL)."""

    origin_lat: float
    origin_lon: float
    origin_alt: float
    home_alt: float

    def geodetic_to_ned(self, lat, lon, up) -> np.ndarray:
        """Latitude/longitude (deg) and height above home (m) -> (..., 3) NED metres about the origin."""
        lat = np.asarray(lat, dtype=float)
        lon = np.asarray(lon, dtype=float)
        scale = np.maximum(np.cos(np.radians((lat + self.origin_lat) / 2.0)), 0.01)
        north = (lat - self.origin_lat) * 1e7 * LATLON_TO_M
        east = (lon - self.origin_lon) * 1e7 * LATLON_TO_M * scale
        down = -(np.asarray(up, dtype=float) + (self.home_alt - self.origin_alt))
        return np.stack(np.broadcast_arrays(north, east, down), axis=-1)

    def ned_to_geodetic(self, ned) -> np.ndarray:
        """(..., 3) NED metres about the origin -> (..., 3) [lat deg, lon deg, height above home m]."""
        ned = np.asarray(ned, dtype=float)
        lat = self.origin_lat + ned[..., 0] / (LATLON_TO_M * 1e7)
        scale = np.maximum(np.cos(np.radians((lat + self.origin_lat) / 2.0)), 0.01)
        lon = self.origin_lon + ned[..., 1] / (LATLON_TO_M * 1e7 * scale)
        up = -ned[..., 2] - (self.home_alt - self.origin_alt)
        return np.stack([lat, lon, up], axis=-1)


def mission_to_vehicle_ned(mission: LocalFrame, vehicle: VehicleFrame, enu) -> np.ndarray:
    """(..., 3) mission ENU metres -> (..., 3) the vehicle's LOCAL_NED metres (heights above home)."""
    enu = np.asarray(enu, dtype=float)
    lat, lon, _ = mission.to_geodetic(enu[..., 0], enu[..., 1], np.zeros(enu.shape[:-1]))
    return vehicle.geodetic_to_ned(lat, lon, enu[..., 2])


def geodetic_to_mission(mission: LocalFrame, lat: float, lon: float, up: float) -> np.ndarray:
    """Latitude/longitude (deg) and height above home (m) -> mission ENU (3,) metres."""
    e, n, _ = mission.to_enu(lat, lon, mission.alt0)
    return np.array([float(e), float(n), float(up)])


def enu_to_ned_vector(v) -> np.ndarray:
    """A free vector (velocity, m/s) from ENU to NED axes: (e, n, u) -> (n, e, -u)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu_vector(v) -> np.ndarray:
    """A free vector from NED to ENU axes: (n, e, d) -> (e, n, -d)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def heading_deg_enu(v_enu) -> float:
    """Compass heading (deg, 0 = north, clockwise) of a horizontal ENU direction."""
    return math.degrees(math.atan2(float(v_enu[0]), float(v_enu[1]))) % 360.0
