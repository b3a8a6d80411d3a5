"""Where each vehicle holds when the formation aborts: the formation brakes together along the
plan, out from under an overhead where no climb may start, a separation's pair parted; and which
climbs an overhead blocks.

:class:`AbortHolds` computes the holds (:meth:`AbortHolds.plan`) and keeps what the return then
flies from them: each vehicle's hold, the way out along the plan from under an overhead (the
executor steps it in lockstep), whether a hold lies farther on along the plan than the braking
(so the climb waits until it is reached), the cover margin the day's tracking errors ask for, and
when each vehicle lost at the abort was last heard.  It sends nothing.  Positions are ENU metres
in the mission frame, plan times seconds, wall times ``time.monotonic()`` seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Mapping

import numpy as np

from planning.return_proof import (COVER_MARGIN_M, ReturnProof, climb_clearance, covered_times, hold_time, lost_hold,
                                    polyline_distance, segment_clearance)
from planning.return_policy import LOST_LIFT_EXTRA_M, ROUTE_STEP_S, lost_offsets

from .guard_stop import brake_end
from .safety import SafetyLimits, extrapolated

if TYPE_CHECKING:
    from planning.mission import Execution
    from planning.site import SiteGeometry
    from planning.trajectory import Trajectories

    from ..link.vehicle_core import VehicleCore
    from ..link.vehicle_state import VehicleState
    from ..records.mission_log import MissionLog

ROUTE_SLACK_M = 0.05  # m: a way out may start this much closer to a solid than where the vehicle already is


@dataclass(frozen=True)
class StreamNow:
    """What the setpoint stream says at the abort: whether it had started (``streaming``), its
    plan clock (s), its (clock, rate factor) at a wall time (``clock_at``), each vehicle's tracking
    error (m) and last setpoint ((pos, vel) ENU), and the largest tracking error flown (m)."""

    streaming: bool
    clock: float
    clock_at: Callable[[float], tuple[float, float]]
    tracking_errors: Mapping[int, float]
    last_setpoints: Mapping[int, tuple[np.ndarray, np.ndarray]]
    max_tracking_error: float


class AbortHolds:
    """The abort's holds and what the return flies from them (see the module's text)."""

    def __init__(self, traj: "Trajectories", site: "SiteGeometry", proof: Callable[[], ReturnProof],
                 limits: SafetyLimits, x: "Execution", max_accel: float, slot_of: Mapping[int, int],
                 states: Mapping[int, "VehicleState"], log: "MissionLog"):
        self.traj, self.site, self.proof, self.limits, self.x = traj, site, proof, limits, x
        self.max_accel, self.slot_of, self.states, self.log = max_accel, slot_of, states, log
        self.overheads = [s for s in site.solids if s.overhead]
        self.holds: dict[int, np.ndarray] = {}
        self.routes: dict[int, list[np.ndarray]] = {}  # sysid -> waypoints out from under an overhead (ENU m)
        self.far = False  # a hold lies on along the plan beyond the braking: the climb waits for it
        self.cover_margin_m = COVER_MARGIN_M  # m: set at the abort from the tracking errors flown
        self.lost_at: dict[int, float] = {}  # sysid -> monotonic time it was last heard, for vehicles lost at abort

    def _cover_margin(self, max_tracking_error: float) -> float:
        """m beyond r_Q + return_margin by which an abort's climb keeps clear of an overhead: the
        proof's COVER_MARGIN_M, or the largest tracking error flown so far if that is more (the
        day's wind moves the vehicles about their setpoints by as much while they hold and climb),
        at most ``tracking_abort``."""
        seen = max_tracking_error if math.isfinite(max_tracking_error) else 0.0
        return max(COVER_MARGIN_M, min(seen, self.x.tracking_abort))

    def climb_gate_m(self) -> float:
        """m: a vehicle climbs to its RTL height only while its straight climb from where it is
        clears every overhead by this much (r_Q + return_margin + half the cover margin: the
        other half is left for its drift in the climb)."""
        return self.proof().obstacle_limit_m + self.cover_margin_m / 2.0

    def climb_blocked(self, sysid: int, p: np.ndarray | None) -> bool:
        """True if the straight climb from p (ENU m) to the vehicle's RTL height comes closer to an
        overhead than :meth:`climb_gate_m` (False on a site without overheads)."""
        if not self.overheads or p is None:
            return False
        height = self.proof().heights[self.slot_of[sysid]]
        return float(climb_clearance(self.overheads, np.asarray(p, dtype=float), height)) < self.climb_gate_m()

    def plan(self, targets: list["VehicleCore"], rule: str, sysids: list[int], now: float, *, stream: StreamNow,
             route_far: bool = True) -> dict[int, np.ndarray]:
        """Where each vehicle holds: the formation brakes together, along the plan.

        Every UAV that is tracking its setpoint holds its planned position at the plan time where
        the vehicles' own braking along the plan ends (:func:`planning.return_proof.hold_time`), so
        the hold keeps the plan's own separations; when a UAV's link is lost, not before the plan
        time its last setpoint carries it to (it runs on for GUID_TIMEOUT: the others stop level
        with it).  A UAV far from its setpoint, or before the stream started, stops where its own
        braking ends; a silent one is expected at its last setpoint run on for GUID_TIMEOUT.

        Under an overhead (a bridge deck) no climb may start beneath it: the hold moves on along
        the plan to where every UAV's climb clears the overheads by r_Q + return_margin plus
        :meth:`_cover_margin` (the day's tracking errors).  When a UAV far from its setpoint would
        stop where its climb meets an overhead, the whole formation moves out together instead:
        every linked UAV gets the same plan-time waypoints along its own track, from the brake
        point to the hold (the executor steps them in lockstep), the off-track one first
        back to its slot, if that way clears every solid; otherwise it holds where it stops, for
        the pilot, and the others still move out.

        For a separation abort the two UAVs involved are also split apart: the one with the higher
        RTL height rises ``abort_split`` metres, the other descends as much (not below 2 m) and
        both step away from each other horizontally by half that (not toward an overhead, not
        nearer a solid than r_Q + return_margin, and not nearer a third vehicle's hold than the pair
        limit: in a line of three the middle one would step into the third).

        A hold moved on along the plan (out from under an overhead) is always reached along the
        plan, every linked UAV through the same plan-time waypoints (:meth:`_plan_way_out`): a
        single far setpoint would be flown in a straight line at WPNAV_SPEED, off the plan's path
        (not with ``route_far`` False: a GCS that is going away sends the hold itself)."""
        out: dict[int, np.ndarray] = {}
        a_brake = self.max_accel
        streaming = stream.streaming
        not_before = None
        for v in targets:
            if v.state.link_age(now) > self.limits.link_timeout:
                clock_heard, factor = stream.clock_at(v.state.last_heard)
                t_lost = clock_heard + self.x.guid_timeout * factor
                not_before = t_lost if not_before is None else min(not_before, t_lost)
        self.cover_margin_m = self._cover_margin(stream.max_tracking_error)
        covered = self.proof().covered
        if self.overheads and streaming and self.cover_margin_m > COVER_MARGIN_M:
            covered = covered_times(self.traj, self.site, np.asarray(self.proof().heights),
                                    self.proof().obstacle_limit_m + self.cover_margin_m)
        t_hold = hold_time(self.traj, stream.clock, self.proof().params, not_before, covered) if streaming else None
        t_brake = hold_time(self.traj, stream.clock, self.proof().params, not_before) if streaming else None
        # a hold moved on along the plan, out from under an overhead: the climb waits until it is reached
        self.far = t_hold is not None and t_hold > t_brake + 1e-6
        plan_hold = self.traj.sample_at(t_hold)[0] if t_hold is not None else None
        off_track: list[VehicleCore] = []  # linked, far from their setpoints, braking to below an overhead
        for v in targets:
            st = v.state
            fresh = st.link_age(now) <= self.limits.link_timeout
            p = extrapolated(st, now) if fresh else None
            err = stream.tracking_errors.get(v.sysid, math.inf)
            if p is not None and plan_hold is not None and err <= 2 * self.x.tracking_tolerance:
                out[v.sysid] = np.array(plan_hold[v.cfg.slot], dtype=float)
                continue
            if p is not None and st.vel_enu is not None:
                # where braking at max_accel ends, so it stops without overshooting and coming back
                p = brake_end(p, np.array([*st.vel_enu[:2], 0.0]), a_brake)
            if p is not None and plan_hold is not None and self.climb_blocked(v.sysid, p):
                off_track.append(v)
            if p is None and streaming:
                self.lost_at[v.sysid] = st.last_heard
                clock_heard, factor = stream.clock_at(st.last_heard)
                p = lost_hold(self.traj, clock_heard, self.x.guid_timeout * factor, v.cfg.slot)
            if p is None:
                p = stream.last_setpoints.get(v.sysid, (st.enu, None))[0]
            if p is not None:
                out[v.sysid] = np.array(p, dtype=float)
        if off_track or (self.far and route_far):
            # a hold moved on along the plan is reached along the plan, in lockstep, not in a
            # straight line at WPNAV_SPEED (a gust on the way would have a straight line to itself)
            self._plan_way_out(targets, off_track, out, t_brake, t_hold, now, stream)
        self._part_from_lost(targets, out, stream.clock)
        split = self.x.abort_split
        if rule in ("separation", "predicted_separation") and len(sysids) == 2 and split > 0 and all(s in out for s in sysids):
            lo, hi = sorted(sysids, key=lambda s: self.proof().heights[self.slot_of[s]])
            away = out[hi][:2] - out[lo][:2]
            away = away / max(float(np.linalg.norm(away)), 1e-6)
            for s_, dz, side in ((hi, split, 1.0), (lo, -split, -1.0)):
                step = np.array([*(side * away * split / 2), 0.0])
                if self.climb_blocked(s_, out[s_] + step) and not self.climb_blocked(s_, out[s_]):
                    step[:2] = 0.0  # the step aside would put its climb under an overhead: up/down only
                third = [q for o, q in out.items() if o not in sysids]
                if third and self._nearest(out[s_] + step, third) < min(self._nearest(out[s_], third),
                                                                        self.proof().pair_limit_m):
                    step[:2] = 0.0  # the step aside would near a third vehicle's hold (a line of three)
                way = [out[s_], *self.routes.get(s_, [])[:-1]]  # the hold, and the way to it
                if self._step_nears_a_solid(way, step):
                    step[:2] = 0.0  # the step aside would take it toward a pier or the deck: up/down only
                for q in way:
                    q += step
                    q[2] = q[2] + dz if dz > 0 else max(q[2] + dz, 2.0)
                if s_ in self.routes:
                    self.routes[s_][-1] = out[s_]
        self.holds = out
        # what is sent now: the hold itself, or the first waypoint of the way out from under
        return {s_: (self.routes[s_][0] if s_ in self.routes else q) for s_, q in out.items()}

    def _part_from_lost(self, targets: list["VehicleCore"], out: dict[int, np.ndarray], clock: float) -> None:
        """One vehicle lost at the abort: every other one's hold, and its way out from under an
        overhead, rises or sinks by the pair limit plus LOST_LIFT_EXTRA_M (those level with the
        lost one or above rise, those below sink, not below 2 m), as the return proof flies it
        (:func:`planning.return_policy.lost_offsets`): the lost one runs on with its last setpoint
        and overshoots where it stops, and passes above or below them.  With two or more lost,
        nothing (the proof has no rule for that either).  Who is level, above or below is decided
        on the plan (its heights at the stream's ``clock``, s), as the proof decides it, not on
        the measured heights: two UAVs planned level must not sink or rise by a few centimetres
        of tracking error."""
        lost = [s for s in self.lost_at if s in out]
        if len(lost) != 1:
            return
        planned = self.traj.sample_at(clock)[0]
        z_now = {v.sysid: float(planned[v.cfg.slot][2]) for v in targets
                 if v.sysid in out and v.sysid not in self.lost_at}
        dz = lost_offsets(z_now, float(out[lost[0]][2]), self.proof().pair_limit_m + LOST_LIFT_EXTRA_M)
        for s, d in dz.items():
            for q in [out[s], *self.routes.get(s, [])[:-1]]:  # the hold (a route's last point), the way to it
                q[2] += d
        if dz:
            self.log.event("part_from_lost", lost=lost[0], dz_m={str(s): round(d, 2) for s, d in dz.items()},
                           why=f"{self.states[lost[0]].label}'s link is lost: it runs on with its last setpoint; "
                               "the others rise above or sink below it while they brake")

    def _step_nears_a_solid(self, way: list[np.ndarray], step: np.ndarray) -> bool:
        """True if shifting every point of ``way`` (a hold, or a way out and its hold; ENU m) by
        ``step`` brings it closer to a solid than r_Q + return_margin, and closer than unshifted."""
        if not len(self.site) or not way:
            return False
        pts = np.asarray(way, dtype=float)
        before = float(self.site.nearest_clearance(pts)[0].min())
        after = float(self.site.nearest_clearance(pts + step)[0].min())
        return after < min(before, self.proof().obstacle_limit_m)

    @staticmethod
    def _nearest(p: np.ndarray, others: list[np.ndarray]) -> float:
        """m: horizontal distance from p to the nearest of ``others`` (ENU m)."""
        return float(min(np.linalg.norm(np.asarray(q)[:2] - p[:2]) for q in others))

    def _plan_way_out(self, targets: list["VehicleCore"], off_track: list["VehicleCore"], out: dict[int, np.ndarray],
                      t_brake: float, t_hold: float, now: float, stream: StreamNow) -> None:
        """The formation moves out from under an overhead together: waypoints every ROUTE_STEP_S of
        plan time from ``t_brake`` to ``t_hold`` along each linked UAV's own track (the same plan
        times for all, so the plan's separations hold at every step), into ``self.routes`` and
        ``out`` (the holds).  An off-track UAV whose way back to its slot, or along its track,
        would pass closer to a solid than r_Q + return_margin (or than it already is, if it was
        blown closer) keeps its braking hold, for the pilot."""
        ts = [*np.arange(t_brake, t_hold, ROUTE_STEP_S), t_hold]
        track = np.stack([self.traj.sample_at(float(t))[0] for t in ts], axis=1)  # (N, W, 3)
        for v in targets:
            st = v.state
            if st.link_age(now) > self.limits.link_timeout or st.enu is None:
                continue
            route = [np.array(q, dtype=float) for q in track[v.cfg.slot]]
            if v in off_track:
                here = extrapolated(st, now)
                legs = np.vstack([here, *route])
                path = min(segment_clearance(self.site, a, b) for a, b in zip(legs[:-1], legs[1:]))
                need = min(self.proof().obstacle_limit_m,
                           float(self.site.nearest_clearance(here)[0]) - ROUTE_SLACK_M)
                ok = path >= need and not self.climb_blocked(v.sysid, route[-1])
                err = stream.tracking_errors.get(v.sysid, math.inf)
                self.log.event("hold_out_from_under", sysid=v.sysid, ok=ok,
                               tracking_error_m=round(err, 2) if math.isfinite(err) else None,
                               brake_point=[round(float(c), 2) for c in out[v.sysid]],
                               rejoin=[round(float(c), 2) for c in route[0]],
                               hold=[round(float(c), 2) for c in route[-1]], waypoints=len(route),
                               path_clearance_m=round(path, 2),
                               why=(f"{st.label} is off its setpoint and would stop where its climb meets an "
                                    "overhead: " + ("the formation moves out together along the plan, it back to "
                                                    f"its slot first, {path:.2f} m clear of every solid" if ok else
                                                    f"its way back to its slot and along the plan comes {path:.2f} m "
                                                    "from a solid; it holds where it stops, for the pilot")))
                if not ok:
                    continue
            self.routes[v.sysid] = route
            out[v.sysid] = route[-1]
        held = {s: q for s, q in out.items() if s not in self.routes}  # they stay: the others must pass clear
        label = {v.sysid: v.state.label for v in targets}
        ways = {s: np.vstack([self.states[s].enu, *r]) for s, r in self.routes.items()}
        near = [(s, h) for s, w in ways.items() for h, q in held.items()
                if polyline_distance(w, q) < self.proof().pair_limit_m]
        if near:
            self.log.event("hold_out_from_under", ok=False, sysids=sorted(self.routes),
                           why="the formation's way out along the plan passes within "
                               f"{self.proof().pair_limit_m:.2f} m of a vehicle that stays ("
                               + ", ".join(f"{label.get(a, a)} near {label.get(b, b)}" for a, b in near)
                               + "): every vehicle holds where it brakes, for the pilot")
            for s in list(self.routes):
                out[s] = np.array(track[self.slot_of[s], 0], dtype=float)
            self.routes.clear()
        if self.routes:
            self.far = True
