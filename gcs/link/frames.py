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

The functions here are exact (numpy, any shape).  The link converts one setpoint or one
position sample at a time, 20-60 times a second per vehicle, where numpy on scalars costs
~0.2 ms a call: :class:`GridMap` and :class:`SetpointFrame` give the same maps from a cache of
exact values on a 5 m grid, bilinear between nodes (agreeing with the exact map to well under
a micrometre over a site: ``tests/test_gcs_units.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from planning.frames import LocalFrame

LATLON_TO_M = 0.011131884502145034  # metres per 1e-7 degree of latitude (ArduPilot)
GRID_M = 5.0          # m between the nodes of a cached map (GridMap), on the ground
GRID_CELLS_MAX = 200_000  # cells a GridMap keeps before it starts again (a 2 km x 2 km site is 160 000)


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


def ned_to_enu_vector(v) -> np.ndarray:
    """A free vector from NED to ENU axes: (n, e, d) -> (e, n, -d)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


class GridMap:
    """A smooth map of the plane, ``f(x, y) -> (a, b)``, for one point at a time and fast.

    ``exact`` takes arrays and returns two arrays (vectorised, e.g. pymap3d).  Its values are
    cached at the nodes of a square grid of side ``cell`` (in the units of x and y) anchored at
    ``(x0, y0)``, filled as points fall into cells, and interpolated bilinearly in between: exact
    at every node and continuous across cells, off the exact map by at most ``cell**2 / 8``
    times its largest second derivative.  A non-finite input goes to ``exact`` as it is."""

    def __init__(self, exact: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
                 x0: float, y0: float, cell: float):
        if not cell > 0:
            raise ValueError(f"cell must be > 0, got {cell}")
        self.exact, self.x0, self.y0, self.cell = exact, float(x0), float(y0), float(cell)
        self._cells: dict[tuple[int, int], tuple[float, ...]] = {}

    def _fill(self, i: int, j: int) -> tuple[float, ...]:
        if len(self._cells) >= GRID_CELLS_MAX:
            self._cells.clear()
        xs = self.x0 + self.cell * np.array([i, i + 1, i, i + 1], dtype=float)
        ys = self.y0 + self.cell * np.array([j, j, j + 1, j + 1], dtype=float)
        a, b = self.exact(xs, ys)
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        c = self._cells[(i, j)] = tuple(float(v) for v in (*a, *b))  # a00 a10 a01 a11 b00 b10 b01 b11
        return c

    def __call__(self, x: float, y: float) -> tuple[float, float]:
        fx, fy = (x - self.x0) / self.cell, (y - self.y0) / self.cell
        if not (math.isfinite(fx) and math.isfinite(fy)):
            a, b = self.exact(np.array([x], dtype=float), np.array([y], dtype=float))
            return float(np.asarray(a).ravel()[0]), float(np.asarray(b).ravel()[0])
        i, j = math.floor(fx), math.floor(fy)
        u, v = fx - i, fy - j
        c = self._cells.get((i, j)) or self._fill(i, j)
        w00, w10, w01, w11 = (1 - u) * (1 - v), u * (1 - v), (1 - u) * v, u * v
        return (w00 * c[0] + w10 * c[1] + w01 * c[2] + w11 * c[3],
                w00 * c[4] + w10 * c[5] + w01 * c[6] + w11 * c[7])


class SetpointFrame:
    """One vehicle's frames for the link's per-sample traffic, both ways, one point at a time:
    :func:`mission_to_vehicle_ned` and :func:`geodetic_to_mission` through :class:`GridMap`
    (horizontal; the vertical parts are affine and computed exactly)."""

    def __init__(self, mission: LocalFrame, vehicle: VehicleFrame | None):
        self.mission, self.vehicle = mission, vehicle
        deg = GRID_M / (1e7 * LATLON_TO_M)  # a grid step in degrees of latitude (and of longitude)
        self._to_enu = GridMap(lambda lat, lon: mission.to_enu(lat, lon, np.full_like(lat, mission.alt0))[:2],
                               mission.lat0, mission.lon0, deg)
        self._to_ned = None
        if vehicle is not None:
            def exact(e, n):
                ned = mission_to_vehicle_ned(mission, vehicle, np.stack([e, n, np.zeros_like(e)], axis=-1))
                return ned[..., 0], ned[..., 1]
            self._to_ned = GridMap(exact, 0.0, 0.0, GRID_M)

    def to_ned(self, east: float, north: float, up: float) -> tuple[float, float, float]:
        """Mission ENU metres -> the vehicle's LOCAL_NED (north, east, down) metres."""
        if self._to_ned is None:
            raise RuntimeError("vehicle frame unknown")
        n, e = self._to_ned(east, north)
        return n, e, -(up + (self.vehicle.home_alt - self.vehicle.origin_alt))

    def to_mission(self, lat: float, lon: float, up: float) -> np.ndarray:
        """Latitude/longitude (deg) and height above home (m) -> mission ENU (3,) metres."""
        e, n = self._to_enu(lat, lon)
        return np.array([e, n, float(up)])
