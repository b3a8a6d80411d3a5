"""The ArduCopter flight modes the simulated vehicle knows, by the numbers and names of the
firmware's HEARTBEAT custom_mode (:data:`wire.ardupilot.COPTER_MODES`, pymavlink's table)."""

from __future__ import annotations

from wire.ardupilot import MODE_NUMBERS

SIMULATED = ("STABILIZE", "ACRO", "ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "CIRCLE", "LAND", "POSHOLD",
             "BRAKE", "SMART_RTL")
STABILIZE, ACRO, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, CIRCLE, LAND, POSHOLD, BRAKE, SMART_RTL = (
    MODE_NUMBERS[name] for name in SIMULATED)
MODE_NAMES = {MODE_NUMBERS[name]: name for name in SIMULATED}
MODE_BY_NAME = {v: k for k, v in MODE_NAMES.items()}
ARMABLE = {STABILIZE, ALT_HOLD, GUIDED, LOITER, POSHOLD, ACRO}
