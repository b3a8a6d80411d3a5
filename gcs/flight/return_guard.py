"""The return guard: through an abort's hold and the return, every pair of vehicles under GCS
control is watched, and the one closing faster on another stops until the pair is clear again.

A pair closer than the monitor's separation limit (2 r_Q + separation_abort_margin): the vehicle
closing faster stops -- in GUIDED a hold setpoint where :func:`gcs.flight.guard_stop.guard_stop`
says, BRAKE otherwise -- until the pair has been 1 m beyond the limit for 2 s; then it goes on in
the return's mode (RTL or LAND) unless it is still in GUIDED (the executor's climb or hold has
it).  Positions are ENU metres in the mission frame, times ``time.monotonic()`` seconds.
"""

from __future__ import annotations

import asyncio
import itertools
import math
from typing import TYPE_CHECKING, Awaitable, Callable, Mapping

import numpy as np

from ..link.vehicle_state import GUIDED, RETURN_MODES, CommandResult
from . import flight_time
from .guard_stop import GuardStop, guard_stop
from .safety import SafetyLimits, extrapolated

if TYPE_CHECKING:
    from ..link.fleet_core import FleetCore
    from ..link.vehicle_core import VehicleCore
    from ..records.mission_log import MissionLog

CHECK_S = 0.1        # s between looks at every pair
RESUME_AFTER_S = 2.0  # s a stopped vehicle waits, once its pair is clear, before it goes on
RESUME_CLEAR_M = 1.0  # m beyond the limit the pair must be to count as clear


def down_command(action: str) -> Callable[["VehicleCore"], Awaitable[None]]:
    """The MAVSDK call that sends a vehicle down the way ``action`` says: ``rtl`` or ``land``."""
    if action not in RETURN_MODES:
        raise ValueError(f"return action {action!r}: rtl or land")
    return (lambda v: v.action.return_to_launch()) if action == "rtl" else (lambda v: v.action.land())


class ReturnGuard:
    """Watches the pairs through the hold and the return (see the module's text).

    ``send_hold(vehicle, point)`` sends one GUIDED hold setpoint (and records it as the last one
    sent: ``hold_sent``, by sysid, which the guard reads to keep a stop clear of where the others
    were sent); ``left_alone``: the vehicles left to their pilots (never guarded);
    ``pair_limit()``: the return proof's pair limit now; ``holding()``: True during an abort's hold
    (a stopped vehicle may keep its hold when that rests clear)."""

    def __init__(self, link: "FleetCore", limits: SafetyLimits, log: "MissionLog", *, max_accel: float,
                 send_hold: Callable[["VehicleCore", np.ndarray], Awaitable[CommandResult]],
                 hold_sent: Mapping[int, np.ndarray], left_alone: Mapping[int, str],
                 pair_limit: Callable[[], float], holding: Callable[[], bool]):
        self.link, self.limits, self.log = link, limits, log
        self.max_accel = max_accel
        self.send_hold, self.hold_sent, self.left_alone = send_hold, hold_sent, left_alone
        self.pair_limit, self.holding = pair_limit, holding
        self.paused: dict[int, float] = {}  # sysid -> when the guard stopped it
        self.actions: list[dict] = []       # every stop, as logged
        self.min_separation = math.inf      # m, the closest pair it saw

    async def run(self, action: str) -> None:
        """Guard until cancelled; a stopped vehicle goes on down the way ``action`` says."""
        mode = RETURN_MODES[action]
        limit = self.limits.min_separation
        paused = self.paused = {}
        while True:
            await asyncio.sleep(CHECK_S)
            now = flight_time.now()
            live = sorted((v for v in self.link.vehicles.values() if v.sysid not in self.left_alone and v.state.armed
                           and v.state.link_age(now) <= self.limits.link_timeout and v.state.enu is not None
                           and v.state.rel_alt > 0.5), key=lambda v: v.sysid)  # pairs named in sysid order
            pos = {v.sysid: extrapolated(v.state, now) for v in live}
            close_to: dict[int, float] = {}
            for a, b in itertools.combinations(live, 2):
                rel = pos[b.sysid] - pos[a.sysid]
                d = float(np.linalg.norm(rel))
                self.min_separation = min(self.min_separation, d)
                close_to[a.sysid] = min(close_to.get(a.sysid, math.inf), d)
                close_to[b.sysid] = min(close_to.get(b.sysid, math.inf), d)
                if d >= limit or a.sysid in paused or b.sysid in paused:
                    continue
                u = rel / max(d, 1e-6)
                va = a.state.vel_enu if a.state.vel_enu is not None else np.zeros(3)
                vb = b.state.vel_enu if b.state.vel_enu is not None else np.zeros(3)
                mover = a if float(va @ u) >= float(-(vb @ u)) else b
                paused[mover.sysid] = now
                act = {"guard": "stop", "sysid": mover.sysid, "pair": [a.sysid, b.sysid], "distance_m": round(d, 2)}
                if mover.state.mode == GUIDED:
                    stop = self.stop_for(mover, live, pos)
                    act.update(stop_at=stop.kind, stop_clear_m=round(stop.clear_m, 2))
                    res = await self.send_hold(mover, stop.point)
                else:
                    res = await self.link.hold(mover.sysid)
                act["ok"] = res.ok
                self.actions.append(act)
                self.log.event("return_guard", **act)
            for s, t0 in list(paused.items()):
                if now - t0 > RESUME_AFTER_S and close_to.get(s, math.inf) > limit + RESUME_CLEAR_M:
                    del paused[s]
                    if self.link.states[s].mode not in (GUIDED, mode):
                        await self.link.command(s, f"resume_{action}", down_command(action), 3.0)
                    self.log.event("return_guard", guard="resume", sysid=s)

    def stop_for(self, mover: "VehicleCore", live: list["VehicleCore"], pos: dict[int, np.ndarray]) -> GuardStop:
        """Where the guard holds a GUIDED vehicle that closes on another (:func:`guard_stop`): during
        an abort's hold it keeps its hold, or the first waypoint of its way out along the plan
        (perhaps split away from its pair), when that rests clear of every other vehicle by the
        pair limit; otherwise where its braking ends or where it is, whichever rests farther from
        the others (their positions, brake ends and the setpoints they were last sent)."""
        target = self.hold_sent.get(mover.sysid) if self.holding() else None
        others = [(pos[o.sysid], o.state.vel_enu, self.hold_sent.get(o.sysid) if o.state.mode == GUIDED else None)
                  for o in live if o.sysid != mover.sysid]
        return guard_stop(pos[mover.sysid], mover.state.vel_enu, self.max_accel, target, others,
                          max(self.limits.min_separation, self.pair_limit()))
