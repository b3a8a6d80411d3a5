"""The way home, after an abort's hold, an operator's return or the mission's end.

For RTL every GUIDED vehicle first climbs straight up to its RTL height (the return proof's,
:mod:`planning.return_proof`), and nobody sets off until all are up: a vehicle whose link is lost
follows its own failsafe schedule (FS_GCS_TIMEOUT, then its RTL climb) and nobody climbs into it;
a vehicle whose climb would meet an overhead stays in GUIDED for the pilot.  Holds moved out from
under an overhead are reached first, the formation stepping its way out together.  Then RTL (or
LAND) to every vehicle, retried while one is in neither mode, until each is down and disarmed or
``landed_timeout`` runs out; the landed are disarmed (never forced); each ending is judged
(:mod:`gcs.flight.endings`).  The return guard (:mod:`gcs.flight.return_guard`) watches every pair
throughout.  Positions are ENU metres in the mission frame; times ``time.monotonic()`` seconds.
"""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Callable

import numpy as np

from planning.mission import Constraints, Execution
from planning.return_policy import climb_not_before, waits_for_lost
from planning.return_proof import ReturnProof, climb_clearance

from ..link.vehicle_state import GUIDED, RETURN_MODES, CommandResult
from ..tasks import TaskScope
from . import flight_time
from .abort_holds import AbortHolds
from .endings import Endings
from .fence_watch import FenceWatch
from .overhead_failsafe import OverheadFailsafe
from .return_guard import ReturnGuard, down_command
from .safety import SafetyLimits, extrapolated

if TYPE_CHECKING:
    from ..link.fleet_core import FleetCore
    from ..link.vehicle_core import VehicleCore
    from ..records.mission_log import MissionLog

HOLD_REACHED_M = 0.3  # m: a hold moved out from under an overhead counts as reached this close (horizontally)
ROUTE_REACHED_M = 1.0   # m: a waypoint of the way out counts as passed this close (horizontally)


