"""How each vehicle's flight ended, in words, and the ones the run leaves armed.

:class:`Endings` holds what the executor learns at the end of a flight: each touchdown told apart
(a landing or a crash, :mod:`gcs.flight.touchdown`), each landed vehicle that stays armed
disarmed (never forced) or named (:mod:`gcs.flight.disarm_watch`), and each vehicle's ending as
the summary and the operator read it.  It decides; it sends nothing: the executor gives it the
vehicles' states (:class:`gcs.link.vehicle_state.VehicleState`, by GCS system id) and sends the
disarms it says are due.  Times are ``time.monotonic()`` seconds.
"""

from __future__ import annotations

import math
from typing import Callable, Mapping

from ..link.vehicle_state import VehicleState
from .disarm_watch import DisarmWatch
from .touchdown import Touchdown, TouchdownWatch


class Endings:
    """Touchdowns, disarms and each vehicle's ending (see the module's text)."""

    def __init__(self) -> None:
        self.touchdowns = TouchdownWatch()
        self.disarms = DisarmWatch()
        self.results: dict[int, str] = {}  # sysid -> its ending in words
        # sysid -> why: vehicles the run ends with armed (or not confirmed disarmed) that the GCS
        # brought down or held; ``left_armed_with_pilot``: those left to a pilot or failsafe
        self.left_armed: dict[int, str] = {}
        self.left_armed_with_pilot: dict[int, str] = {}

    @property
    def armed_at_end(self) -> dict[int, str]:
        """Every vehicle the run leaves armed, and why (the GCS's first, then the pilots')."""
        return {**self.left_armed, **self.left_armed_with_pilot}

    @property
    def crashes(self) -> dict[int, Touchdown]:
        return self.touchdowns.crashed()

    def touchdown(self, st: VehicleState, now: float, mission_t: float | None) -> Touchdown | None:
        """A touchdown judged from this sample (landing or crash), once per touchdown; else None."""
        if math.isfinite(st.land_speed_mps):
            self.touchdowns.land_speed_mps[st.sysid] = st.land_speed_mps
        return self.touchdowns.sample(st.sysid, st.label, now=now, enu=st.enu, vel_enu=st.vel_enu, armed=st.armed,
                                      landed=st.landed, mission_t=mission_t)

    def disarms_due(self, states: Mapping[int, VehicleState], ids: list[int], now: float) -> list[int]:
        """The vehicles of ``ids`` landed, still and armed for the settle time: to disarm now."""
        for s in ids:
            st = states[s]
            self.disarms.sample(s, now=now, landed=self.touchdowns.landed(s), armed=st.armed, vel_enu=st.vel_enu)
        return self.disarms.due(now)

    def disarm_answered(self, sysid: int, now: float, ok: bool, error: str) -> int:
        """What a disarm command answered; returns how many were sent to it so far."""
        self.disarms.attempted(sysid, now, ok, error)
        return self.disarms.attempts(sysid)

    def still_armed(self, states: Mapping[int, VehicleState], ids: list[int]) -> list[int]:
        """The vehicles of ``ids`` not yet confirmed disarmed that the GCS has not given up on."""
        given_up = set(self.disarms.given_up())
        return [s for s in ids if states[s].armed is not False and s not in given_up]

    def judge(self, states: Mapping[int, VehicleState], ids: list[int], left_alone: Mapping[int, str],
              fence_says: Callable[[int], str]) -> None:
        """Each vehicle's ending in words (``results``), and the ones left armed: ``ids`` the GCS
        brought down, ``left_alone`` (sysid -> mode) those left to a pilot or their failsafe;
        ``fence_says(sysid)`` is appended to each (what its fence did)."""
        crashed = self.touchdowns.crashed()
        for s in ids:
            st = states[s]
            did = self.disarms.describe(s)
            if st.armed is False:
                text = crashed[s].describe() if s in crashed else (
                    "landed, " + did if self.disarms.disarmed_by_gcs(s) else "landed, disarmed")
            else:
                where = f"{st.mode}, armed {st.armed}, {st.rel_alt:.1f} m"
                if s in crashed:
                    text = f"{crashed[s].describe()}; STILL ARMED ({where})"
                elif self.touchdowns.landed(s):
                    text = f"ARMED ON THE GROUND ({where}): {did or 'it did not disarm'}"
                else:
                    text = f"NOT confirmed down: {where}"
                self.left_armed[s] = text
            self.results[s] = text
        for s, mode in left_alone.items():
            st = states[s]
            text = (crashed[s].describe() if s in crashed else f"left to its pilot/failsafe in {mode}")
            if st.armed is not False:
                self.left_armed_with_pilot[s] = f"{text}; still armed ({st.mode}, {st.rel_alt:.1f} m)"
                text = self.left_armed_with_pilot[s]
            self.results[s] = text
        for s in self.results:
            self.results[s] += fence_says(s)
