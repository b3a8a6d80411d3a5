"""ArduCopter flight-mode numbers and names, as the firmware's HEARTBEAT custom_mode carries them."""

from __future__ import annotations

STABILIZE, ACRO, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, CIRCLE, LAND, POSHOLD, BRAKE, SMART_RTL = (
    0, 1, 2, 3, 4, 5, 6, 7, 9, 16, 17, 21)
MODE_NAMES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
              7: "CIRCLE", 9: "LAND", 16: "POSHOLD", 17: "BRAKE", 21: "SMART_RTL"}
MODE_BY_NAME = {v: k for k, v in MODE_NAMES.items()}
ARMABLE = {STABILIZE, ALT_HOLD, GUIDED, LOITER, POSHOLD, ACRO}
