"""The simulated vehicle's home and ArduPilot's flat-earth conversion between its local NED
frame (metres about home) and latitude/longitude (degrees)."""

from __future__ import annotations

import math
from dataclasses import dataclass

LATLON_TO_M = 0.011131884502145034  # ArduPilot: metres per 1e-7 degree of latitude


@dataclass
class Home:
    lat: float
    lon: float
    alt: float  # AMSL m
    heading: float = 0.0


def ne_to_geo(home: Home, n: float, e: float) -> tuple[float, float]:
    """North/east metres about ``home`` -> (lat, lon) degrees, as ArduPilot's Location offset."""
    lat = home.lat + n / (LATLON_TO_M * 1e7)
    scale = max(math.cos(math.radians((home.lat + lat) / 2)), 0.01)
    return lat, home.lon + e / (LATLON_TO_M * 1e7 * scale)


def geo_to_ne(home: Home, lat: float, lon: float) -> tuple[float, float]:
    """(lat, lon) degrees -> north/east metres about ``home``."""
    scale = max(math.cos(math.radians((home.lat + lat) / 2)), 0.01)
    return (lat - home.lat) * LATLON_TO_M * 1e7, (lon - home.lon) * LATLON_TO_M * 1e7 * scale
