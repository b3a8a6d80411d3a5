"""Touchdowns told apart: a landing, or a crash.

A vehicle that had been flying and is now down (landed state on the ground, or disarmed, or at
ground height) has touched down.  It crashed if any of these holds:

* it came down faster than a landing: the peak descent speed over the last ``WINDOW_S`` seconds
  before contact is above ``CRASH_FACTOR`` × its LAND_SPEED plus ``CRASH_MARGIN_MPS`` (ArduCopter
  lands at LAND_SPEED; a fall hits the ground at many times that).  The descent speed is the
  reported vertical speed, and the fall between height samples at least ``FALL_SPAN_S`` apart:
  telemetry comes in bursts (two position updates between two samples, then none), so the
  height change between neighbouring samples over their spacing can read as a fall (measured:
  a 2 m/s landing read 5.5 m/s);
* the firmware said so (STATUSTEXT "Crash: Disarming", a motor failure) while it was flying;
* it disarmed in the air (above ``AIR_DISARM_M``): the motors stopped, so it fell.

Pure bookkeeping fed by the executor at the telemetry rate; no I/O.  Positions mission ENU (m),
speeds m/s (descent positive), times ``time.monotonic()`` seconds.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

WINDOW_S = 1.0
FALL_SPAN_S = 0.3     # s: the shortest span a fall between height samples is measured over
CRASH_FACTOR = 2.0
CRASH_MARGIN_MPS = 0.5
AIR_DISARM_M = 1.5
FLYING_M = 1.0        # above this height a vehicle counts as having flown
GROUND_M = 0.3        # at or below this height it is at ground level
DEFAULT_LAND_SPEED_MPS = 0.5  # ArduCopter's LAND_SPEED default (50 cm/s)


def firmware_says_crash(text: str) -> bool:
    """Whether a STATUSTEXT is the firmware reporting a crash or a failed motor."""
    t = text.lower()
    return "crash" in t or ("motor" in t and "fail" in t) or "thrust loss" in t


@dataclass
class Touchdown:
    """One vehicle coming down: where, when, how fast, and whether that was a crash."""

    sysid: int
    name: str
    crashed: bool
    when: float                  # time.monotonic() s
    mission_t: float | None      # s on the mission clock (None before it started)
    enu: tuple[float, float, float] | None
    impact_mps: float            # peak descent speed just before contact
    land_speed_mps: float
    why: str = ""

    def describe(self) -> str:
        where = f"at ({self.enu[0]:.1f}, {self.enu[1]:.1f}) m" if self.enu else "at an unknown place"
        when = f"t {self.mission_t:.1f} s" if self.mission_t is not None else "before the mission clock"
        if self.crashed:
            return f"CRASHED {when} {where}, impact {self.impact_mps:.1f} m/s: {self.why}"
        return f"touched down {when} {where} at {self.impact_mps:.1f} m/s"

    def to_dict(self) -> dict:
        return {"sysid": self.sysid, "name": self.name, "crashed": self.crashed, "mission_t": self.mission_t,
                "enu": list(self.enu) if self.enu else None, "impact_mps": round(self.impact_mps, 2),
                "land_speed_mps": self.land_speed_mps, "why": self.why}


@dataclass
class _Track:
    samples: collections.deque = field(default_factory=lambda: collections.deque(maxlen=64))  # (t, up, vz)
    flying: bool = False
    firmware: str = ""           # the firmware's crash / motor message while flying
    air_disarm_m: float | None = None  # height at which it was first seen disarmed in the air
    last_enu: tuple[float, float, float] | None = None


class TouchdownWatch:
    """Feed every vehicle's state with :meth:`sample` and its STATUSTEXT with :meth:`statustext`;
    :attr:`touchdowns` lists each touchdown, :meth:`crashed` the vehicles that crashed."""

    def __init__(self) -> None:
        self.land_speed_mps: dict[int, float] = {}
        self.touchdowns: list[Touchdown] = []
        self._tracks: dict[int, _Track] = collections.defaultdict(_Track)

    def statustext(self, sysid: int, text: str) -> None:
        tr = self._tracks[sysid]
        if tr.flying and firmware_says_crash(text):
            tr.firmware = text

    def sample(self, sysid: int, name: str, *, now: float, enu, vel_enu, armed: bool | None, landed: str,
               mission_t: float | None) -> Touchdown | None:
        """One state sample; returns the touchdown it completes, if any."""
        tr = self._tracks[sysid]
        if enu is None or not np.all(np.isfinite(enu)):
            return None
        up = float(enu[2])
        vz = float(vel_enu[2]) if vel_enu is not None and math.isfinite(float(vel_enu[2])) else 0.0
        tr.samples.append((now, up, vz))
        tr.last_enu = (float(enu[0]), float(enu[1]), up)
        if not tr.flying:
            if up > FLYING_M and armed:
                tr.flying, tr.firmware, tr.air_disarm_m = True, "", None
            return None
        if armed is False and up > AIR_DISARM_M:
            if tr.air_disarm_m is None:
                tr.air_disarm_m = up  # motors off in the air: it is falling; judge it at the ground
            return None
        if not (armed is False or landed == "ON_GROUND" or up <= GROUND_M):
            return None
        tr.flying = False
        recent = [s for s in tr.samples if now - s[0] <= WINDOW_S]
        # the reported vertical speed, and the fall between height samples (a sparse or late
        # velocity sample can miss the fastest moment)
        impact = max((-s[2] for s in recent), default=0.0)
        falls = []
        j = 0
        for b in recent:
            while j + 1 < len(recent) and b[0] - recent[j + 1][0] >= FALL_SPAN_S:
                j += 1  # the latest sample at least FALL_SPAN_S before b
            a = recent[j]
            if b[0] - a[0] >= FALL_SPAN_S:
                falls.append((a[1] - b[1]) / (b[0] - a[0]))
        impact = max(impact, *falls, 0.0)
        ls = self.land_speed_mps.get(sysid, DEFAULT_LAND_SPEED_MPS)
        limit = CRASH_FACTOR * ls + CRASH_MARGIN_MPS
        why = []
        if tr.firmware:
            why.append(f"firmware: {tr.firmware!r}")
        if impact > limit:
            why.append(f"came down at {impact:.1f} m/s, a landing is at most {limit:.1f} m/s (LAND_SPEED {ls:.1f} m/s)")
        if tr.air_disarm_m is not None:
            why.append(f"disarmed in the air at {tr.air_disarm_m:.1f} m")
        td = Touchdown(sysid, name, bool(why), now, mission_t, tr.last_enu, impact, ls, "; ".join(why))
        self.touchdowns.append(td)
        return td

    def landed(self, sysid: int) -> bool:
        """Whether the vehicle's latest touchdown was a landing and it has not flown since."""
        last = next((td for td in reversed(self.touchdowns) if td.sysid == sysid), None)
        return last is not None and not last.crashed and not self._tracks[sysid].flying

    def crashed(self) -> dict[int, Touchdown]:
        """sysid -> its (last) crash."""
        return {td.sysid: td for td in self.touchdowns if td.crashed}


__all__ = ["Touchdown", "TouchdownWatch", "firmware_says_crash"]