class ReturnFlight:
    """Holds, the return climb, RTL or LAND and the disarms, for the vehicles the GCS controls.

    What it shares with the executor: ``left_alone`` (sysid -> why the GCS leaves it to its pilot
    or its own failsafe; it adds those it holds for the pilot), and the phase (read, and set as the
    return goes on); ``done`` is set when the return has ended."""

    def __init__(self, link: "FleetCore", limits: SafetyLimits, log: "MissionLog", x: Execution,
                 constraints: Constraints, *, holds: AbortHolds, overhead: OverheadFailsafe, fence: FenceWatch,
                 endings: Endings, left_alone: dict[int, str], proof: Callable[[], ReturnProof],
                 clock: Callable[[], float], phase: Callable[[], str], set_phase: Callable[[str], None],
                 done: asyncio.Event, scope: TaskScope):
        self.link, self.limits, self.log, self.x, self.constraints = link, limits, log, x, constraints
        self.holds, self.overhead, self.fence, self.endings = holds, overhead, fence, endings
        self.left_alone, self._proof, self._clock, self._set_phase = left_alone, proof, clock, set_phase
        self.done, self._scope = done, scope
        self.slot_of = {v.sysid: v.slot for v in link.config.vehicles}
        self.hold_sent: dict[int, np.ndarray] = {}  # sysid -> the last hold, route or climb setpoint sent (ENU m)
        self.staying: set[int] = set()  # held where they are, for the pilot (under a hovering lost vehicle, or an overhead)
        self.runaways: set[int] = set()  # vehicles that did not follow their return-climb setpoints
        self.guard = ReturnGuard(link, limits, log, max_accel=constraints.max_accel, send_hold=self._send_guard_hold,
                                 hold_sent=self.hold_sent, left_alone=left_alone,
                                 pair_limit=lambda: proof().pair_limit_m, holding=lambda: phase() == "aborting")
        self._guard_task: asyncio.Task | None = None

    async def send_holds(self, targets: list["VehicleCore"], hold_at: dict[int, np.ndarray],
                         name: str = "hold_setpoint") -> list[CommandResult]:
        """A position setpoint (zero velocity) to each vehicle at once; one result each."""
        holds = []
        for v in targets:
            p = hold_at.get(v.sysid)
            if p is None or v.frame is None:
                continue
            self.hold_sent[v.sysid] = np.asarray(p, dtype=float)
            holds.append(self.link.command(v.sysid, name,
                                           lambda vl, p=p: vl.send_setpoint(p, (0.0, 0.0, 0.0), vl.state.yaw_deg
                                                                            if math.isfinite(vl.state.yaw_deg) else 0.0),
                                           timeout=0.5))
        return await asyncio.gather(*holds)

    async def _send_guard_hold(self, v: "VehicleCore", point: np.ndarray) -> CommandResult:
        return (await self.send_holds([v], {v.sysid: point}, "guard_hold"))[0]

    def start_guard(self, action: str) -> None:
        """Start the return guard (once): it runs until the return has ended."""
        if self._guard_task is None or self._guard_task.done():
            self._guard_task = self._scope.spawn(self.guard.run(action), "return-guard")

    async def run(self, vehicles: list["VehicleCore"], action: str) -> None:
        """Return (climb to the RTL heights, then RTL) or land, watched by the return guard, and
        keep at it until every vehicle is down and disarmed."""
        self.start_guard(action)
        try:
            await self._return_and_wait(vehicles, action)
        finally:
            if self._guard_task is not None:
                self._guard_task.cancel()

    async def _return_and_wait(self, vehicles: list["VehicleCore"], action: str) -> None:
        want = RETURN_MODES[action]
        self._set_phase("returning" if action == "rtl" else "landing")
        if action == "rtl":
            await self.climb_to_return_heights(vehicles)
        send = down_command(action)
        ids = [v.sysid for v in vehicles if v.sysid not in self.staying]
        states = self.link.states
        await self.link.for_all(action, send, sysids=[s for s in ids if s not in self.guard.paused], timeout=3.0)
        deadline = flight_time.now() + self.x.landed_timeout
        last_try = flight_time.now()
        while flight_time.now() < deadline:
            await self._disarm_the_landed(ids)
            pending = self.endings.still_armed(states, ids)
            if not pending:
                break
            if flight_time.now() - last_try > 3.0:
                last_try = flight_time.now()
                retry = [s for s in pending if states[s].mode not in (want, *RETURN_MODES.values())
                         and states[s].link_age(last_try) < self.limits.link_timeout and s not in self.guard.paused]
                if retry:
                    await self.link.for_all(action, send, sysids=retry, timeout=3.0)
            await asyncio.sleep(0.25)
        end = self.endings
        end.judge(states, ids, self.left_alone, self.fence.describe)
        await self.fence.finish(ids)
        self.log.event("down", vehicles={str(k): v for k, v in end.results.items()})
        if end.left_armed or end.left_armed_with_pilot:
            self.log.event("left_armed", vehicles={str(k): w for k, w in end.left_armed.items()},
                           with_pilot={str(k): w for k, w in end.left_armed_with_pilot.items()})
        self._set_phase("landed" if all(states[s].armed is False for s in ids) else "aborted")
        self.done.set()

    async def _disarm_the_landed(self, ids: list[int]) -> None:
        """Disarm (never forced) each vehicle landed, still and armed for DisarmWatch's settle
        time; record what it answered."""
        due = self.endings.disarms_due(self.link.states, ids, flight_time.now())
        if not due:
            return
        res = await self.link.for_all("disarm", lambda v: v.action.disarm(), sysids=due, timeout=3.0)
        for s, r in res.items():
            attempt = self.endings.disarm_answered(s, flight_time.now(), r.ok, r.error)
            self.log.event("disarm", sysid=s, vehicle=self.link.states[s].label, ok=r.ok, error=r.error,
                           attempt=attempt)

    async def climb_to_return_heights(self, vehicles: list["VehicleCore"]) -> None:
        """Before anyone sets off home: every GUIDED vehicle climbs straight up to its RTL height
        (as the return proof chose them), and the return starts only when all are up.  A vehicle
        whose link is lost follows its own failsafe schedule (FS_GCS_TIMEOUT, then its RTL climb):
        the others set off before it starts if they are up LOST_MARGIN_S earlier, else once it has
        climbed (by the clock; sooner if its telemetry comes back and shows it up)."""
        proof = self._proof()
        states, holds = self.link.states, self.holds
        heights = {v.sysid: proof.heights[v.cfg.slot] for v in vehicles}
        now = flight_time.now()
        if holds.far:
            await self.reach_holds(vehicles)
            now = flight_time.now()
        climbers: dict[int, np.ndarray] = {}
        for v in vehicles:
            st = v.state
            if st.link_age(now) > self.limits.link_timeout or st.mode != GUIDED or v.frame is None:
                continue
            p = holds.holds.get(v.sysid)
            p = np.array(p if p is not None else (extrapolated(st, now) if st.enu is not None else st.enu), dtype=float)
            if p is not None and np.all(np.isfinite(p)) and p[2] < heights[v.sysid] - 0.3:
                if holds.climb_blocked(v.sysid, p):  # its hold is below an overhead: it stays, for the pilot
                    self.stay_under_overhead(v, p, "its hold is below an overhead")
                    continue
                climbers[v.sysid] = np.array([p[0], p[1], heights[v.sysid]])
        if self.overhead.active:  # out from under the overheads: a failsafe may take them home; climbers on their way up
            self.overhead.restore_soon([v for v in vehicles if v.state.link_age(now) <= self.limits.link_timeout
                                        and v.sysid not in climbers and v.sysid not in self.staying],
                                       self._clock(), "return climb")
        lost = {}
        climb_after = {s: now for s in climbers}
        clear = 2 * self.constraints.r_q + self.x.return_margin
        for s, heard in holds.lost_at.items():
            slot = self.slot_of[s]
            start = heard + proof.fs_gcs_timeouts[slot]
            p_lost = holds.holds.get(s, np.zeros(3))
            if self.overhead.brakes(s):  # it will brake and hover where it stopped (FS_GCS_ENABLE 7)
                climbed = math.inf  # nobody waits for it
            else:
                climbed = start + max(0.0, proof.heights[slot] - p_lost[2]) / proof.params.climb
                lost[s] = (start, climbed)
            for c in list(climbers):  # never climb into a lost vehicle above (planning.return_policy)
                p = holds.holds.get(c)
                after = -math.inf if p is None else climb_not_before(p, p_lost, climbed, clear, proof.params.speed)
                if after == math.inf:  # under one that hovers: it stays, for the pilot
                    del climbers[c]
                    self.staying.add(c)
                    self.left_alone[c] = f"GUIDED, holding under {states[s].label} (lost, hovering)"
                else:
                    climb_after[c] = max(climb_after[c], after)
        self.log.event("return_climb", heights={str(s): h for s, h in heights.items()},
                       climbing=sorted(climbers), lost={str(s): [round(a - now, 1), round(b - now, 1)]
                                                        for s, (a, b) in lost.items()})
        if not climbers and not lost:
            return
        climb = proof.params.climb
        need = max([climb_after[s] - now + (c[2] - (states[s].rel_alt if math.isfinite(
            states[s].rel_alt) else 0.0)) / climb for s, c in climbers.items()] + [0.0])
        deadline = now + need + 15.0
        last_send = -math.inf
        climbing: set[int] = set()  # passed the climb gate at least once (their failsafe is RTL again)
        while flight_time.now() < deadline:
            t = flight_time.now()
            up = [s for s, c in climbers.items() if states[s].rel_alt >= c[2] - 0.5
                  or states[s].mode != GUIDED or self.runaway(s, c)]
            if len(up) == len(climbers):
                waiting = [s for s, (start, climbed) in lost.items() if waits_for_lost(t, start, climbed)
                           and not states[s].rel_alt >= proof.heights[self.slot_of[s]] - 0.5]
                if not waiting:
                    break
            if t - last_send > 1.0:
                last_send = t
                todo = [v for v in vehicles if v.sysid in climbers and v.sysid not in self.guard.paused
                        and v.sysid not in up and t >= climb_after[v.sysid]]
                # a climb goes on only while the vehicle's own column, from where it is, clears the
                # overheads; blown toward one, it stops climbing and is pulled back over its hold
                blocked = [v for v in todo if holds.climb_blocked(v.sysid, v.state.enu)]
                go = [v for v in todo if v not in blocked]
                if self.overhead.active and [v for v in go if v.sysid not in climbing]:
                    self.overhead.restore_soon([v for v in go if v.sysid not in climbing], self._clock(), "return climb")
                climbing.update(v.sysid for v in go)
                await self.send_holds(go, climbers, "climb_setpoint")
                if blocked:
                    await self.send_holds(blocked, {v.sysid: np.array([*climbers[v.sysid][:2], v.state.enu[2]])
                                                    for v in blocked}, "climb_paused")
            await asyncio.sleep(0.1)
        for v in vehicles:  # still below an overhead's reach at the end: no RTL climbs it into one
            if v.sysid in climbers and v.state.mode == GUIDED and holds.climb_blocked(v.sysid, v.state.enu):
                self.stay_under_overhead(v, v.state.enu, "its climb never cleared the overhead")
        self.log.event("return_start", waited_s=round(flight_time.now() - now, 1),
                       heights={str(s): round(states[s].rel_alt, 1) for s in heights})

    def stay_under_overhead(self, v: "VehicleCore", p: np.ndarray, why: str) -> None:
        """The vehicle holds in GUIDED where it is, for the pilot, and gets no RTL: its straight
        climb from p (ENU m) would come within :meth:`AbortHolds.climb_gate_m` of an overhead solid."""
        proof = self._proof()
        clear, over = min(((float(climb_clearance([s], p, proof.heights[v.cfg.slot])), s)
                           for s in self.holds.overheads), key=lambda c: c[0])
        self.staying.add(v.sysid)
        if self.overhead.active:  # a lost GCS now must leave it braking and hovering, not climbing on its RTL
            self.overhead.brake_soon([v], self._clock(), "held below an overhead")
        self.left_alone[v.sysid] = (f"GUIDED, holding below {over.label!r} at {p[2]:.1f} m for the pilot "
                                    f"(its climb would pass {clear:.2f} m from it)")
        self.log.event("climb_blocked", sysid=v.sysid, vehicle=v.state.label, overhead=over.label,
                       at=[round(float(c), 2) for c in p], clearance_m=round(clear, 2),
                       gate_m=round(self.holds.climb_gate_m(), 2),
                       reason=f"{v.state.label}: {why} ({over.label!r}: its climb to "
                              f"{proof.heights[v.cfg.slot]:.0f} m would pass {clear:.2f} m from it, "
                              f"limit {self.holds.climb_gate_m():.2f} m); it holds in GUIDED for the pilot, no RTL")

    async def reach_holds(self, vehicles: list["VehicleCore"]) -> None:
        """Wait until every linked GUIDED vehicle is within HOLD_REACHED_M (horizontally) of its hold,
        which the abort moved on along the plan to where no climb meets an overhead; at most the
        time the plan takes there at half the ground speed, plus 10 s."""
        states, holds, routes = self.link.states, self.holds.holds, self.holds.routes
        far = {v.sysid: holds[v.sysid] for v in vehicles if v.sysid in holds}

        def away(s: int) -> float:  # horizontal distance to its hold (m); 0 without a position
            enu = states[s].enu
            return 0.0 if enu is None else float(np.linalg.norm(enu[:2] - far[s][:2]))

        start = flight_time.now()
        dist = {s: away(s) for s in far}
        length = {s: sum(float(np.linalg.norm(b[:2] - a[:2])) for a, b in zip(r[:-1], r[1:])) + dist[s]
                  for s, r in routes.items() if s in far}
        deadline = start + 2.0 * max([*dist.values(), *length.values(), 0.0]) / self.constraints.ground_speed + 10.0
        by_id = {v.sysid: v for v in vehicles}
        step = 0  # the formation's common waypoint on its way out from under an overhead
        while flight_time.now() < deadline:
            now = flight_time.now()
            live = [s for s in routes if s in by_id and states[s].mode == GUIDED
                    and states[s].link_age(now) <= self.limits.link_timeout and states[s].enu is not None]
            last = min((len(routes[s]) for s in live), default=1) - 1
            if live and step < last and all(
                    float(np.linalg.norm(states[s].enu[:2] - routes[s][step][:2])) <= ROUTE_REACHED_M
                    for s in live):  # every one has passed this waypoint: all on to the next, together
                step += 1
                await self.send_holds([by_id[s] for s in live], {s: routes[s][step] for s in live}, "route_setpoint")
            if not [s for s in far if states[s].link_age(now) <= self.limits.link_timeout
                    and states[s].mode == GUIDED and away(s) > HOLD_REACHED_M]:
                break
            await asyncio.sleep(0.1)
        self.log.event("hold_reached", waited_s=round(flight_time.now() - start, 1),
                       distance_m={str(s): round(d, 1) for s, d in dist.items()},
                       missing=[s for s in far if away(s) > HOLD_REACHED_M])

    def runaway(self, sysid: int, climb_to: np.ndarray) -> bool:
        """A climber that does not follow its climb setpoint (farther than tracking_abort from it
        horizontally, e.g. a flyaway): the others do not wait for it; its own failsafe or fence
        has it.  Said once, as a ``runaway`` event."""
        st = self.link.states[sysid]
        if st.enu is None:
            return False
        d = float(np.hypot(*(st.enu[:2] - climb_to[:2])))
        if d <= self.limits.tracking_abort:
            return False
        if sysid not in self.runaways:
            self.runaways.add(sysid)
            self.log.event("runaway", sysid=sysid, distance_m=round(d, 1), mode=st.mode,
                           reason=f"{st.label}: {d:.1f} m from its climb setpoint and not following it; the others "
                                  "return without waiting for it")
        return True
