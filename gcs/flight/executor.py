"""Mission executor: preflight, take-off, the setpoint stream on the mission clock, t1–t4, abort.

Flight sequence (``phase``):

``idle`` → ``preflight`` → ``ready`` (or ``refused``) → ``takeoff`` (arm, NAV_TAKEOFF to
``execution.takeoff_altitude``, then GUIDED holding) → ``airborne`` → ``climb`` (the plan's
vertical climb to the start slots, t < 0) → ``mission`` (t ≥ 0, the mission clock) → ``complete``
→ ``returning``/``landing``/``holding`` → ``landed``.  An abort (safety monitor or operator)
goes ``aborting`` → ``landed``/``aborted``.

The stream: every tick (``execution.setpoint_rate_hz``, default 20 Hz) all UAVs get their
position + velocity setpoint from :meth:`Trajectories.sample_at` in the same tick, at the plan
time of the mission clock (:mod:`gcs.flight.mission_clock`: rate factor, gates before every
transition boundary, lag); the velocity feed-forward is scaled by the clock's rate factor.

Abort: the stream stops; every vehicle still in GUIDED (or silent) gets a hold setpoint at once
(no mode change, no ACK to wait for: the latency is one UDP send) where
:mod:`gcs.flight.abort_holds` says, then after ``abort_hold_s`` the mission's abort action (RTL
at the per-slot staggered RTL_ALT set in preflight, or LAND), watched by the return guard
(:mod:`gcs.flight.return_guard`); how each vehicle ended is :mod:`gcs.flight.endings`'.  A
vehicle that left GUIDED by itself (pilot, failsafe) is left to it.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from planning.fence import fence_for
from planning.headings import uav_headings
from planning.return_proof import ReturnProof

from ..link.fleet_core import FleetCore
from ..link.vehicle_core import VehicleCore
from ..link.vehicle_state import GUIDED, UNKNOWN_MODE
from ..plan.mission_plan import MissionPlan
from ..records.mission_log import MissionLog
from ..tasks import TaskScope
from . import flight_time
from .abort_holds import AbortHolds
from .camera import CameraRunner
from .endings import Endings
from .fence_watch import FenceWatch
from .flight_summary import flight_summary
from .mission_clock import MissionClock
from .overhead_failsafe import OverheadFailsafe
from .preflight import PreflightReport, run_preflight
from .return_flight import ReturnFlight
from .safety import SafetyLimits, SafetyMonitor, Violation, extrapolated, prediction_taus
from .setpoint_stream import SetpointStream, climb_start
from .telemetry_recorder import TelemetryRecorder

FLIGHT_RULES = {"link_lost", "mode", "separation", "predicted_separation", "comm_range", "battery", "geofence",
                "positioning"}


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
    """Flies one :class:`MissionPlan` with the vehicles of a :class:`FleetCore`."""

    def __init__(self, mp: MissionPlan, link: FleetCore, log: MissionLog, *, rate_hz: float | None = None):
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
        self.phase = "idle"
        self.mission_phase = "takeoff"
        self.paused = False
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
        self.listeners: list[Callable[[str], None]] = []  # called with the new phase
        self.mission_start_listeners: list[Callable[[], None]] = []
        self.tick_listeners: list[Callable[[float], None]] = []  # called with the clock after each tick's sends
        self.done = asyncio.Event()
        self._aborting = False
        self.gate_waits: list[dict] = []  # each time the clock stood at a transition boundary for the formation
        self._scope = TaskScope("executor")
        self._stream_task: asyncio.Task | None = None
        self.stream = SetpointStream(self.traj, uav_headings(self.traj, mp.capture, mp.mission.inspection.yaw_rate_deg_s),
                                     self.rate_hz, self.x.guid_timeout, prediction_taus(self.limits.prediction_horizon))
        self._end_task: asyncio.Task | None = None
        self.return_proof: ReturnProof = mp.return_proof  # replaced by preflight's (the vehicles' own speeds)
        self.site = self.mission.site()
        self.abort_holds = AbortHolds(self.traj, self.site, lambda: self.return_proof, self.limits, self.x,
                                      self.mission.constraints.max_accel, self.slot_of, link.states, log)
        self.endings = Endings()  # touchdowns, disarms, each vehicle's ending (gcs.flight.endings)
        link.statustext_listeners.append(lambda st, _sev, text: self.endings.touchdowns.statustext(st.sysid, text))
        self.fence = FenceWatch(link, fence_for(self.mission), self.x.fence.at_end, self.log.event,
                                lambda: (self.clock, self.mission_time))
        self.overhead = OverheadFailsafe(
            self.return_proof.brake_windows, self.x.fs_gcs_enable, self.log.event,
            lambda reason, sysids: self._scope.spawn(self.abort(reason, sysids, "overhead_failsafe"), "overhead-abort"))
        self.camera = CameraRunner(mp.capture, self.log.event, mp.mission)  # the planned pictures (gcs.flight.camera)
        self.home = ReturnFlight(link, self.limits, log, self.x, self.mission.constraints, holds=self.abort_holds,
                                 overhead=self.overhead, fence=self.fence, endings=self.endings,
                                 left_alone=self.left_alone, proof=lambda: self.return_proof, clock=lambda: self.clock,
                                 phase=lambda: self.phase, set_phase=self._set_phase, done=self.done, scope=self._scope)
        self.recorder = TelemetryRecorder(
            link, log, self.endings, self.stream, mission_time=lambda: self.mission_time,
            corrections=lambda: self.corrections, abort=self.abort,
            in_flight=lambda: not self._aborting and self.phase in ("takeoff", "airborne", "climb", "mission"))

    # ------------------------------------------------------------------ lifecycle
    async def __aenter__(self) -> "MissionExecutor":
        await self._scope.__aenter__()
        self._scope.spawn(self.monitor.run(), "safety-monitor")
        self._scope.spawn(self.recorder.run(), "telemetry-log")
        return self

    async def __aexit__(self, *exc) -> None:
        self.recorder.record(flight_time.now())  # a last row each: the state the flight ended in, not 0.1 s before
        await self.overhead.close()
        await self.camera.close()
        if self.log.dir is not None:
            await self.camera.write(self.log.dir)  # photos.csv, photos.geojson
        await self._scope.close()

    @property
    def clock(self) -> float:
        """The mission clock (plan s): :class:`gcs.flight.mission_clock.MissionClock`."""
        return self.mclock.clock

    def _set_phase(self, phase: str, **fields) -> None:
        if phase != self.phase:
            self.phase = phase
            self.log.event("phase", phase=phase, mission_t=self.mission_time, **fields)
            for cb in list(self.listeners):
                cb(phase)

    @property
    def mission_time(self) -> float | None:
        """Seconds since the mission clock started (wall time), None before."""
        return None if self.mission_t0 is None else flight_time.now() - self.mission_t0

    @property
    def airborne(self) -> bool:
        """Whether a vehicle may be in the air: the flight has begun and one is armed or flying
        (a silent vehicle counts by what it last said)."""
        if self.phase in ("idle", "preflight", "ready", "refused"):
            return False
        return any(st.armed or st.in_air for st in self.link.states.values())

    @property
    def controlled(self) -> list[VehicleCore]:
        return [self.link.vehicles[s] for s in sorted(self.link.vehicles) if s not in self.left_alone]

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
            self.outcome, self.abort_reason, self.abort_rule = "aborted", f"arming refused: {'; '.join(map(str, bad))}", "command"
            self.log.event("abort", reason=self.abort_reason, rule="command")
            self._set_phase("aborted")
            self.done.set()
            return
        await self.link.for_all("set_takeoff_altitude", lambda v: v.action.set_takeoff_altitude(alt), timeout=3.0)
        res = await self.link.for_all("takeoff", lambda v: v.action.takeoff(), timeout=5.0)
        bad = [r for r in res.values() if not r.ok]
        if bad:
            await self.abort("take-off refused: " + "; ".join(str(r) for r in bad), [r.sysid for r in bad], "command")
            return
        deadline = flight_time.now() + 10.0 + 3.0 * alt
        while flight_time.now() < deadline and not self._aborting:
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
        t_c0 = climb_start(self.traj, alt)
        self.mclock.clock = t_c0
        pos, _ = self.traj.sample_at(t_c0)
        res = await self.link.for_all("offboard_start", lambda v: v.enter_guided(pos[v.cfg.slot], self.stream.yaw_at(t_c0, v.cfg.slot)),
                                      timeout=5.0)
        bad = [r for r in res.values() if not r.ok]
        if bad:
            await self.abort("entering GUIDED failed: " + "; ".join(str(r) for r in bad), [r.sysid for r in bad], "command")
            return
        for v in self.link.vehicles.values():
            self.stream.sp[v.sysid] = (pos[v.cfg.slot], np.zeros(3))
        await asyncio.sleep(1.5)  # heartbeat (1 Hz) shows GUIDED before the mode rule is armed
        self.monitor.rules = set(FLIGHT_RULES)
        self._set_phase("airborne", clock=t_c0)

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

    async def _stream(self) -> None:
        stream, clock = self.stream, self.mclock
        t0 = flight_time.now()
        clock.begin(t0)
        stream.begin(t0)
        while (now := await stream.next_tick()) is not None:
            errs = stream.measure(now, self.controlled)
            held = self.paused or self.monitor.positioning_hold  # positioning lost: stand still, wait
            step = clock.tick(now, errs, held)
            if step.ended is not None:  # the clock passed a boundary it stood at: how long, and for whom
                self.gate_waits.append(rec := step.ended.to_dict({s: st.label for s, st in self.link.states.items()}))
                self.log.event("gate_wait", **rec)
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
                self.camera.on_clock(self.clock, self.controlled, clock.factor)
            # once per tick: an abort may change the controlled while we send
            await stream.send(self.controlled, self.clock, clock.factor, now, self.monitor.setpoints,
                              lambda sysid, error: self.log.event("setpoint_error", sysid=sysid, error=error))
            for cb in list(self.tick_listeners):  # after the tick's setpoints are all out
                cb(self.clock)
            if clock.done:
                self._end_task = asyncio.get_running_loop().create_task(self._complete(), name="complete")
                return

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
        self.stream.stop.set()
        self.monitor.rules = set()
        self.monitor.setpoints = {}
        self.monitor.recording = False
        if self.mission_t0 is not None and self.mission_elapsed is None:
            self.mission_elapsed = flight_time.now() - self.mission_t0

    async def _complete(self) -> None:
        self.stop_formation_control()
        self.outcome = "completed"
        self.log.event("complete", clock=self.clock, mission_t=self.mission_time)
        self._set_phase("complete")
        action = self.x.end_action
        if action == "hold":
            self._set_phase("holding")
            for v in self.controlled:
                self.endings.left_armed[v.sysid] = (f"holding in {v.state.mode} at {v.state.rel_alt:.1f} m (end_action hold): "
                                            "still armed and in the air")
            self.log.event("left_armed", vehicles={str(k): w for k, w in self.endings.left_armed.items()})
            self.done.set()
            return
        await self.home.run(self.controlled, action)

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
        t_detect = sample_time if sample_time is not None else flight_time.now()
        self.stop_formation_control()
        self.camera.stop(f"abort ({rule})")
        self.outcome, self.abort_reason, self.abort_rule = "aborted", reason, rule
        self.abort_vehicles = list(sysids or [])
        now = flight_time.now()
        targets: list[VehicleCore] = []
        for v in self.controlled:
            st = v.state
            silent = st.link_age(now) > self.limits.link_timeout
            if st.mode in (GUIDED, UNKNOWN_MODE) or silent or self.phase == "takeoff":
                targets.append(v)
            elif st.armed:
                self.left_alone[v.sysid] = st.mode
        results = await self.home.send_holds(targets, self._hold_targets(targets, rule, sysids or [], now))
        t_sent = flight_time.now()
        self.abort_latency_ms = (t_sent - t_detect) * 1000.0
        self.log.event("abort", reason=reason, rule=rule, sysids=self.abort_vehicles, clock=round(self.clock, 2),
                       latency_ms=round(self.abort_latency_ms, 1), held=[r.sysid for r in results if r.ok],
                       left_alone={str(k): m for k, m in self.left_alone.items()},
                       holds={str(s): [round(float(c), 2) for c in q] for s, q in self.abort_holds.holds.items()},
                       routed=sorted(self.abort_holds.routes))
        self._set_phase("aborting", reason=reason)
        self.home.start_guard(self.x.abort_action)  # separation is watched through the hold and the return
        if self.x.abort_hold_s > 0:
            await asyncio.sleep(self.x.abort_hold_s)
        await self.home.run(targets, self.x.abort_action)

    def _hold_targets(self, targets: list[VehicleCore], rule: str, sysids: list[int], now: float,
                      route_far: bool = True) -> dict[int, np.ndarray]:
        """Where each vehicle holds (:meth:`gcs.flight.abort_holds.AbortHolds.plan`), from what the
        stream says now; returns what to send now (a hold, or the first waypoint of its way out)."""
        stream = self.stream.now_for_abort(self.mclock, self.monitor.max_tracking_error)
        return self.abort_holds.plan(targets, rule, sysids, now, stream=stream, route_far=route_far)

    async def hand_over_to_failsafe(self, reason: str) -> None:
        """The GCS is going away with vehicles in the air: the formation brakes together along the
        plan and holds there, and each vehicle's own GCS failsafe then takes it home at its proven
        height and time (RTL_ALT and FS_GCS_TIMEOUT as the return proof set them)."""
        now = flight_time.now()
        streaming = self.phase in ("climb", "mission")
        self.stop_formation_control()
        vehicles = [v for v in self.controlled if v.state.armed and v.state.mode == GUIDED]
        if streaming:
            # the GCS will not be there to step a way out: a hold moved on along the plan is sent whole
            holds = self._hold_targets(vehicles, "operator", [], now, route_far=False)
        else:
            holds = {v.sysid: extrapolated(v.state, now) for v in vehicles if v.state.enu is not None}
        await self.home.send_holds(vehicles, holds)
        if self.overhead.active:  # those holding out from under the overheads: their own RTL may take them home
            await self.overhead.restore([v for v in vehicles if not self.abort_holds.climb_blocked(v.sysid, holds.get(v.sysid))],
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
        now = flight_time.now()
        self.stop_formation_control()
        if self.outcome is None:
            self.outcome, self.abort_rule = "aborted", "operator"
            self.abort_reason = f"operator: {'return to launch' if action == 'rtl' else 'land'}"
        self.log.event("operator", action=action)
        vehicles = self.controlled
        if was_streaming:  # the formation brakes together along the plan before it goes home
            await self.home.send_holds(vehicles, self._hold_targets(vehicles, "operator", [], now))
            self.home.start_guard(action)
            await asyncio.sleep(self.x.abort_hold_s)
        await self.home.run(vehicles, action)

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict:
        """The flight so far, as ``summary.json`` holds it (:func:`gcs.flight.flight_summary.flight_summary`)."""
        return flight_summary(self)
