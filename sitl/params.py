"""ArduCopter parameters of the simulated vehicle, under either name generation.

``4x`` (ArduCopter 4.7+): MAV_SYSID, MAV_GCS_SYSID, MAVn_*.  ``solo`` (3DR Solo: OpenSolo 4, ArduCopter 4.0; the stock 3.3
fork): SYSID_THISMAV, SYSID_MYGCS, SRn_*.  Units as ArduPilot's: cm, cm/s, cm/s^2, seconds.
Values are stored as floats; ``kind`` says whether ArduPilot sends them as INT or REAL32.
"""

from __future__ import annotations

from wire.ardupilot import param_name

REAL32, INT8, INT16, INT32 = 9, 2, 4, 6

COMMON = {
    "FS_GCS_ENABLE": (0, INT8),
    "FS_GCS_TIMEOUT": (5.0, REAL32),
    "FS_EKF_ACTION": (1, INT8),
    "GUID_TIMEOUT": (3.0, REAL32),
    "WPNAV_SPEED": (500.0, REAL32),
    "WPNAV_ACCEL": (250.0, REAL32),
    "PSC_JERK_XY": (5.0, REAL32),
    "WPNAV_SPEED_UP": (250.0, REAL32),  # cm/s, ArduCopter's default (AC_WPNav: WPNAV_WP_SPEED_UP_CMS)
    "WPNAV_SPEED_DN": (150.0, REAL32),
    "LAND_SPEED": (50, INT16),
    "LAND_SPEED_HIGH": (0, INT16),
    "RTL_ALT": (1500, INT32),
    "RTL_SPEED": (0, INT16),
    "ANGLE_MAX": (3000, INT16),
    "LOIT_SPEED": (1250.0, REAL32),      # cm/s: LOITER's top speed, which sets its drag (AC_Loiter)
    "LOIT_BRK_ACCEL": (250.0, REAL32),   # cm/s^2: LOITER's braking with the sticks centred
    "LOIT_BRK_JERK": (500.0, REAL32),    # cm/s^3: how fast that braking builds up
    "PSC_VELXY_P": (2.0, REAL32),        # 1/s: the velocity loop's gain; LOITER brakes at half of it
    "ATC_SLEW_YAW": (6000.0, REAL32),  # cdeg/s: how fast a commanded heading is slewed to (GUIDED's yaw)
    "DISARM_DELAY": (10, INT8),
    "BATT_MONITOR": (4, INT8),
    "BATT_CAPACITY": (5200, INT32),
    "BATT_LOW_VOLT": (14.0, REAL32),
    "BATT_CRT_VOLT": (13.2, REAL32),
    "BATT_FS_LOW_ACT": (0, INT8),
    "BATT_FS_CRT_ACT": (0, INT8),
    "FENCE_ENABLE": (0, INT8),
    "FENCE_TYPE": (7, INT8),
    "FENCE_ACTION": (1, INT8),
    "FENCE_ALT_MAX": (100.0, REAL32),
    "FENCE_MARGIN": (2.0, REAL32),
    "FENCE_RADIUS": (300.0, REAL32),
    "FENCE_TOTAL": (0, INT8),
    "ARMING_CHECK": (1, INT32),
    # the simulator's own (ArduPilot's SITL has SIM_* parameters of its own): LOG_DATA pieces sent a
    # loop, as AP_Logger's num_sends (40 in ArduPilot's SITL, 1 on a radio without flow control)
    "SIM_LOG_SENDS": (40, INT8),
}

STREAMS = ("RAW_SENS", "EXT_STAT", "RC_CHAN", "POSITION", "EXTRA1", "EXTRA2", "EXTRA3", "PARAMS")


def default_params(firmware: str, sysid: int, gcs_sysid: int = 255) -> dict[str, tuple[float, int]]:
    """The parameter table of a fresh vehicle: name -> (value, MAV_PARAM_TYPE)."""
    p = {k: (float(v), t) for k, (v, t) in COMMON.items()}
    if firmware not in ("solo", "4x"):
        raise ValueError(f"firmware must be 'solo' or '4x', got {firmware!r}")
    p[param_name("sysid", firmware)] = (float(sysid), INT16)
    p[param_name("gcs_sysid", firmware)] = (float(gcs_sysid), INT16)
    for s in STREAMS:
        p[param_name("stream", firmware).format(s)] = (0.0, INT16)
    # solo: the Solo gimbal (MNT_TYPE 2) and the GoPro in it (CAM_TRIGG_TYPE 2), its tilt range in
    # cdeg; 4x: a servo gimbal and a camera, as ArduPilot's copter-gimbal.parm and CAM1_TYPE 1 set them up
    backend = 2.0 if firmware == "solo" else 1.0
    p[param_name("mount_type", firmware)] = (backend, INT8)
    p[param_name("camera_type", firmware)] = (backend, INT8)
    if firmware == "solo":
        p.update({"MNT_ANGMIN_TIL": (-9000.0, INT16), "MNT_ANGMAX_TIL": (0.0, INT16)})
    else:
        p.update({"MNT1_PITCH_MIN": (-90.0, INT16), "MNT1_PITCH_MAX": (0.0, INT16)})
    return p


def gcs_sysid_param(firmware: str) -> str:
    """The name of the GCS's system id parameter on the vehicle (SYSID_MYGCS or MAV_GCS_SYSID)."""
    return param_name("gcs_sysid", firmware)
