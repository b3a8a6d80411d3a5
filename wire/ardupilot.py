"""ArduCopter's facts as its MAVLink link shows them: one copy for the GCS (``gcs``) and the
simulated vehicles (``sitl``).

* Flight modes by HEARTBEAT ``custom_mode``: pymavlink's own table (``mavutil.mode_mapping_acm``),
  the one MAVProxy and pymavlink's ``set_mode`` use, never copied by hand.
* Parameter names by firmware generation: ArduCopter 4.7 renamed SYSID_THISMAV / SYSID_MYGCS /
  SRn_* to MAV_SYSID / MAV_GCS_SYSID / MAVn_*; anything older (a stock Solo's 3.3 fork, OpenSolo's
  4.0) has the old names.  ``4x`` is the new generation, ``solo`` the old one.
"""

from __future__ import annotations

from pymavlink import mavutil

# custom_mode -> ArduCopter's name of the mode (STABILIZE, GUIDED, LAND, BRAKE, SMART_RTL ...)
COPTER_MODES: dict[int, str] = dict(mavutil.mode_mapping_acm)
# the same, name -> custom_mode
MODE_NUMBERS: dict[str, int] = {name: number for number, name in COPTER_MODES.items()}
# SET_POSITION_TARGET_LOCAL_NED's type_mask for a velocity-only setpoint (position, acceleration
# and yaw ignored), from pymavlink's own flags
VELOCITY_ONLY_MASK: int = (mavutil.mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavutil.mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
                           | mavutil.mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavutil.mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                           | mavutil.mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavutil.mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                           | mavutil.mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                           | mavutil.mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
# the modes in which ArduCopter holds its place or comes down by itself, no stick needed
HOLD_OR_RETURN_MODES = frozenset({"LOITER", "BRAKE", "RTL", "SMART_RTL", "LAND"})

GENERATIONS = ("4x", "solo")
# a logical key -> its name under each generation ("stream": a stream-rate group of the link's
# first MAVLink channel, formatted with the group: POSITION, EXTRA1 ...)
PARAM_NAMES: dict[str, dict[str, str]] = {
    "sysid": {"4x": "MAV_SYSID", "solo": "SYSID_THISMAV"},
    "gcs_sysid": {"4x": "MAV_GCS_SYSID", "solo": "SYSID_MYGCS"},
    "stream": {"4x": "MAV1_{}", "solo": "SR0_{}"},
    # the camera and mount backends: CAM1_/MNT1_ from ArduCopter 4.3-4.4, CAM_TRIGG_TYPE/MNT_TYPE
    # before (OpenSolo 4.0's Solo gimbal is MNT_TYPE 2, its GoPro CAM_TRIGG_TYPE 2)
    "camera_type": {"4x": "CAM1_TYPE", "solo": "CAM_TRIGG_TYPE"},
    "mount_type": {"4x": "MNT1_TYPE", "solo": "MNT_TYPE"},
}


def param_name(key: str, generation: str) -> str:
    """The name of logical parameter ``key`` on firmware of ``generation`` (``4x`` or ``solo``)."""
    if generation not in GENERATIONS:
        raise ValueError(f"firmware generation must be one of {', '.join(GENERATIONS)}, got {generation!r}")
    return PARAM_NAMES[key][generation]
