"""Mission executor: preflight, take-off, the setpoint stream on the mission clock, t1–t4, abort.

Flight sequence (``phase``):

``idle`` → ``preflight`` → ``ready`` (or ``refused``) → ``takeoff`` (arm, NAV_TAKEOFF to
``execution.takeoff_altitude``, then GUIDED holding) → ``airborne`` → ``climb`` (the plan's
vertical climb to the start slots, t < 0) → ``mission`` (t ≥ 0, the mission clock) → ``complete``
→ ``returning``/``landing``/``holding`` → ``landed``.  An abort (safety monitor or operator)
goes ``aborting`` → ``landed``/``aborted``.

The stream: every tick (``execution.setpoint_rate_hz``, default 20 Hz) all UAVs get their
position + velocity setpoint from :meth:`Trajectories.sample_at` in the same tick.  The clock
advances at a *rate factor* in [0, 1]: 1 while every UAV is within ``tracking_tolerance`` of its
setpoint, falling linearly to 0 (hold) at twice the tolerance, rate-limited so the formation
slows and stops together; the velocity feed-forward is scaled by the same factor.  A pause sets
the target factor to 0.  Before each transition boundary (t = 0, every t1 and t3) the clock waits
for the whole formation to be within tolerance (``gate_wait`` events: how long, and for whom).  Once the clock has lost ``lag_timeout`` seconds
against the wall (operator pauses excluded) → abort.

Abort: the stream stops; every vehicle still in GUIDED (or silent) gets a hold setpoint at its
present position at once (no mode change, no ACK to wait for: the latency is one UDP send),
then after ``abort_hold_s`` the mission's abort action (RTL at the per-slot staggered RTL_ALT set
in preflight, or LAND).  A vehicle that left GUIDED by itself (pilot, failsafe) is left to it.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from planning.fence import fence_for
from planning.headings import uav_headings
from planning.return_proof import (COVER_MARGIN_M, LOST_MARGIN_S, ReturnProof, climb_clearance, covered_times,
                                    hold_time, lost_hold, polyline_distance, segment_clearance)

from .camera import CameraRunner
from .disarm_watch import DisarmWatch
from .fence_watch import FenceWatch
from ..link.fleet_link import FleetLink, VehicleLink
from .guard_stop import GuardStop, brake_end, guard_stop
from .mission_clock import GateWait, MissionClock
from ..records.mission_log import MissionLog
from ..plan.mission_plan import MissionPlan
from .overhead_failsafe import OverheadFailsafe
from .preflight import PreflightReport, run_preflight
from .safety import SafetyLimits, SafetyMonitor, Setpoint, Violation, extrapolated, prediction_taus
from ..tasks import TaskScope
from .touchdown import Touchdown, TouchdownWatch
from ..link.vehicle_state import GUIDED, UNKNOWN_MODE

FLIGHT_RULES = {"link_lost", "mode", "separation", "predicted_separation", "comm_range", "battery", "geofence",
                "positioning"}
RETURN_MODES = {"rtl": "RTL", "land": "LAND"}  # ArduCopter's modes of the two ways down
YAW_LEAD_S = 0.25  # s: headings are sent this far ahead; ArduCopter 4.7 SITL's heading lagged its target
                   # by 0.24-0.28 s while photographing (sitl.flight_control.YAW_LAG_S models the same)
HOLD_REACHED_M = 0.3  # m: a hold moved out from under an overhead counts as reached this close (horizontally)
ROUTE_STEP_S = 0.5    # plan s between the waypoints of a way out from under an overhead
ROUTE_REACHED_M = 1.0   # m: a waypoint of the way out counts as passed this close (horizontally)
ROUTE_SLACK_M = 0.05    # m: a way out may start this much closer to a solid than where the vehicle already is


@dataclass
class TransitionRecord:
    shape: str
    gap: str
    planned: dict[str, float]
    actual: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"shape": self.shape, "gap": self.gap, "planned": {k: round(v, 3) for k, v in self.planned.items()},
                "actual": {k: round(v, 3) for k, v in self.actual.items()}}


class FlightError(RuntimeError):
    """A command the flight cannot go on without failed; the message names the vehicle(s)."""


class MissionExecutor:
    """Flies one :class:`MissionPlan` with the vehicles of a :class:`FleetLink`."""

    def __init__(self, mp: MissionPlan, link: FleetLink, log: MissionLog, *, rate_hz: float | None = None):
        self.mp, self.link, self.log = mp, link, log
        self.mission = mp.mission
        self.x = mp.mission.execution
        self.traj = mp.trajectories
        self.rate_hz = float(rate_hz or self.x.setpoint_rate_hz)
        self.slot_of = {v.sysid: v.slot for v in link.config.vehicles}
        self.positioning_need = mp.positioning
        self.limits = SafetyLimits.from_mission(mp.mission, self.positioning_need)
        self.monitor = SafetyMonitor(link, self.limits, self._on_violation)
        self.monitor.on_event = lambda kind, **f: self.log.event(kind, **f)
        self.corrections = None  # the CorrectionsFeed, when the fleet flies with RTK corrections
        self.fixes_seen: dict[int, set[int]] = {}
        self.worst_h_acc: dict[int, float] = {}
        self.phase = "idle"
        self.mission_phase = "takeoff"
        self.paused = False
        self.tracking_error = 0.0
        self.tracking_errors: dict[int, float] = {}
        self.mission_t0: float | None = None
        self.mission_elapsed: float | None = None  # wall seconds from t = 0 to the end of the stream
        self.t_end = float(self.traj.t[-1])
        self.outcome: str | None = None
        self.abort_reason: str | None = None
        self.abort_rule: str | None = None
        self.abort_vehicles: list[int] = []
        self.abort_latency_ms: float | None = None
        self.preflight_report: PreflightReport | None = None
        self.transitions = [TransitionRecord(tr.shape.kind, "-".join(tr.labels), tr.times) for tr in self.traj.transitions]
        self.mclock = MissionClock(start=float(self.traj.t[0]), end=self.t_end,
                                   gates=sorted({0.0} | {t for tr in self.traj.transitions for t in (tr.t1, tr.t3)}),
                                   tolerance=self.x.tracking_tolerance, lag_timeout=self.x.lag_timeout,
                                   guid_timeout=self.x.guid_timeout, period=1.0 / self.rate_hz)
        self.left_alone: dict[int, str] = {}
        self.vehicle_results: dict[int, str] = {}
        self.listeners: list[Callable[[str], None]] = []  # called with the new phase
        self.mission_start_listeners: list[Callable[[], None]] = []
        self.done = asyncio.Event()
        self.tick_lateness_ms: list[float] = []
        self.tick_times: list[float] = []
        self.ticks_skipped = 0
        self._stop_stream = asyncio.Event()
        self._aborting = False
        self.gate_waits: list[dict] = []  # each time the clock stood at a transition boundary for the formation
        self._scope = TaskScope("executor")
        self._stream_task: asyncio.Task | None = None
        self._yaw = uav_headings(self.traj, mp.capture, mp.mission.inspection.yaw_rate_deg_s)  # (N, T) deg
        self._sp: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._sp_sent: dict[int, float] = {}  # when each vehicle's last stream setpoint went (monotonic s)
        self._end_task: asyncio.Task | None = None
        self._taus = prediction_taus(self.limits.prediction_horizon)
        self.return_proof: ReturnProof = mp.return_proof  # replaced by preflight's (the vehicles' own speeds)
        self.lost_at: dict[int, float] = {}  # sysid -> monotonic time it was last heard, for vehicles lost at abort
        self.return_min_separation = math.inf
        self.return_guard_actions: list[dict] = []
        self._guard_paused: dict[int, float] = {}
        self._guard_task: asyncio.Task | None = None
        self._holds: dict[int, np.ndarray] = {}
        self._routes: dict[int, list[np.ndarray]] = {}  # sysid -> waypoints out from under an overhead (ENU m)
        self._hold_sent: dict[int, np.ndarray] = {}  # sysid -> the last hold, route or climb setpoint sent (ENU m)
        self._hold_far = False
        self.staying: set[int] = set()  # held where they are, for the pilot (under a hovering lost vehicle, or an overhead)
        self.site = self.mission.site()
        self._over = [s for s in self.site.solids if s.overhead]
        self._cover_margin_m = COVER_MARGIN_M  # m: set at the abort from the tracking errors flown (see _cover_margin)
        self.runaways: set[int] = set()  # vehicles that did not follow their return-climb setpoints
        self.touchdowns = TouchdownWatch()
        self.disarms = DisarmWatch()
        # sysid -> why: vehicles the run ends with armed (or not confirmed disarmed) that the GCS
        # brought down or held; ``left_armed_with_pilot``: those left to a pilot or failsafe
        self.left_armed: dict[int, str] = {}
        self.left_armed_with_pilot: dict[int, str] = {}
        self._side_tasks: set[asyncio.Task] = set()
        link.statustext_listeners.append(lambda st, _sev, text: self.touchdowns.statustext(st.sysid, text))
        self.fence = FenceWatch(link, fence_for(self.mission), self.x.fence.at_end, self.log.event,
                                lambda: (self.clock, self.mission_time))
        self.overhead = OverheadFailsafe(self.return_proof.brake_windows, self.x.fs_gcs_enable, self.log.event,
                                         self._overhead_abort)
        self.camera = CameraRunner(mp.capture, self.log.event, mp.mission)  # the planned pictures (gcs.flight.camera)

    # ------------------------------------------------------------------ lifecycle
    async def __aenter__(self) -> "MissionExecutor":
        await self._scope.__aenter__()
        self._scope.spawn(self.monitor.run(), "safety-monitor")
        self._scope.spawn(self._log_telemetry(), "telemetry-log")
        return self

    async def __aexit__(self, *exc) -> None:
        await self.overhead.close()
        await self.camera.close()
        if self.log.dir is not None:
            await self.camera.write(self.log.dir)  # photos.csv, photos.geojson
        await self._scope.close()

    @property
    def clock(self) -> float:
        """The mission clock (plan s): :class:`gcs.flight.mission_clock.MissionClock`."""
        return self.mclock.clock

    @property
    def factor(self) -> float:
        """The clock's rate factor in [0, 1]."""
        return self.mclock.factor

    @property
    def stalled_s(self) -> float:
        """Wall seconds the stream loop was held up beyond GUID_TIMEOUT: the clock skipped them."""
        return self.mclock.stalled_s

    def _overhead_abort(self, reason: str, sysids: list[int]) -> None:
        self._scope.spawn(self.abort(reason, sysids, "overhead_failsafe"), "overhead-abort")

    def _set_phase(self, phase: str, **fields) -> None:
        if phase != self.phase:
            self.phase = phase
            self.log.event("phase", phase=phase, mission_t=self.mission_time, **fields)
            for cb in list(self.listeners):
                cb(phase)

    @property
    def mission_time(self) -> float | None:
        """Seconds since the mission clock started (wall time), None before."""
        return None if self.mission_t0 is None else time.monotonic() - self.mission_t0

    @property
    def airborne(self) -> bool:
        """Whether a vehicle may be in the air: the flight has begun and one is armed or flying
        (a silent vehicle counts by what it last said)."""
        if self.phase in ("idle", "preflight", "ready", "refused"):
            return False
        return any(st.armed or st.in_air for st in self.link.states.values())

    @property
    def armed_at_end(self) -> dict[int, str]:
        """sysid -> why, for every vehicle the flight ended with armed: the GCS's and its pilots'."""
        return {**self.left_armed, **self.left_armed_with_pilot}

    @property
    def controlled(self) -> list[VehicleLink]:
        return [self.link.vehicles[s] for s in sorted(self.link.vehicles) if s not in self.left_alone]

    def yaw_at(self, t: float, slot: int) -> float:
        """Compass heading (deg) the UAV in formation slot ``slot`` faces at mission clock ``t``:
        its direction of travel, turned toward its surface for its pictures (planning.headings)."""
        i = min(max(int(np.searchsorted(self.traj.t, t)), 0), self.traj.t.size - 1)
        return float(self._yaw[slot, i])

    # ------------------------------------------------------------------ preflight
    async def preflight(self, wait_s: float = 30.0) -> PreflightReport:
        self._set_phase("preflight")
        report = await run_preflight(self.link, self.mp, wait_s=wait_s, corrections=self.corrections)
        self.preflight_report = report
        if report.return_proof is not None:
            self.return_proof = report.return_proof
            self.overhead.set_windows(self.return_proof.brake_windows)
        for item in report.items:
            self.log.event("preflight_item", name=item.name, ok=item.ok, reason=item.reason, sysid=item.sysid)
        self.log.event("preflight", ok=report.ok, failures=[str(i) for i in report.failures])
        self._set_phase("ready" if report.ok else "refused")
        if not report.ok:
            self.outcome = "refused"
        return report

    # ------------------------------------------------------------------ take-off
    async def takeoff(self) -> None:
        """Arm, take off to ``takeoff_altitude`` and hold in GUIDED under each start slot."""
        if self.phase != "ready":
            raise FlightError(f"take-off needs a passed preflight (phase is {self.phase})")
        self._set_phase("takeoff")
        self.monitor.sysids = list(self.link.vehicles)
        self.monitor.rules = {"link_lost", "battery", "geofence", "separation"}
        self.monitor.recording = True
        alt = self.x.takeoff_altitude
        res = await self.link.for_all("arm", lambda v: v.action.arm(), timeout=5.0)
        bad = [r for r in res.values() if not r.ok]
        if bad:
            await self.link.for_all("disarm", lambda v: v.action.disarm(), timeout=3.0)
            await self._finish_refused_takeoff("; ".join(str(r) for r in bad))
            return
        await self.link.for_all("set_takeoff_altitude", lambda v: v.action.set_takeoff_altitude(alt), timeout=3.0)
        res = await self.link.for_all("takeoff", lambda v: v.action.takeoff(), timeout=5.0)
        bad = [r for r in res.values() if not r.ok]
        if bad:
            await self.abort("take-off refused: " + "; ".join(str(r) for r in bad), [r.sysid for r in bad], "command")
            return
        deadline = time.monotonic() + 10.0 + 3.0 * alt
        while time.monotonic() < deadline and not self._aborting:
            low = [s for s in self.link.states.values() if not (s.rel_alt >= alt - 0.3)]
            if not low:
                break
            await asyncio.sleep(0.1)
        if self._aborting:
            return
        low = [s for s in self.link.states.values() if not (s.rel_alt >= alt - 0.3)]
        if low:
            await self.abort("take-off: " + ", ".join(f"{s.label} at {s.rel_alt:.1f} m, not {alt:.1f} m" for s in low),
                             [s.sysid for s in low], "command")
            return
        # GUIDED with a position target at the take-off height, straight under each start slot
        t_c0 = self._climb_start(alt)
        self.mclock.clock = t_c0
        pos, _ = self.traj.sample_at(t_c0)
        res = await self.link.for_all("offboard_start", lambda v: v.enter_guided(pos[v.cfg.slot], self.yaw_at(t_c0, v.cfg.slot)),
                                      timeout=5.0)
        bad = [r for r in res.values() if not r.ok]
        if bad:
            await self.abort("entering GUIDED failed: " + "; ".join(str(r) for r in bad), [r.sysid for r in bad], "command")
            return
        for v in self.link.vehicles.values():
            self._sp[v.sysid] = (pos[v.cfg.slot], np.zeros(3))
        await asyncio.sleep(1.5)  # heartbeat (1 Hz) shows GUIDED before the mode rule is armed
        self.monitor.rules = set(FLIGHT_RULES)
        self._set_phase("airborne", clock=t_c0)

    def _climb_start(self, alt: float) -> float:
        """First plan time (s, < 0) at which every UAV's planned climb has passed ``alt``."""
        z = self.traj.pos[:, :, 2].min(axis=0)
        pre = (self.traj.t <= 0) & (z >= alt)
        return float(self.traj.t[np.argmax(pre)]) if pre.any() else 0.0

    async def _finish_refused_takeoff(self, why: str) -> None:
        self.outcome, self.abort_reason, self.abort_rule = "aborted", f"arming refused: {why}", "command"
        self.log.event("abort", reason=self.abort_reason, rule="command")
        self._set_phase("aborted")
        self.done.set()

    # ------------------------------------------------------------------ the stream
    async def start(self) -> None:
        """Climb to the start slots and fly the mission (returns at once; watch ``done``)."""
        if self.phase != "airborne":
            raise FlightError(f"start needs the formation airborne and holding (phase is {self.phase})")
        self.monitor.rules = set(FLIGHT_RULES) | {"tracking"}
        self._set_phase("climb" if self.clock < 0 else "mission")
        self.camera.start(self.controlled)
        self._stream_task = self._scope.spawn(self._stream(), "setpoint-stream")

    def pause(self) -> bool:
        if self.phase in ("climb", "mission") and not self.paused:
            self.paused = True
            self.log.event("pause", clock=self.clock)
            return True
        return False

    def resume(self) -> bool:
        if self.paused:
            self.paused = False
            self.log.event("resume", clock=self.clock)
            return True
        return False

    def _errors(self, now: float, vehicles: list[VehicleLink]) -> dict[int, float]:
        """Each vehicle's distance (m) from its GUIDED target at ``now``: the last setpoint sent,
        run on with its velocity since it was sent, as the firmware runs it (GUID_TIMEOUT at most)."""
        errs = {}
        run_on = self.x.guid_timeout
        for v in vehicles:
            sp = self._sp.get(v.sysid)
            p = extrapolated(v.state, now)
            if sp is not None and p is not None:
                target = sp[0] + sp[1] * min(max(now - self._sp_sent.get(v.sysid, now), 0.0), run_on)
                errs[v.sysid] = math.dist(p.tolist(), target.tolist())
        return errs

    async def _stream(self) -> None:
        period = 1.0 / self.rate_hz
        t0 = time.monotonic()
        k = 0
        clock = self.mclock
        clock.begin(t0)
        while not self._stop_stream.is_set():
            target_t = t0 + k * period
            delay = target_t - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            now = time.monotonic()
            late = now - target_t
            if late > period:  # fell behind by whole ticks: skip them, keep the schedule
                k = int((now - t0) / period)
                self.ticks_skipped += int(late / period)
            self.tick_lateness_ms.append(late * 1000.0)
            self.tick_times.append(now)
            k += 1
            if self._stop_stream.is_set():
                break

            errs = self._errors(now, self.controlled)
            self.tracking_errors = errs
            self.tracking_error = max(errs.values(), default=0.0)
            held = self.paused or self.monitor.positioning_hold  # positioning lost: stand still, wait
            step = clock.tick(now, errs, held)
            if step.ended is not None:
                self._log_gate_wait(step.ended)
            if step.lagging:
                worst = max(errs, key=errs.get)
                await self.abort(f"{self.link.states[worst].label}: {errs[worst]:.1f} m behind its setpoint; the "
                                 f"formation is {clock.lag_s:.1f} s behind the plan (lag timeout "
                                 f"{self.x.lag_timeout:.0f} s)", [worst], "lag")
                return
            self._advance(step.old, step.new, now)
            if self.overhead.active:
                self.overhead.on_clock(self.clock, self.controlled)
            if self.camera.active:
                self.camera.on_clock(self.clock, self.controlled, self.factor)

            pos, vel = self.traj.sample_at(self.clock)
            vel = vel * self.factor
            # the heading YAW_LEAD_S of wall time ahead (in plan time at the clock's rate): the firmware's
            # heading lags its target by about that, so it faces each picture's yaw at the picture
            i_yaw = min(max(int(np.searchsorted(self.traj.t, self.clock + YAW_LEAD_S * self.factor)), 0),
                        self.traj.t.size - 1)
            ahead = [(tau, self.traj.sample_at(self.clock + tau * self.factor)[0])
                     for tau in self._taus]
            sends = []
            vehicles = self.controlled  # once per tick: an abort may change it while we send
            for v in vehicles:
                n = v.cfg.slot
                self._sp[v.sysid] = (pos[n], vel[n])
                self._sp_sent[v.sysid] = now
                self.monitor.setpoints[v.sysid] = Setpoint(pos[n], vel[n], [(t, a[n]) for t, a in ahead])
                sends.append(v.send_setpoint(pos[n], vel[n], float(self._yaw[n, i_yaw]), unless=self._stop_stream))
            results = await asyncio.gather(*sends, return_exceptions=True)
            for v, r in zip(vehicles, results):
                if isinstance(r, Exception):
                    self.log.event("setpoint_error", sysid=v.sysid, error=str(r) or type(r).__name__)
            if clock.done:
                self._end_task = asyncio.get_running_loop().create_task(self._complete(), name="complete")
                return

    def _log_gate_wait(self, w: GateWait) -> None:
        """The clock passed a boundary it stood at: log how long (wall s) and for whom."""
        rec = {"gate_s": round(w.gate, 3), "waited_s": round((w.until or w.since) - w.since, 2),
               "for": {self.link.states[k].label: round(e, 2) for k, e in sorted(w.worst.items())}}
        self.gate_waits.append(rec)
        self.log.event("gate_wait", **rec)

    def _advance(self, old: float, new: float, now: float) -> None:
        """Record boundary crossings: mission start, t1..t4 of every transition, plan phases."""
        if old < 0.0 <= new:
            self.mission_t0 = now - (new - 0.0)
            self.monitor.rules.add("altitude")
            self._set_phase("mission")
            self.log.event("mission_start", clock=new)
            for cb in list(self.mission_start_listeners):
                cb()
        if self.mission_t0 is None:
            return
        elapsed = now - self.mission_t0
        for rec in self.transitions:
            for key, t in rec.planned.items():
                if old < t <= new and key not in rec.actual:
                    rec.actual[key] = elapsed
                    self.log.event("transition", shape=rec.shape, gap=rec.gap, point=key, planned=t, actual=elapsed)
        i = min(max(int(np.searchsorted(self.traj.t, new)), 0), self.traj.t.size - 1)
        mp = self.traj.phase_name(i)
        if mp != self.mission_phase:
            self.mission_phase = mp
            self.log.event("mission_phase", phase=mp, clock=new, mission_t=elapsed)

    def stop_formation_control(self) -> None:
        """The stream ends: no more setpoints, rules or formation figures."""
        self._stop_stream.set()
        self.monitor.rules = set()
        self.monitor.setpoints = {}
        self.monitor.recording = False
        if self.mission_t0 is not None and self.mission_elapsed is None:
            self.mission_elapsed = time.monotonic() - self.mission_t0

    async def _complete(self) -> None:
        self.stop_formation_control()
        self.outcome = "completed"
        self.log.event("complete", clock=self.clock, mission_t=self.mission_time)
        self._set_phase("complete")
        action = self.x.end_action
        if action == "hold":
            self._set_phase("holding")
            for v in self.controlled:
                self.left_armed[v.sysid] = (f"holding in {v.state.mode} at {v.state.rel_alt:.1f} m (end_action hold): "
                                            "still armed and in the air")
            self.log.event("left_armed", vehicles={str(k): w for k, w in self.left_armed.items()})
            self.done.set()
            return
        await self._return(self.controlled, action)

    # ------------------------------------------------------------------ abort and operator commands
    async def _on_violation(self, v: Violation) -> None:
        self.log.event("safety", **v.to_dict())
        await self.abort(v.message, list(v.sysids), v.rule, sample_time=v.sample_time)

    async def abort(self, reason: str, sysids: list[int] | None = None, rule: str = "operator",
                    sample_time: float | None = None) -> None:
        """Hold every GCS-controlled vehicle at once, then the mission's abort action."""
        if self._aborting or self.phase in ("idle", "preflight", "ready", "refused", "landed", "aborted"):
            if not self._aborting and self.phase in ("ready", "idle"):
                self.log.event("abort_ignored", reason=reason, phase=self.phase)
            return
        self._aborting = True
        t_detect = sample_time if sample_time is not None else time.monotonic()
        self.stop_formation_control()
        self.camera.stop(f"abort ({rule})")
        self.outcome, self.abort_reason, self.abort_rule = "aborted", reason, rule
        self.abort_vehicles = list(sysids or [])
        now = time.monotonic()
        targets: list[VehicleLink] = []
        for v in self.controlled:
            st = v.state
            silent = st.link_age(now) > self.limits.link_timeout
            if st.mode in (GUIDED, UNKNOWN_MODE) or silent or self.phase == "takeoff":
                targets.append(v)
            elif st.armed:
                self.left_alone[v.sysid] = st.mode
        results = await self._send_holds(targets, self._hold_targets(targets, rule, sysids or [], now))
        t_sent = time.monotonic()
        self.abort_latency_ms = (t_sent - t_detect) * 1000.0
        self.log.event("abort", reason=reason, rule=rule, sysids=self.abort_vehicles, clock=round(self.clock, 2),
                       latency_ms=round(self.abort_latency_ms, 1), held=[r.sysid for r in results if r.ok],
                       left_alone={str(k): m for k, m in self.left_alone.items()},
                       holds={str(s): [round(float(c), 2) for c in q] for s, q in self._holds.items()},
                       routed=sorted(self._routes))
        self._set_phase("aborting", reason=reason)
        self._start_guard(self.x.abort_action)  # separation is watched through the hold and the return
        if self.x.abort_hold_s > 0:
            await asyncio.sleep(self.x.abort_hold_s)
        await self._return(targets, self.x.abort_action)

    async def _send_holds(self, targets: list[VehicleLink], hold_at: dict[int, np.ndarray], name: str = "hold_setpoint"):
        """A position setpoint (zero velocity) to each vehicle at once; one result each."""
        holds = []
        for v in targets:
            p = hold_at.get(v.sysid)
            if p is None or v.frame is None:
                continue
            self._hold_sent[v.sysid] = np.asarray(p, dtype=float)
            holds.append(self.link.command(v.sysid, name,
                                           lambda vl, p=p: vl.send_setpoint(p, (0.0, 0.0, 0.0), vl.state.yaw_deg
                                                                            if math.isfinite(vl.state.yaw_deg) else 0.0),
                                           timeout=0.5))
        return await asyncio.gather(*holds)

    def _cover_margin(self) -> float:
        """m beyond r_Q + return_margin by which an abort's climb keeps clear of an overhead: the
        proof's COVER_MARGIN_M, or the largest tracking error flown so far if that is more (the
        day's wind moves the vehicles about their setpoints by as much while they hold and climb),
        at most ``tracking_abort``."""
        seen = self.monitor.max_tracking_error
        seen = seen if math.isfinite(seen) else 0.0
        return max(COVER_MARGIN_M, min(seen, self.x.tracking_abort))

    def climb_gate_m(self) -> float:
        """m: a vehicle climbs to its RTL height only while its straight climb from where it is
        clears every overhead by this much (r_Q + return_margin + half the cover margin: the
        other half is left for its drift in the climb)."""
        return self.return_proof.obstacle_limit_m + self._cover_margin_m / 2.0

    def _climb_blocked(self, sysid: int, p: np.ndarray | None) -> bool:
        """True if the straight climb from p (ENU m) to the vehicle's RTL height comes closer to an
        overhead than :meth:`climb_gate_m` (False on a site without overheads)."""
        if not self._over or p is None:
            return False
        height = self.return_proof.heights[self.slot_of[sysid]]
        return float(climb_clearance(self._over, np.asarray(p, dtype=float), height)) < self.climb_gate_m()

    def _hold_targets(self, targets: list[VehicleLink], rule: str, sysids: list[int], now: float,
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
        point to the hold (:meth:`_reach_holds` steps them in lockstep), the off-track one first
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
        a_brake = self.mission.constraints.max_accel
        streaming = self._stream_task is not None and self.mclock.ticked
        not_before = None
        for v in targets:
            if v.state.link_age(now) > self.limits.link_timeout:
                clock_heard, factor = self.mclock.clock_at(v.state.last_heard)
                t_lost = clock_heard + self.x.guid_timeout * factor
                not_before = t_lost if not_before is None else min(not_before, t_lost)
        self._cover_margin_m = self._cover_margin()
        covered = self.return_proof.covered
        if self._over and streaming and self._cover_margin_m > COVER_MARGIN_M:
            covered = covered_times(self.traj, self.site, np.asarray(self.return_proof.heights),
                                    self.return_proof.obstacle_limit_m + self._cover_margin_m)
        t_hold = hold_time(self.traj, self.clock, self.return_proof.params, not_before, covered) if streaming else None
        t_brake = hold_time(self.traj, self.clock, self.return_proof.params, not_before) if streaming else None
        # a hold moved on along the plan, out from under an overhead: the climb waits until it is reached
        self._hold_far = t_hold is not None and t_hold > t_brake + 1e-6
        plan_hold = self.traj.sample_at(t_hold)[0] if t_hold is not None else None
        off_track: list[VehicleLink] = []  # linked, far from their setpoints, braking to below an overhead
        for v in targets:
            st = v.state
            fresh = st.link_age(now) <= self.limits.link_timeout
            p = extrapolated(st, now) if fresh else None
            err = self.tracking_errors.get(v.sysid, math.inf)
            if p is not None and plan_hold is not None and err <= 2 * self.x.tracking_tolerance:
                out[v.sysid] = np.array(plan_hold[v.cfg.slot], dtype=float)
                continue
            if p is not None and st.vel_enu is not None:
                # where braking at max_accel ends, so it stops without overshooting and coming back
                p = brake_end(p, np.array([*st.vel_enu[:2], 0.0]), a_brake)
            if p is not None and plan_hold is not None and self._climb_blocked(v.sysid, p):
                off_track.append(v)
            if p is None and streaming:
                self.lost_at[v.sysid] = st.last_heard
                clock_heard, factor = self.mclock.clock_at(st.last_heard)
                p = lost_hold(self.traj, clock_heard, self.x.guid_timeout * factor, v.cfg.slot)
            if p is None:
                p = self._sp.get(v.sysid, (st.enu, None))[0]
            if p is not None:
                out[v.sysid] = np.array(p, dtype=float)
        if off_track or (self._hold_far and route_far):
            # a hold moved on along the plan is reached along the plan, in lockstep, not in a
            # straight line at WPNAV_SPEED (a gust on the way would have a straight line to itself)
            self._plan_way_out(targets, off_track, out, t_brake, t_hold, now)
        split = self.x.abort_split
        if rule in ("separation", "predicted_separation") and len(sysids) == 2 and split > 0 and all(s in out for s in sysids):
            lo, hi = sorted(sysids, key=lambda s: self.return_proof.heights[self.slot_of[s]])
            away = out[hi][:2] - out[lo][:2]
            away = away / max(float(np.linalg.norm(away)), 1e-6)
            for s_, dz, side in ((hi, split, 1.0), (lo, -split, -1.0)):
                step = np.array([*(side * away * split / 2), 0.0])
                if self._climb_blocked(s_, out[s_] + step) and not self._climb_blocked(s_, out[s_]):
                    step[:2] = 0.0  # the step aside would put its climb under an overhead: up/down only
                third = [q for o, q in out.items() if o not in sysids]
                if third and self._nearest(out[s_] + step, third) < min(self._nearest(out[s_], third),
                                                                        self.return_proof.pair_limit_m):
                    step[:2] = 0.0  # the step aside would near a third vehicle's hold (a line of three)
                way = [out[s_], *self._routes.get(s_, [])[:-1]]  # the hold, and the way to it
                if self._step_nears_a_solid(way, step):
                    step[:2] = 0.0  # the step aside would take it toward a pier or the deck: up/down only
                for q in way:
                    q += step
                    q[2] = q[2] + dz if dz > 0 else max(q[2] + dz, 2.0)
                if s_ in self._routes:
                    self._routes[s_][-1] = out[s_]
        self._holds = out
        # what is sent now: the hold itself, or the first waypoint of the way out from under
        return {s_: (self._routes[s_][0] if s_ in self._routes else q) for s_, q in out.items()}

    def _step_nears_a_solid(self, way: list[np.ndarray], step: np.ndarray) -> bool:
        """True if shifting every point of ``way`` (a hold, or a way out and its hold; ENU m) by
        ``step`` brings it closer to a solid than r_Q + return_margin, and closer than unshifted."""
        if not len(self.site) or not way:
            return False
        pts = np.asarray(way, dtype=float)
        before = float(self.site.nearest_clearance(pts)[0].min())
        after = float(self.site.nearest_clearance(pts + step)[0].min())
        return after < min(before, self.return_proof.obstacle_limit_m)

    @staticmethod
    def _nearest(p: np.ndarray, others: list[np.ndarray]) -> float:
        """m: horizontal distance from p to the nearest of ``others`` (ENU m)."""
        return float(min(np.linalg.norm(np.asarray(q)[:2] - p[:2]) for q in others))

    def _plan_way_out(self, targets: list[VehicleLink], off_track: list[VehicleLink], out: dict[int, np.ndarray],
                      t_brake: float, t_hold: float, now: float) -> None:
        """The formation moves out from under an overhead together: waypoints every ROUTE_STEP_S of
        plan time from ``t_brake`` to ``t_hold`` along each linked UAV's own track (the same plan
        times for all, so the plan's separations hold at every step), into ``self._routes`` and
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
                need = min(self.return_proof.obstacle_limit_m,
                           float(self.site.nearest_clearance(here)[0]) - ROUTE_SLACK_M)
                ok = path >= need and not self._climb_blocked(v.sysid, route[-1])
                err = self.tracking_errors.get(v.sysid, math.inf)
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
            self._routes[v.sysid] = route
            out[v.sysid] = route[-1]
        held = {s: q for s, q in out.items() if s not in self._routes}  # they stay: the others must pass clear
        label = {v.sysid: v.state.label for v in targets}
        ways = {s: np.vstack([self.link.states[s].enu, *r]) for s, r in self._routes.items()}
        near = [(s, h) for s, w in ways.items() for h, q in held.items()
                if polyline_distance(w, q) < self.return_proof.pair_limit_m]
        if near:
            self.log.event("hold_out_from_under", ok=False, sysids=sorted(self._routes),
                           why="the formation's way out along the plan passes within "
                               f"{self.return_proof.pair_limit_m:.2f} m of a vehicle that stays ("
                               + ", ".join(f"{label.get(a, a)} near {label.get(b, b)}" for a, b in near)
                               + "): every vehicle holds where it brakes, for the pilot")
            for s in list(self._routes):
                out[s] = np.array(track[self.slot_of[s], 0], dtype=float)
            self._routes.clear()
        if self._routes:
            self._hold_far = True

    async def hand_over_to_failsafe(self, reason: str) -> None:
        """The GCS is going away with vehicles in the air: the formation brakes together along the
        plan and holds there, and each vehicle's own GCS failsafe then takes it home at its proven
        height and time (RTL_ALT and FS_GCS_TIMEOUT as the return proof set them)."""
        now = time.monotonic()
        streaming = self.phase in ("climb", "mission")
        self.stop_formation_control()
        vehicles = [v for v in self.controlled if v.state.armed and v.state.mode == GUIDED]
        if streaming:
            # the GCS will not be there to step a way out: a hold moved on along the plan is sent whole
            holds = self._hold_targets(vehicles, "operator", [], now, route_far=False)
        else:
            holds = {v.sysid: extrapolated(v.state, now) for v in vehicles if v.state.enu is not None}
        await self._send_holds(vehicles, holds)
        if self.overhead.active:  # those holding out from under the overheads: their own RTL may take them home
            await self.overhead.restore([v for v in vehicles if not self._climb_blocked(v.sysid, holds.get(v.sysid))],
                                        self.clock, "handover")
        proof = self.return_proof
        self.log.event("handover", reason=reason, held=[v.sysid for v in vehicles],
                       failsafe={str(v.sysid): {"rtl_alt_m": proof.heights[v.cfg.slot],
                                                "fs_gcs_timeout_s": proof.fs_gcs_timeouts[v.cfg.slot]}
                                 for v in self.link.vehicles.values()})

    async def return_to_launch(self) -> None:
        """Operator: stop the mission and bring everyone home (staggered RTL altitudes)."""
        await self._operator_return("rtl")

    async def land(self) -> None:
        """Operator: stop the mission and land every vehicle where it is."""
        await self._operator_return("land")

    async def _operator_return(self, action: str) -> None:
        if self.phase in ("idle", "preflight", "ready", "refused", "landed") or self._aborting:
            return
        self._aborting = True
        was_streaming = self.phase in ("climb", "mission")
        now = time.monotonic()
        self.stop_formation_control()
        if self.outcome is None:
            self.outcome, self.abort_rule = "aborted", "operator"
            self.abort_reason = f"operator: {'return to launch' if action == 'rtl' else 'land'}"
        self.log.event("operator", action=action)
        vehicles = self.controlled
        if was_streaming:  # the formation brakes together along the plan before it goes home
            await self._send_holds(vehicles, self._hold_targets(vehicles, "operator", [], now))
            self._start_guard(action)
            await asyncio.sleep(self.x.abort_hold_s)
        await self._return(vehicles, action)

    async def _climb_to_return_heights(self, vehicles: list[VehicleLink]) -> None:
        """Before anyone sets off home: every GUIDED vehicle climbs straight up to its RTL height
        (as the return proof chose them), and the return starts only when all are up.  A vehicle
        whose link is lost follows its own failsafe schedule (FS_GCS_TIMEOUT, then its RTL climb):
        the others set off before it starts if they are up LOST_MARGIN_S earlier, else once it has
        climbed (by the clock; sooner if its telemetry comes back and shows it up)."""
        proof = self.return_proof
        heights = {v.sysid: proof.heights[v.cfg.slot] for v in vehicles}
        now = time.monotonic()
        if self._hold_far:
            await self._reach_holds(vehicles)
            now = time.monotonic()
        climbers: dict[int, np.ndarray] = {}
        for v in vehicles:
            st = v.state
            if st.link_age(now) > self.limits.link_timeout or st.mode != GUIDED or v.frame is None:
                continue
            p = self._holds.get(v.sysid)
            p = np.array(p if p is not None else (extrapolated(st, now) if st.enu is not None else st.enu), dtype=float)
            if p is not None and np.all(np.isfinite(p)) and p[2] < heights[v.sysid] - 0.3:
                if self._climb_blocked(v.sysid, p):  # its hold is below an overhead: it stays, for the pilot
                    self._stay_under_overhead(v, p, "its hold is below an overhead")
                    continue
                climbers[v.sysid] = np.array([p[0], p[1], heights[v.sysid]])
        if self.overhead.active:  # out from under the overheads: a failsafe may take them home; climbers on their way up
            self.overhead.restore_soon([v for v in vehicles if v.state.link_age(now) <= self.limits.link_timeout
                                        and v.sysid not in climbers and v.sysid not in self.staying],
                                       self.clock, "return climb")
        lost = {}
        climb_after = {s: now for s in climbers}
        clear = 2 * self.mission.constraints.r_q + self.x.return_margin
        for s, heard in self.lost_at.items():
            slot = self.slot_of[s]
            start = heard + proof.fs_gcs_timeouts[slot]
            p_lost = self._holds.get(s, np.zeros(3))
            if self.overhead.brakes(s):  # it will brake and hover where it stopped (FS_GCS_ENABLE 7)
                for c in list(climbers):  # never climb into it; nobody waits for it
                    p = self._holds.get(c)
                    if p is not None and np.linalg.norm(p[:2] - p_lost[:2]) < clear and p[2] < p_lost[2]:
                        del climbers[c]
                        self.staying.add(c)
                        self.left_alone[c] = f"GUIDED, holding under {self.link.states[s].label} (lost, hovering)"
                continue
            climbed = start + max(0.0, proof.heights[slot] - p_lost[2]) / proof.params.climb
            lost[s] = (start, climbed)
            for c in climbers:  # never climb into a lost vehicle above: wait until it has climbed and gone
                p = self._holds.get(c)
                if p is not None and np.linalg.norm(p[:2] - p_lost[:2]) < clear and p[2] < p_lost[2]:
                    climb_after[c] = max(climb_after[c], climbed + clear / proof.params.speed)
        self.log.event("return_climb", heights={str(s): h for s, h in heights.items()},
                       climbing=sorted(climbers), lost={str(s): [round(a - now, 1), round(b - now, 1)]
                                                        for s, (a, b) in lost.items()})
        if not climbers and not lost:
            return
        climb = proof.params.climb
        need = max([climb_after[s] - now + (c[2] - (self.link.states[s].rel_alt if math.isfinite(
            self.link.states[s].rel_alt) else 0.0)) / climb for s, c in climbers.items()] + [0.0])
        deadline = now + need + 15.0
        last_send = -math.inf
        climbing: set[int] = set()  # passed the climb gate at least once (their failsafe is RTL again)
        while time.monotonic() < deadline:
            t = time.monotonic()
            up = [s for s, c in climbers.items() if self.link.states[s].rel_alt >= c[2] - 0.5
                  or self.link.states[s].mode != GUIDED or self._runaway(s, c)]
            if len(up) == len(climbers):
                waiting = [s for s, (start, climbed) in lost.items()
                           if not t < start - LOST_MARGIN_S and t < climbed
                           and not self.link.states[s].rel_alt >= proof.heights[self.slot_of[s]] - 0.5]
                if not waiting:
                    break
            if t - last_send > 1.0:
                last_send = t
                todo = [v for v in vehicles if v.sysid in climbers and v.sysid not in self._guard_paused
                        and v.sysid not in up and t >= climb_after[v.sysid]]
                # a climb goes on only while the vehicle's own column, from where it is, clears the
                # overheads; blown toward one, it stops climbing and is pulled back over its hold
                blocked = [v for v in todo if self._climb_blocked(v.sysid, v.state.enu)]
                go = [v for v in todo if v not in blocked]
                if self.overhead.active and [v for v in go if v.sysid not in climbing]:
                    self.overhead.restore_soon([v for v in go if v.sysid not in climbing], self.clock, "return climb")
                climbing.update(v.sysid for v in go)
                await self._send_holds(go, climbers, "climb_setpoint")
                if blocked:
                    await self._send_holds(blocked, {v.sysid: np.array([*climbers[v.sysid][:2], v.state.enu[2]])
                                                     for v in blocked}, "climb_paused")
            await asyncio.sleep(0.1)
        for v in vehicles:  # still below an overhead's reach at the end: no RTL climbs it into one
            if v.sysid in climbers and v.state.mode == GUIDED and self._climb_blocked(v.sysid, v.state.enu):
                self._stay_under_overhead(v, v.state.enu, "its climb never cleared the overhead")
        self.log.event("return_start", waited_s=round(time.monotonic() - now, 1),
                       heights={str(s): round(self.link.states[s].rel_alt, 1) for s in heights})

    def _stay_under_overhead(self, v: VehicleLink, p: np.ndarray, why: str) -> None:
        """The vehicle holds in GUIDED where it is, for the pilot, and gets no RTL: its straight
        climb from p (ENU m) would come within :meth:`climb_gate_m` of an overhead solid."""
        clear, over = min(((float(climb_clearance([s], p, self.return_proof.heights[v.cfg.slot])), s)
                           for s in self._over), key=lambda c: c[0])
        self.staying.add(v.sysid)
        if self.overhead.active:  # a lost GCS now must leave it braking and hovering, not climbing on its RTL
            self.overhead.brake_soon([v], self.clock, "held below an overhead")
        self.left_alone[v.sysid] = (f"GUIDED, holding below {over.label!r} at {p[2]:.1f} m for the pilot "
                                    f"(its climb would pass {clear:.2f} m from it)")
        self.log.event("climb_blocked", sysid=v.sysid, vehicle=v.state.label, overhead=over.label,
                       at=[round(float(c), 2) for c in p], clearance_m=round(clear, 2),
                       gate_m=round(self.climb_gate_m(), 2),
                       reason=f"{v.state.label}: {why} ({over.label!r}: its climb to "
                              f"{self.return_proof.heights[v.cfg.slot]:.0f} m would pass {clear:.2f} m from it, "
                              f"limit {self.climb_gate_m():.2f} m); it holds in GUIDED for the pilot, no RTL")

    async def _reach_holds(self, vehicles: list[VehicleLink]) -> None:
        """Wait until every linked GUIDED vehicle is within HOLD_REACHED_M (horizontally) of its hold,
        which the abort moved on along the plan to where no climb meets an overhead; at most the
        time the plan takes there at half the ground speed, plus 10 s."""
        far = {v.sysid: self._holds[v.sysid] for v in vehicles if v.sysid in self._holds}

        def away(s: int) -> float:  # horizontal distance to its hold (m); 0 without a position
            enu = self.link.states[s].enu
            return 0.0 if enu is None else float(np.linalg.norm(enu[:2] - far[s][:2]))

        start = time.monotonic()
        dist = {s: away(s) for s in far}
        length = {s: sum(float(np.linalg.norm(b[:2] - a[:2])) for a, b in zip(r[:-1], r[1:])) + dist[s]
                  for s, r in self._routes.items() if s in far}
        deadline = start + 2.0 * max([*dist.values(), *length.values(), 0.0]) / self.mission.constraints.ground_speed \
            + 10.0
        by_id = {v.sysid: v for v in vehicles}
        step = 0  # the formation's common waypoint on its way out from under an overhead
        while time.monotonic() < deadline:
            now = time.monotonic()
            live = [s for s in self._routes if s in by_id and self.link.states[s].mode == GUIDED
                    and self.link.states[s].link_age(now) <= self.limits.link_timeout
                    and self.link.states[s].enu is not None]
            last = min((len(self._routes[s]) for s in live), default=1) - 1
            if live and step < last and all(
                    float(np.linalg.norm(self.link.states[s].enu[:2] - self._routes[s][step][:2])) <= ROUTE_REACHED_M
                    for s in live):  # every one has passed this waypoint: all on to the next, together
                step += 1
                await self._send_holds([by_id[s] for s in live], {s: self._routes[s][step] for s in live},
                                       "route_setpoint")
            if not [s for s in far if self.link.states[s].link_age(now) <= self.limits.link_timeout
                    and self.link.states[s].mode == GUIDED and away(s) > HOLD_REACHED_M]:
                break
            await asyncio.sleep(0.1)
        self.log.event("hold_reached", waited_s=round(time.monotonic() - start, 1),
                       distance_m={str(s): round(d, 1) for s, d in dist.items()},
                       missing=[s for s in far if away(s) > HOLD_REACHED_M])

    def _runaway(self, sysid: int, climb_to: np.ndarray) -> bool:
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

    def _start_guard(self, action: str) -> None:
        """Start the return guard (once): it runs until the return has ended."""
        if self._guard_task is None or self._guard_task.done():
            self._guard_task = self._scope.spawn(self._guard_return(action), "return-guard")

    async def _guard_return(self, action: str) -> None:
        """Through the hold and the return: keep watching every pair of vehicles under GCS control
        and act.  A pair closer than 2 r_Q + separation_abort_margin: the one closing faster stops
        (in GUIDED a hold setpoint where :meth:`_guard_stop` says, BRAKE otherwise) until the pair
        is 1 m clear again for 2 s, then goes on in ``action``'s mode (rtl or land) unless it is
        still in GUIDED."""
        mode = RETURN_MODES[action]
        limit = self.limits.min_separation
        paused: dict[int, float] = {}
        self._guard_paused = paused
        while True:
            await asyncio.sleep(0.1)
            now = time.monotonic()
            live = [v for v in self.link.vehicles.values() if v.sysid not in self.left_alone and v.state.armed
                    and v.state.link_age(now) <= self.limits.link_timeout and v.state.enu is not None
                    and v.state.rel_alt > 0.5]
            pos = {v.sysid: extrapolated(v.state, now) for v in live}
            close_to: dict[int, float] = {}
            for a, b in itertools.combinations(live, 2):
                rel = pos[b.sysid] - pos[a.sysid]
                d = float(np.linalg.norm(rel))
                self.return_min_separation = min(self.return_min_separation, d)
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
                    stop = self._guard_stop(mover, live, pos)
                    act.update(stop_at=stop.kind, stop_clear_m=round(stop.clear_m, 2))
                    res = (await self._send_holds([mover], {mover.sysid: stop.point}, "guard_hold"))[0]
                else:
                    res = await self.link.hold(mover.sysid)
                act["ok"] = res.ok
                self.return_guard_actions.append(act)
                self.log.event("return_guard", **act)
            for s, t0 in list(paused.items()):
                if now - t0 > 2.0 and close_to.get(s, math.inf) > limit + 1.0:
                    del paused[s]
                    if self.link.states[s].mode not in (GUIDED, mode):
                        send = (lambda v: v.action.return_to_launch()) if action == "rtl" else (lambda v: v.action.land())
                        await self.link.command(s, f"resume_{action}", send, 3.0)
                    self.log.event("return_guard", guard="resume", sysid=s)

    def _guard_stop(self, mover: VehicleLink, live: list[VehicleLink], pos: dict[int, np.ndarray]) -> GuardStop:
        """Where the guard holds a GUIDED vehicle that closes on another (:func:`guard_stop`): during
        an abort's hold it keeps its hold, or the first waypoint of its way out along the plan
        (perhaps split away from its pair), when that rests clear of every other vehicle by the
        pair limit; otherwise where its braking ends or where it is, whichever rests farther from
        the others (their positions, brake ends and the setpoints they were last sent)."""
        target = self._hold_sent.get(mover.sysid) if self.phase == "aborting" else None
        others = [(pos[o.sysid], o.state.vel_enu, self._hold_sent.get(o.sysid) if o.state.mode == GUIDED else None)
                  for o in live if o.sysid != mover.sysid]
        return guard_stop(pos[mover.sysid], mover.state.vel_enu, self.mission.constraints.max_accel, target, others,
                          max(self.limits.min_separation, self.return_proof.pair_limit_m))

    async def _return(self, vehicles: list[VehicleLink], action: str) -> None:
        """Return (climb to the RTL heights, then RTL) or land, watched by the return guard, and
        keep at it until every vehicle is down and disarmed."""
        self._start_guard(action)
        try:
            await self._return_and_wait(vehicles, action)
        finally:
            if self._guard_task is not None:
                self._guard_task.cancel()

    async def _return_and_wait(self, vehicles: list[VehicleLink], action: str) -> None:
        want = RETURN_MODES[action]
        self._set_phase("returning" if action == "rtl" else "landing")
        if action == "rtl":
            await self._climb_to_return_heights(vehicles)
        send = (lambda v: v.action.return_to_launch()) if action == "rtl" else (lambda v: v.action.land())
        ids = [v.sysid for v in vehicles if v.sysid not in self.staying]
        await self.link.for_all(action, send, sysids=[s for s in ids if s not in self._guard_paused],
                                timeout=3.0)
        deadline = time.monotonic() + self.x.landed_timeout
        last_try = time.monotonic()
        while time.monotonic() < deadline:
            await self._disarm_the_landed(ids)
            given_up = set(self.disarms.given_up())
            pending = [s for s in ids if self.link.states[s].armed is not False and s not in given_up]
            if not pending:
                break
            if time.monotonic() - last_try > 3.0:
                last_try = time.monotonic()
                retry = [s for s in pending if self.link.states[s].mode not in (want, *RETURN_MODES.values())
                         and self.link.states[s].link_age() < self.limits.link_timeout and s not in self._guard_paused]
                if retry:
                    await self.link.for_all(action, send, sysids=retry, timeout=3.0)
            await asyncio.sleep(0.25)
        self._judge_endings(ids)
        await self.fence.finish(ids)
        self.log.event("down", vehicles={str(k): v for k, v in self.vehicle_results.items()})
        if self.left_armed or self.left_armed_with_pilot:
            self.log.event("left_armed", vehicles={str(k): w for k, w in self.left_armed.items()},
                           with_pilot={str(k): w for k, w in self.left_armed_with_pilot.items()})
        self._set_phase("landed" if all(self.link.states[s].armed is False for s in ids) else "aborted")
        self.done.set()

    async def _disarm_the_landed(self, ids: list[int]) -> None:
        """Disarm (never forced) each vehicle landed, still and armed for DisarmWatch's settle
        time; record what it answered."""
        now = time.monotonic()
        for s in ids:
            st = self.link.states[s]
            self.disarms.sample(s, now=now, landed=self.touchdowns.landed(s), armed=st.armed, vel_enu=st.vel_enu)
        due = self.disarms.due(now)
        if not due:
            return
        res = await self.link.for_all("disarm", lambda v: v.action.disarm(), sysids=due, timeout=3.0)
        for s, r in res.items():
            self.disarms.attempted(s, time.monotonic(), r.ok, r.error)
            self.log.event("disarm", sysid=s, vehicle=self.link.states[s].label, ok=r.ok, error=r.error,
                           attempt=self.disarms.attempts(s))

    def _judge_endings(self, ids: list[int]) -> None:
        """Each vehicle's ending in words (``vehicle_results``), and the ones left armed."""
        crashed = self.touchdowns.crashed()
        for s in ids:
            st = self.link.states[s]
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
            self.vehicle_results[s] = text
        for s, mode in self.left_alone.items():
            st = self.link.states[s]
            text = (crashed[s].describe() if s in crashed else f"left to its pilot/failsafe in {mode}")
            if st.armed is not False:
                self.left_armed_with_pilot[s] = f"{text}; still armed ({st.mode}, {st.rel_alt:.1f} m)"
                text = self.left_armed_with_pilot[s]
            self.vehicle_results[s] = text
        for s in self.vehicle_results:
            self.vehicle_results[s] += self.fence.describe(s)

    # ------------------------------------------------------------------ logs and summary
    def _watch_touchdown(self, st, now: float, mt: float | None) -> None:
        """Judge a touchdown (landing or crash); a crash in flight aborts the mission."""
        if math.isfinite(st.land_speed_mps):
            self.touchdowns.land_speed_mps[st.sysid] = st.land_speed_mps
        td = self.touchdowns.sample(st.sysid, st.label, now=now, enu=st.enu, vel_enu=st.vel_enu, armed=st.armed,
                                    landed=st.landed, mission_t=mt)
        if td is None:
            return
        self.log.event("crash" if td.crashed else "touchdown", **td.to_dict())
        if td.crashed and not self._aborting and self.phase in ("takeoff", "airborne", "climb", "mission"):
            task = asyncio.get_running_loop().create_task(
                self.abort(f"{st.label}: {td.describe()}", [st.sysid], "crash"), name="crash-abort")
            self._side_tasks.add(task)
            task.add_done_callback(self._side_tasks.discard)

    async def _log_telemetry(self) -> None:
        while True:
            now = time.monotonic()
            mt = self.mission_time
            for st in self.link.states.values():
                self._watch_touchdown(st, now, mt)
                if st.fix_type >= 0 and st.armed:
                    self.fixes_seen.setdefault(st.sysid, set()).add(st.fix_type)
                    if math.isfinite(st.h_acc):
                        self.worst_h_acc[st.sysid] = max(self.worst_h_acc.get(st.sysid, 0.0), st.h_acc)
                p = st.enu if st.enu is not None else np.full(3, np.nan)
                v = st.vel_enu if st.vel_enu is not None else np.full(3, np.nan)
                sp = self._sp.get(st.sysid, (np.full(3, np.nan), None))[0]
                self.log.telemetry(st.sysid, {
                    "t": round(time.time(), 3), "mission_t": "" if mt is None else f"{mt:.3f}",
                    "east": p[0], "north": p[1], "up": p[2], "v_east": v[0], "v_north": v[1], "v_up": v[2],
                    "sp_east": sp[0], "sp_north": sp[1], "sp_up": sp[2],
                    "tracking_error": self.tracking_errors.get(st.sysid, math.nan), "mode": st.mode,
                    "armed": st.armed, "landed": st.landed, "battery_pct": st.battery_pct, "gps_fix": st.gps_fix,
                    "satellites": st.satellites, "fix_type": st.fix_type, "h_acc": st.h_acc, "v_acc": st.v_acc,
                    "ekf_pos_var": st.ekf_pos_var,
                    "rtk_age": ("" if self.corrections is None else round(min(self.corrections.stats.age(now), 1e6), 2)),
                    "link_age": min(st.link_age(now), 1e6)})
            await asyncio.sleep(0.1)

    def stream_figures(self) -> dict[str, float]:
        """Setpoint rate (Hz) and tick lateness p50/p99 (ms) over the stream so far."""
        if len(self.tick_times) < 2:
            return {"setpoint_rate_hz": 0.0, "setpoint_jitter_p50_ms": math.nan, "setpoint_jitter_p99_ms": math.nan}
        span = self.tick_times[-1] - self.tick_times[0]
        lat = np.asarray(self.tick_lateness_ms)
        return {"setpoint_rate_hz": (len(self.tick_times) - 1) / span if span > 0 else 0.0,
                "setpoint_jitter_p50_ms": float(np.percentile(lat, 50)),
                "setpoint_jitter_p99_ms": float(np.percentile(lat, 99))}

    @property
    def crashes(self) -> dict[int, Touchdown]:
        return self.touchdowns.crashed()

    def _link_summary(self) -> dict:
        """Per vehicle (GCS id): who it is on its own wire (name, system id, URL, interface, MAVLink
        version configured and heard), its link's health (gcs.link.link_adapter), how late its positions
        arrived (gcs.link.sample_clock) and its firmware (AUTOPILOT_VERSION: gcs.link.autopilot)."""
        health = self.link.link_health()
        out = {}
        for v in self.link.config.vehicles:
            st = self.link.states[v.sysid]
            ap = st.autopilot
            out[str(v.sysid)] = {"name": v.name, "label": v.label, "wire_sysid": v.wire_sysid, "url": v.url,
                                 "interface": v.interface, "mavlink": v.mavlink_version, **health.get(v.name, {}),
                                 "position_delay": st.sample_clock.delay_summary(),
                                 "autopilot": ap.summary() if ap is not None else None}
        return out

    def summary(self) -> dict:
        m = self.monitor
        crashes = self.crashes
        outcome = self.outcome
        if crashes and outcome == "completed":
            outcome = "crashed"  # the mission's clock ran out, but not every vehicle came home whole
        prov = self.mp.provenance
        return {
            "mission": self.mission.name,
            "plan_digest": prov.digest if prov is not None else None,
            "plan": prov.to_dict() if prov is not None else None,
            "outcome": outcome,
            "crashed": {str(s): td.to_dict() for s, td in crashes.items()},
            "abort_reason": self.abort_reason,
            "abort_rule": self.abort_rule,
            "abort_vehicles": self.abort_vehicles,
            "abort_latency_ms": self.abort_latency_ms,
            "photos": self.camera.summary(),
            "min_separation_m": m.min_separation if math.isfinite(m.min_separation) else None,
            "max_pair_distance_m": m.max_pair_distance,
            "max_tracking_error_m": m.max_tracking_error,
            "transitions": [r.to_dict() for r in self.transitions],
            **self.stream_figures(),
            "setpoint_ticks": len(self.tick_times),
            "setpoint_ticks_skipped": self.ticks_skipped,
            "mission_clock_s": self.clock,
            "mission_elapsed_s": self.mission_elapsed,
            "behind_plan_s": self.mclock.lag_s,
            "stalled_s": round(self.stalled_s, 3),
            "gate_waits": self.gate_waits,
            "return_min_separation_m": (self.return_min_separation if math.isfinite(self.return_min_separation)
                                        else None),
            "return_guard_actions": self.return_guard_actions,
            "return_proof": self.return_proof.to_dict(),
            "vehicles": {str(s): r for s, r in self.vehicle_results.items()},
            "left_armed": {str(s): r for s, r in self.left_armed.items()},
            "left_armed_with_pilot": {str(s): r for s, r in self.left_armed_with_pilot.items()},
            "positioning": {
                "need": self.positioning_need.to_dict(),
                "vehicles": {str(s): {"fix_types_seen": sorted(self.fixes_seen.get(s, ())),
                                      "worst_h_acc_m": (round(self.worst_h_acc[s], 3) if s in self.worst_h_acc else None),
                                      "fix_type": st.fix_type, "h_acc_m": st.h_acc if math.isfinite(st.h_acc) else None,
                                      "h_acc_judged_from_fix": st.h_acc_assumed}
                             for s, st in sorted(self.link.states.items())},
                "holds": self.monitor.positioning_events,
                "corrections": self.corrections.stats.to_dict() if self.corrections is not None else None},
            "preflight": self.preflight_report.to_list() if self.preflight_report else [],
            "fence": self.fence.summary(),
            "overhead_failsafe": self.overhead.summary(),
            "links": self._link_summary(),
        }
