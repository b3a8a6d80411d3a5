"""The hover under the deck: what each vehicle does if the GCS dies inside a brake window.

Through the return proof's brake windows every vehicle holds FS_GCS_ENABLE 7
(:mod:`gcs.flight.overhead_failsafe`): a GCS lost there leaves it, after its GUID_TIMEOUT run-on and its
own FS_GCS_TIMEOUT, braking and hovering where it stopped, under the overhead, until its pilot
acts.  Three Solos are three controllers: each vehicle's own pilot takes it.  What ends the
hover if nobody acts is the vehicle's battery and its own low-battery failsafe
(BATT_FS_LOW_ACT, then BATT_FS_CRT_ACT): an RTL there climbs into the overhead, and TERMINATE
stops the motors, so such a vehicle is refused by name; LAND goes straight down, the end the
return proof models (:func:`planning.return_proof.hover_end_check`): a vehicle hovering within
the pair bar above or below another (``ReturnProof.hover_stacked``) would come down through or
onto it, so the item names those vehicles and which its pilot takes out first; none hovers
until the battery is flat.  Endurance is taken at the mission's own use rate (``execution.battery_use_pct_per_min``)
from the charge the vehicle has at the window's end on the plan, down to the mission's
``battery_critical_pct``.

Pure functions; times are plan seconds, charges percent, endurance minutes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# ArduCopter's BATT_FS_LOW_ACT / BATT_FS_CRT_ACT values, as what each does to a vehicle hovering
# under an overhead
BATT_ACTIONS = {0: "nothing: it hovers on until the battery is flat, and falls",
                1: "LAND: straight down where it hovers, clear of the overhead (not checked: a vehicle below it)",
                2: "RTL: it climbs into the overhead",
                3: "SmartRTL or RTL: it climbs into the overhead",
                4: "SmartRTL or LAND: SmartRTL retraces its path out (LAND without one)",
                5: "TERMINATE: motors off, it falls",
                6: "DO_LAND_START or RTL: it climbs into the overhead",
                7: "BRAKE or LAND: it hovers on until the battery is flat, and falls"}
CLIMBS = frozenset({2, 3, 6})  # actions that from under an overhead climb into it
REFUSED = CLIMBS | {5}         # ... or drop it
TAKEOFF_ALLOWANCE_S = 60.0     # s of battery for take-off and the climb to the start, before plan time 0


@dataclass(frozen=True)
class HoverEnd:
    """One vehicle, GCS lost at the end of the latest brake window."""

    sysid: int
    label: str
    windows: tuple[tuple[float, float], ...]
    battery_at_window_pct: float
    minutes: float
    low_action: int | None      # BATT_FS_LOW_ACT (None: not readable)
    critical_action: int | None
    above: tuple[str, ...] = ()  # vehicles hovering over it within the pair bar (the proof's hover_stacked)
    below: tuple[str, ...] = ()  # vehicles it hovers over

    @property
    def climbs(self) -> bool:
        return bool({self.low_action, self.critical_action} & CLIMBS)

    @property
    def refused(self) -> bool:
        """Its battery failsafe would climb it into the overhead or stop its motors."""
        return bool({self.low_action, self.critical_action} & REFUSED)

    def describe(self) -> str:
        spans = ", ".join(f"{a:.1f}-{b:.1f}" for a, b in self.windows)
        low = ("BATT_FS_LOW_ACT not readable" if self.low_action is None else
               f"BATT_FS_LOW_ACT {self.low_action}: {BATT_ACTIONS.get(self.low_action, 'unknown action')}")
        crt = ("" if self.critical_action in (None, self.low_action) else
               f"; BATT_FS_CRT_ACT {self.critical_action}: {BATT_ACTIONS.get(self.critical_action, 'unknown action')}")
        fix = ("; set BATT_FS_LOW_ACT and BATT_FS_CRT_ACT to an action that neither climbs nor stops the motors "
               "(1 LAND, 0 none) and have its pilot take it within that time") if self.refused else ""
        stack = ""
        if self.below:
            stack += (f"; it hovers over {', '.join(self.below)}: its LAND would come down through or onto "
                      f"{'them' if len(self.below) > 1 else 'it'}, so its pilot waits until {', '.join(self.below)} "
                      "is out from under it")
        if self.above:
            stack += (f"; {', '.join(self.above)} hovers over it: its pilot takes it out sideways first, "
                      "before anyone lands")
        hover = (f"about {self.minutes:.0f} min of hover (battery {self.battery_at_window_pct:.0f} % at the "
                 "window's end at the mission's use rate, down to its critical level)"
                 if math.isfinite(self.minutes) else "its charge is unknown, so how long it can hover is too")
        return (f"GCS lost in plan {spans} s: it brakes and hovers under the overhead for its own pilot; {hover}; "
                f"then {low}{crt}{fix}{stack}")


def hover_end(sysid: int, label: str, windows, plan_start_s: float, battery_pct: float, use_pct_per_min: float,
              critical_pct: float, low_action: int | None, critical_action: int | None,
              above: tuple[str, ...] = (), below: tuple[str, ...] = ()) -> HoverEnd:
    """The vehicle's hover under the deck if the GCS dies at the end of the last brake window
    (the least charge left of any moment in a window); ``above``/``below``: the vehicles hovering
    over it / under it within the pair bar."""
    windows = tuple((float(a), float(b)) for a, b in windows)
    last_end = max(b for _, b in windows)
    elapsed_min = (last_end - plan_start_s + TAKEOFF_ALLOWANCE_S) / 60.0
    left = battery_pct - use_pct_per_min * elapsed_min
    minutes = max(left - critical_pct, 0.0) / use_pct_per_min if use_pct_per_min > 0 else float("inf")
    return HoverEnd(sysid, label, windows, left, minutes, low_action, critical_action, tuple(above), tuple(below))


def stacking(stacked, slot: int, label_of) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(above, below): the labels of the vehicles hovering over / under slot ``slot``, from the
    proof's (upper, lower) slot pairs; ``label_of(slot)`` names a slot's vehicle."""
    above = tuple(label_of(hi) for hi, lo in stacked if lo == slot)
    below = tuple(label_of(lo) for hi, lo in stacked if hi == slot)
    return above, below


__all__ = ["BATT_ACTIONS", "CLIMBS", "HoverEnd", "REFUSED", "TAKEOFF_ALLOWANCE_S", "hover_end", "stacking"]
