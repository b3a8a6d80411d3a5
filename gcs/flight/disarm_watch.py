"""After the landing: a vehicle that touched down and stays armed is disarmed, or named.

ArduCopter disarms by itself about a second after its land detector confirms a landing in LAND
or RTL.  When that detector does not settle (measured on real ArduCopter SITL in 6 m/s wind: all
three vehicles sat armed in RTL "LANDING" for the whole 240 s wait) the vehicle stays armed on
the ground, and a crew walking up to it is the failure to design out.  So once a vehicle the GCS
judged as *landed* (not crashed, :mod:`gcs.flight.touchdown`) has been still on the ground for
:data:`SETTLE_S`, the GCS sends it an ordinary disarm (MAV_CMD_COMPONENT_ARM_DISARM, never the
forced one: ArduCopter refuses a GCS disarm while it believes it may be flying, and that refusal
is its land detector's word against the GCS's estimate).  It tries :data:`TRIES` times
:data:`RETRY_S` apart; a vehicle still armed after the last refusal is given up on and named,
with what to do.

Pure bookkeeping, fed by the executor; no I/O.  Times ``time.monotonic()`` seconds, positions
mission ENU metres, speeds m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SETTLE_S = 5.0     # s still on the ground before the GCS disarms a vehicle that has not disarmed itself
RETRY_S = 5.0      # s between disarm attempts
TRIES = 3          # attempts before the vehicle is reported armed and left to its pilot
STILL_MPS = 0.3    # m/s: slower than this in every direction counts as still


@dataclass
class _Ground:
    still_since: float | None = None      # monotonic s it has been still since its touchdown
    attempts: list[tuple[float, bool, str]] = field(default_factory=list)  # (when, accepted, error)
    disarmed_by_gcs: bool = False


class DisarmWatch:
    """Feed each landed vehicle's state with :meth:`sample`; :meth:`due` says whom to disarm now,
    :meth:`attempted` records the answer, :meth:`given_up` lists who stays armed."""

    def __init__(self, settle_s: float = SETTLE_S, retry_s: float = RETRY_S, tries: int = TRIES) -> None:
        self.settle_s, self.retry_s, self.tries = settle_s, retry_s, tries
        self._g: dict[int, _Ground] = {}

    def sample(self, sysid: int, *, now: float, landed: bool, armed: bool | None, vel_enu) -> None:
        """One state sample.  ``landed``: the GCS judged its touchdown a landing."""
        g = self._g.setdefault(sysid, _Ground())
        speed = (float(np.max(np.abs(vel_enu))) if vel_enu is not None and np.all(np.isfinite(vel_enu))
                 else math.inf)
        if landed and armed and speed < STILL_MPS:
            if g.still_since is None:
                g.still_since = now
        else:
            g.still_since = None

    def due(self, now: float) -> list[int]:
        """Vehicles to send a disarm now: still on the ground for ``settle_s``, fewer than
        ``tries`` attempts, the last one ``retry_s`` ago."""
        out = []
        for s, g in self._g.items():
            if g.still_since is None or now - g.still_since < self.settle_s or len(g.attempts) >= self.tries:
                continue
            if g.attempts and now - g.attempts[-1][0] < self.retry_s:
                continue
            out.append(s)
        return out

    def attempted(self, sysid: int, now: float, accepted: bool, error: str = "") -> None:
        g = self._g.setdefault(sysid, _Ground())
        g.attempts.append((now, accepted, error))
        g.disarmed_by_gcs = g.disarmed_by_gcs or accepted

    def given_up(self) -> list[int]:
        """Vehicles whose every attempt was refused (or unanswered)."""
        return [s for s, g in self._g.items() if len(g.attempts) >= self.tries and not any(a for _, a, _ in g.attempts)]

    def attempts(self, sysid: int) -> int:
        g = self._g.get(sysid)
        return len(g.attempts) if g else 0

    def disarmed_by_gcs(self, sysid: int) -> bool:
        g = self._g.get(sysid)
        return bool(g and g.disarmed_by_gcs)

    def describe(self, sysid: int) -> str:
        """What the GCS did about the vehicle's disarm, in words ("" if nothing)."""
        g = self._g.get(sysid)
        if g is None or not g.attempts:
            return ""
        if g.disarmed_by_gcs:
            return f"disarmed by the GCS ({len(g.attempts)} attempt(s)): it had not disarmed itself " \
                   f"{self.settle_s:.0f} s after its touchdown"
        last = g.attempts[-1][2] or "refused"
        return (f"disarm refused {len(g.attempts)} time(s) ({last}): ArduCopter refuses a GCS disarm until its "
                f"land detector confirms the landing; disarm it from its pilot's controller before anyone "
                f"approaches")


__all__ = ["DisarmWatch", "RETRY_S", "SETTLE_S", "STILL_MPS", "TRIES"]
