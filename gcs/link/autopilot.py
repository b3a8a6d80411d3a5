"""What an aircraft's AUTOPILOT_VERSION says, and what the GCS decides from it.

One place holds the firmware quirks (as skybrush-server's ``Autopilot`` classes): which
parameter names the firmware uses, how its fence goes up, and which capabilities the flight
needs.  Plain data, no I/O: :func:`gcs.link.telemetry_streams.apply_autopilot` reads the message, preflight
asks the questions.

* **Parameter names**: ArduCopter 4.7 renamed SYSID_MYGCS / SYSID_THISMAV / SRn_* to
  MAV_GCS_SYSID / MAV_SYSID / MAVn_*; anything older (a stock Solo's 3.3 fork, OpenSolo's 4.0)
  keeps the old names.
* **Fence**: the mission protocol (fence type, MAVLink 2 only: MISSION_COUNT's ``mission_type``
  is an extension field) from ArduCopter 4.0; FENCE_POINT + FENCE_TOTAL before 4.7 (4.7 compiles
  it out).  Over a MAVLink 1 link only FENCE_POINT can carry a polygon.
* **Gimbal report frame**: ArduPilot's servo mount (MNT1_TYPE 1) has no feedback and reports
  the servo angles it demands, relative to the vehicle's body (AP_Mount_Servo::
  get_attitude_quaternion), in GIMBAL_DEVICE_ATTITUDE_STATUS; a stabilised level camera then
  reports minus the vehicle's pitch.  Gimbals that measure themselves (the Solo gimbal's
  MOUNT_STATUS, MAVLink gimbals) report the earth-frame pitch.
* **Capabilities** (MAV_PROTOCOL_CAPABILITY bits; ArduPilot sets MAVLINK2 per link, from the
  port's protocol): the flight needs SET_POSITION_TARGET_LOCAL_NED (its GUIDED setpoints).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as M

from wire.ardupilot import param_name

CAPABILITY_NAMES = {bit: e.name.removeprefix("MAV_PROTOCOL_CAPABILITY_")
                    for bit, e in M.enums["MAV_PROTOCOL_CAPABILITY"].items() if not e.name.endswith("ENUM_END")}
VERSION_TYPES = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}
SHOWN = ("MAVLINK2", "MISSION_FENCE", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
         "COMMAND_INT", "MISSION_INT", "FTP")
NEEDED = ("SET_POSITION_TARGET_LOCAL_NED",)   # what every flight of this GCS uses
MISSION_FENCE_FROM = (4, 0)    # ArduCopter takes the fence through the mission protocol from 4.0
FENCE_POINT_FROM = (3, 4)      # ... and through FENCE_POINT + FENCE_TOTAL from 3.4
FENCE_POINT_UNTIL = (4, 7)     # ... until 4.7, which compiles FENCE_POINT out
NEW_PARAM_NAMES_FROM = (4, 7)  # MAV_GCS_SYSID & co.
BODY_FRAME_MOUNTS = {(param_name("mount_type", "4x"), 1)}  # (parameter, value): mounts that report their pitch relative to the body


def gimbal_reports_body_frame(param: str, mount_type: float) -> bool:
    """True when a mount of this type reports its pitch relative to the vehicle's body (add the
    vehicle's pitch for the camera's pitch above the horizon)."""
    return (param, int(mount_type)) in BODY_FRAME_MOUNTS


@dataclass(frozen=True)
class Autopilot:
    """One vehicle's firmware, from AUTOPILOT_VERSION (``heard`` False: never answered; the
    decisions then assume the newest firmware and say so)."""

    major: int = 0
    minor: int = 0
    patch: int = 0
    version_type: int = 255
    capabilities: int = 0
    heard: bool = False
    capabilities_known: bool = True  # False when only the version came (MAVSDK's info plugin)

    @classmethod
    def from_message(cls, fields: dict) -> "Autopilot":
        """From AUTOPILOT_VERSION's fields (``flight_sw_version``: major<<24 | minor<<16 |
        patch<<8 | FIRMWARE_VERSION_TYPE; ``capabilities``)."""
        v = int(fields.get("flight_sw_version", 0))
        return cls((v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF,
                   int(fields.get("capabilities", 0)), True)

    @property
    def version(self) -> tuple[int, int]:
        return self.major, self.minor

    @property
    def firmware(self) -> str:
        if not self.heard:
            return "firmware unknown (no AUTOPILOT_VERSION)"
        kind = VERSION_TYPES.get(self.version_type, f"type {self.version_type}")
        return f"ArduCopter {self.major}.{self.minor}.{self.patch}" + ("" if kind == "official" else f" ({kind})")

    def has(self, name: str) -> bool:
        bit = next(b for b, n in CAPABILITY_NAMES.items() if n == name)
        return bool(self.capabilities & bit)

    @property
    def capability_names(self) -> list[str]:
        return [n for b, n in sorted(CAPABILITY_NAMES.items()) if self.capabilities & b]

    @property
    def param_generation(self) -> str:
        """'4x' (MAV_GCS_SYSID, MAVn_*) or 'solo' (SYSID_MYGCS, SRn_*)."""
        return "4x" if not self.heard or self.version >= NEW_PARAM_NAMES_FROM else "solo"

    def fence_protocol(self, mavlink1: bool) -> tuple[str | None, str]:
        """('mission' | 'fence_point', how) or (None, why not, with what to do)."""
        if not self.heard:
            return (None, "the vehicle did not say its firmware (AUTOPILOT_VERSION), so how it takes a fence is "
                          "unknown") if mavlink1 else ("mission", "mission protocol (firmware unknown)")
        if self.version >= MISSION_FENCE_FROM and not mavlink1:
            return "mission", "mission protocol"
        if FENCE_POINT_FROM <= self.version < FENCE_POINT_UNTIL:
            return "fence_point", "FENCE_POINT + FENCE_TOTAL" + (" (MAVLink 1 link)" if mavlink1 else "")
        if self.version >= FENCE_POINT_UNTIL:
            return None, (f"{self.firmware} takes a fence only through the mission protocol, which a MAVLink 1 link "
                          "cannot carry (mission_type): give the vehicle a MAVLink 2 link")
        return None, f"{self.firmware} has no polygon fence (ArduCopter 3.4 brought it): update the firmware"

    def missing(self) -> list[str]:
        """Capabilities the flight needs that the vehicle says it lacks (none when unknown)."""
        if not self.heard or not self.capabilities_known:
            return []
        return [n for n in NEEDED if not self.has(n)]

    def describe(self) -> str:
        """One line: firmware and the capabilities that matter here."""
        if not self.heard:
            return self.firmware
        if not self.capabilities_known:
            return f"{self.firmware}; capabilities not reported"
        shown = [n for n in SHOWN if self.has(n)]
        return f"{self.firmware}; " + (", ".join(shown) if shown else "none of " + ", ".join(SHOWN[:3]))

    def summary(self) -> dict:
        return {"firmware": self.firmware, "heard": self.heard,
                "version": f"{self.major}.{self.minor}.{self.patch}" if self.heard else None,
                "capabilities": self.capability_names if self.capabilities_known else None,
                "param_names": self.param_generation}
