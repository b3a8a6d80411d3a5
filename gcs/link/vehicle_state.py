"""What the GCS knows of each vehicle, and what a command to one did: plain data, no MAVSDK.

The safety monitor, the fence watch, the executor's rules and the front ends read
:class:`VehicleState`; only :mod:`gcs.link.fleet_link` fills it (from MAVSDK and the vehicle's own
MAVLink).  Times are ``time.monotonic()`` seconds; positions ENU metres in the mission frame.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .autopilot import Autopilot
from .sample_clock import SampleClock

# The GCS's one vocabulary of flight modes is ArduCopter's own, as the autopilot's HEARTBEAT
# custom_mode names them through pymavlink's table (wire.ardupilot.COPTER_MODES): what operators,
# the firmware and its logs call them.  MAVSDK's telemetry flight_mode is not used: its fifteen
# names are PX4's (GUIDED shows as "OFFBOARD", LOITER as "HOLD"), a mode it has no name for is
# "UNKNOWN", and a rule that skipped UNKNOWN let a pilot's switch to such a mode pass.
GUIDED = "GUIDED"
UNKNOWN_MODE = "UNKNOWN"  # no autopilot HEARTBEAT decoded yet
RETURN_MODES = {"rtl": "RTL", "land": "LAND"}  # a return action -> ArduCopter's mode of that way down


@dataclass
class VehicleState:
    """Latest telemetry of one vehicle.  Times are ``time.monotonic()`` seconds."""

    sysid: int                         # the fleet-unique id inside the GCS (gcs.link.fleet_file)
    name: str
    slot: int
    display: str = ""                  # how to name it (name, own sysid, and its link where ids are shared)
    lat: float = math.nan
    lon: float = math.nan
    rel_alt: float = math.nan          # m above home
    abs_alt: float = math.nan          # m AMSL
    enu: np.ndarray | None = None      # mission ENU, m (height above home)
    vel_enu: np.ndarray | None = None  # m/s
    roll_deg: float = math.nan
    pitch_deg: float = math.nan
    yaw_deg: float = math.nan
    mode: str = UNKNOWN_MODE           # ArduCopter's name, from the autopilot's HEARTBEAT custom_mode
                                       # ("MODE_<n>" for a number pymavlink's table does not know)
    armed: bool | None = None
    landed: str = "UNKNOWN"
    battery_pct: float = math.nan
    voltage_v: float = math.nan
    land_speed_mps: float = math.nan   # LAND_SPEED as read in preflight (m/s)
    gps_fix: str = "UNKNOWN"           # MAVSDK's FixType name (FIX_3D, FIX_DGPS, RTK_FLOAT, RTK_FIXED, ...)
    fix_type: int = -1                 # GPS_RAW_INT fix_type: 3 3-D, 4 DGPS, 5 RTK float, 6 RTK fixed
    h_acc: float = math.nan            # GPS_RAW_INT h_acc, m (the receiver's 1-sigma horizontal accuracy)
    h_acc_assumed: bool = False        # h_acc not reported (MAVLink 1): judged from the fix (gcs.link.telemetry_decode.ASSUMED_H_ACC)
    v_acc: float = math.nan            # m
    ekf_pos_var: float = math.nan      # EKF_STATUS_REPORT pos_horiz_variance (test ratio, 1 = at the gate)
    last_gps: float = -math.inf        # when GPS_RAW_INT last arrived
    gimbal_pitch_deg: float = math.nan  # the gimbal's reported pitch (deg, up positive): MOUNT_STATUS or
                                        # GIMBAL_DEVICE_ATTITUDE_STATUS, whichever the firmware sends
    last_gimbal: float = -math.inf     # when it was last reported (monotonic s)
    gimbal_body_frame: bool = False    # its mount reports relative to the body (gcs.link.autopilot): the
                                       # vehicle's pitch is added to make gimbal_pitch_deg the horizon's
    fence_breached: bool | None = None  # FENCE_STATUS breach_status (None: no FENCE_STATUS heard)
    fence_breach_count: int = 0        # FENCE_STATUS breach_count since boot
    satellites: int = 0
    health: dict[str, bool] = field(default_factory=dict)
    home: tuple[float, float, float] | None = None    # lat, lon, alt AMSL
    origin: tuple[float, float, float] | None = None  # EKF origin lat, lon, alt AMSL
    discovered: bool = False
    connected: bool = False
    last_heard: float = -math.inf      # when the last position/velocity/attitude sample arrived
    last_position: float = -math.inf   # when the vehicle took its last position (gcs.link.sample_clock)
    last_velocity: float = -math.inf   # and its velocity (the same GLOBAL_POSITION_INT)
    sample_clock: SampleClock = field(default_factory=SampleClock)  # its boot time on this process's clock
    position_samples: int = 0
    rate_requests: int = 0
    autopilot: Autopilot | None = None  # from AUTOPILOT_VERSION (gcs.link.autopilot), once heard

    def link_age(self, now: float | None = None) -> float:
        """Seconds since the last telemetry sample (inf if none yet)."""
        return (time.monotonic() if now is None else now) - self.last_heard

    @property
    def ground_speed(self) -> float:
        return float(np.hypot(*self.vel_enu[:2])) if self.vel_enu is not None else math.nan

    @property
    def label(self) -> str:
        return self.display or f"{self.name} (sysid {self.sysid})"

    @property
    def in_air(self) -> bool:
        return self.landed in ("IN_AIR", "TAKING_OFF", "LANDING")


@dataclass
class CommandResult:
    """The outcome of one command to one vehicle."""

    sysid: int
    name: str
    command: str
    ok: bool
    error: str = ""
    elapsed_s: float = 0.0
    value: Any = None
    vehicle: str = ""   # how the GCS names it (VehicleState.label: its own sysid, and its link where shared)

    def __str__(self) -> str:
        what = "ok" if self.ok else f"FAILED: {self.error}"
        return f"{self.vehicle or f'{self.name} (sysid {self.sysid})'}: {self.command} {what}"
