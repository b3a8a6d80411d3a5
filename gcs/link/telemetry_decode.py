"""The MAVLink messages the link reads itself (through MAVSDK's ``mavlink_direct``), decoded into
what :class:`gcs.link.vehicle_state.VehicleState` holds.

Pure functions of one message's fields: a dict of MAVLink field name -> value, as MAVSDK's
``fields_json`` and pymavlink's ``to_dict()`` both give them.  Each returns None for a message it
cannot use (a missing or malformed field, or ArduPilot's all-zero position before it has an
origin), which the link then ignores.  Units are converted from MAVLink's integers: degrees,
metres, metres per second (NED as sent), degrees of pitch up positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20.ardupilotmega import MAV_AUTOPILOT_ARDUPILOTMEGA
from pymavlink.quaternion import Quaternion

from wire.ardupilot import COPTER_MODES

# GPS_RAW_INT fix_type -> the names MAVSDK's FixType uses (the rest of the GCS keys on them)
FIX_NAMES = {0: "NO_GPS", 1: "NO_FIX", 2: "FIX_2D", 3: "FIX_3D", 4: "FIX_DGPS", 5: "RTK_FLOAT", 6: "RTK_FIXED"}
# What a fix type says of a receiver's 1-sigma horizontal accuracy (m) where the vehicle does not
# report h_acc (GPS_RAW_INT over MAVLink 1 has no h_acc; 0 means "unknown"): the upper end of each
# class (RTK fixed 2-5 cm, RTK float 0.2-0.5 m, a standalone u-blox wanders 1-1.5 m; DGPS/SBAS
# between), so a judgement from the fix is never kinder than a measurement would be
ASSUMED_H_ACC = {6: 0.05, 5: 0.5, 4: 1.0, 3: 1.5}

Fields = dict[str, Any]


@dataclass(frozen=True)
class Position:
    """GLOBAL_POSITION_INT: the vehicle's boot time of the sample (ms), WGS-84 degrees, metres
    above home and above mean sea level, and its velocity (m/s, NED)."""

    boot_ms: int
    lat: float
    lon: float
    rel_alt: float
    abs_alt: float
    vel_ned: tuple[float, float, float]


@dataclass(frozen=True)
class GpsReport:
    """GPS_RAW_INT: fix type and its name, satellites, 1-sigma accuracies (m; NaN unknown), and
    whether h_acc was assumed from the fix (not reported: MAVLink 1, or 0)."""

    fix_type: int
    fix_name: str
    satellites: int
    h_acc: float
    h_acc_assumed: bool
    v_acc: float


def global_position(f: Fields) -> Position | None:
    """GLOBAL_POSITION_INT, or None (a field missing, or lat = lon = 0: no position yet)."""
    try:
        p = Position(int(f["time_boot_ms"]), f["lat"] / 1e7, f["lon"] / 1e7, f["relative_alt"] / 1000.0,
                     f["alt"] / 1000.0, (f["vx"] / 100.0, f["vy"] / 100.0, f["vz"] / 100.0))
    except (KeyError, TypeError, ValueError):
        return None
    return None if p.lat == 0.0 and p.lon == 0.0 else p


def gps_raw(f: Fields) -> GpsReport:
    """GPS_RAW_INT.  A missing h_acc (MAVLink 1) or 0 is judged from the fix (:data:`ASSUMED_H_ACC`)."""
    fix = int(f.get("fix_type", 0))
    h, v = f.get("h_acc"), f.get("v_acc")
    assumed = h in (None, 0)
    return GpsReport(fix, FIX_NAMES.get(fix, f"FIX_{fix}"), int(f.get("satellites_visible", 0)),
                     ASSUMED_H_ACC.get(fix, math.nan) if assumed else float(h) / 1000.0, assumed,
                     float(v) / 1000.0 if v not in (None, 0) else math.nan)


def ekf_position_variance(f: Fields) -> float | None:
    """EKF_STATUS_REPORT's pos_horiz_variance (a test ratio: 1 is at the EKF's gate; NaN absent)."""
    try:
        return float(f.get("pos_horiz_variance", math.nan))
    except (TypeError, ValueError):
        return None


def fence_status(f: Fields) -> tuple[bool, int] | None:
    """FENCE_STATUS: (breached now, breaches since boot)."""
    try:
        return bool(f.get("breach_status")), int(f.get("breach_count", 0))
    except (TypeError, ValueError):
        return None


def mount_pitch_deg(f: Fields) -> float | None:
    """MOUNT_STATUS (ArduCopter 3.x, OpenSolo 4.0): pointing_a is the pitch in centidegrees."""
    try:
        return float(f["pointing_a"]) / 100.0
    except (KeyError, TypeError, ValueError):
        return None


def gimbal_pitch_deg(f: Fields, body_pitch_deg: float | None = None) -> float | None:
    """GIMBAL_DEVICE_ATTITUDE_STATUS (4.3+): the pitch of its quaternion (w, x, y, z), degrees.  A
    mount that reports relative to the body (``body_pitch_deg`` given and finite) has the
    vehicle's pitch added, so the result is against the horizon."""
    try:
        pitch = math.degrees(Quaternion([float(x) for x in f["q"]]).euler[1])
    except (KeyError, TypeError, ValueError, IndexError):
        return None
    if body_pitch_deg is not None and math.isfinite(body_pitch_deg):
        pitch += body_pitch_deg
    return pitch


def heartbeat_mode(f: Fields) -> str | None:
    """An ArduPilot autopilot's HEARTBEAT: its ArduCopter mode name from ``custom_mode`` through
    pymavlink's table (``MODE_<n>`` for a number the table lacks); None for a heartbeat that is
    not ArduPilot's (a GCS's, a camera's) or has no usable ``custom_mode``."""
    if f.get("autopilot") != MAV_AUTOPILOT_ARDUPILOTMEGA:
        return None
    try:
        mode = int(f["custom_mode"])
    except (KeyError, TypeError, ValueError):
        return None
    return COPTER_MODES.get(mode, f"MODE_{mode}")
