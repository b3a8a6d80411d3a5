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
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from planning.fence import fence_for
from planning.headings import uav_headings
from planning.return_proof import LOST_MARGIN_S, ReturnProof, climb_clearance

from ..link.fleet_link import FleetLink, VehicleLink
from ..link.vehicle_state import GUIDED, RETURN_MODES, UNKNOWN_MODE, CommandResult
from ..plan.mission_plan import MissionPlan
from ..records.mission_log import MissionLog
from ..tasks import TaskScope
from .abort_holds import AbortHolds, StreamNow
from .camera import CameraRunner
from .endings import Endings
from .fence_watch import FenceWatch
from .mission_clock import GateWait, MissionClock
from .overhead_failsafe import OverheadFailsafe
from .preflight import PreflightReport, run_preflight
from .return_guard import ReturnGuard, down_command
from .safety import SafetyLimits, SafetyMonitor, Setpoint, Violation, extrapolated, prediction_taus
from .touchdown import Touchdown

FLIGHT_RULES = {"link_lost", "mode", "separation", "predicted_separation", "comm_range", "battery", "geofence",
                "positioning"}
YAW_LEAD_S = 0.25  # s: headings are sent this far ahead; ArduCopter 4.7 SITL's heading lagged its target
                   # by 0.24-0.28 s while photographing (sitl.flight_control.YAW_LAG_S models the same)
HOLD_REACHED_M = 0.3  # m: a hold moved out from under an overhead counts as reached this close (horizontally)
ROUTE_REACHED_M = 1.0   # m: a waypoint of the way out counts as passed this close (horizontally)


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
        self._guard_task: asyncio.Task | None = None
        self._hold_sent: dict[int, np.ndarray] = {}  # sysid -> the last hold, route or climb setpoint sent (ENU m)
        self.staying: set[int] = set()  # held where they are, for the pilot (under a hovering lost vehicle, or an overhead)
        self.guard = ReturnGuard(link, self.limits, log, max_accel=self.mission.constraints.max_accel,
                                 send_hold=self._send_guard_hold, hold_sent=self._hold_sent, left_alone=self.left_alone,
                                 pair_limit=lambda: self.return_proof.pair_limit_m,
                                 holding=lambda: self.phase == "aborting")
        self.site = self.mission.site()
        self.abort_holds = AbortHolds(self.traj, self.site, lambda: self.return_proof, self.limits, self.x,
                                      self.mission.constraints.max_accel, self.slot_of, link.states, log)
        self.runaways: set[int] = set()  # vehicles that did not follow their return-climb setpoints
        self.endings = Endings()  # touchdowns, disarms, each vehicle's ending (gcs.flight.endings)
        self._side_tasks: set[asyncio.Task] = set()
        link.statustext_listeners.append(lambda st, _sev, text: self.endings.touchdowns.statustext(st.sysid, text))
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
        return self.endings.armed_at_end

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
        rec = {"gate_s": round(w.gate, 3), "waited_s": round(w.waited_s, 2),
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
                self.endings.left_armed[v.sysid] = (f"holding in {v.state.mode} at {v.state.rel_alt:.1f} m (end_action hold): "
                                            "still armed and in the air")
            self.log.event("left_armed", vehicles={str(k): w for k, w in self.endings.left_armed.items()})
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
                       holds={str(s): [round(float(c), 2) for c in q] for s, q in self.abort_holds.holds.items()},
                       routed=sorted(self.abort_holds.routes))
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

    def _hold_targets(self, targets: list[VehicleLink], rule: str, sysids: list[int], now: float,
                      route_far: bool = True) -> dict[int, np.ndarray]:
        """Where each vehicle holds (:meth:`gcs.flight.abort_holds.AbortHolds.plan`), from what the
        stream says now; returns what to send now (a hold, or the first waypoint of its way out)."""
        stream = StreamNow(self._stream_task is not None and self.mclock.ticked, self.clock, self.mclock.clock_at,
                           self.tracking_errors, self._sp, self.monitor.max_tracking_error)
        return self.abort_holds.plan(targets, rule, sysids, now, stream=stream, route_far=route_far)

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
        if self.abort_holds.far:
            await self._reach_holds(vehicles)
            now = time.monotonic()
        climbers: dict[int, np.ndarray] = {}
        for v in vehicles:
            st = v.state
            if st.link_age(now) > self.limits.link_timeout or st.mode != GUIDED or v.frame is None:
                continue
            p = self.abort_holds.holds.get(v.sysid)
            p = np.array(p if p is not None else (extrapolated(st, now) if st.enu is not None else st.enu), dtype=float)
            if p is not None and np.all(np.isfinite(p)) and p[2] < heights[v.sysid] - 0.3:
                if self.abort_holds.climb_blocked(v.sysid, p):  # its hold is below an overhead: it stays, for the pilot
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
        for s, heard in self.abort_holds.lost_at.items():
            slot = self.slot_of[s]
            start = heard + proof.fs_gcs_timeouts[slot]
            p_lost = self.abort_holds.holds.get(s, np.zeros(3))
            if self.overhead.brakes(s):  # it will brake and hover where it stopped (FS_GCS_ENABLE 7)
                for c in list(climbers):  # never climb into it; nobody waits for it
                    p = self.abort_holds.holds.get(c)
                    if p is not None and np.linalg.norm(p[:2] - p_lost[:2]) < clear and p[2] < p_lost[2]:
                        del climbers[c]
                        self.staying.add(c)
                        self.left_alone[c] = f"GUIDED, holding under {self.link.states[s].label} (lost, hovering)"
                continue
            climbed = start + max(0.0, proof.heights[slot] - p_lost[2]) / proof.params.climb
            lost[s] = (start, climbed)
            for c in climbers:  # never climb into a lost vehicle above: wait until it has climbed and gone
                p = self.abort_holds.holds.get(c)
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
                todo = [v for v in vehicles if v.sysid in climbers and v.sysid not in self.guard.paused
                        and v.sysid not in up and t >= climb_after[v.sysid]]
                # a climb goes on only while the vehicle's own column, from where it is, clears the
                # overheads; blown toward one, it stops climbing and is pulled back over its hold
                blocked = [v for v in todo if self.abort_holds.climb_blocked(v.sysid, v.state.enu)]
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
            if v.sysid in climbers and v.state.mode == GUIDED and self.abort_holds.climb_blocked(v.sysid, v.state.enu):
                self._stay_under_overhead(v, v.state.enu, "its climb never cleared the overhead")
        self.log.event("return_start", waited_s=round(time.monotonic() - now, 1),
                       heights={str(s): round(self.link.states[s].rel_alt, 1) for s in heights})

    def _stay_under_overhead(self, v: VehicleLink, p: np.ndarray, why: str) -> None:
        """The vehicle holds in GUIDED where it is, for the pilot, and gets no RTL: its straight
        climb from p (ENU m) would come within :meth:`climb_gate_m` of an overhead solid."""
        clear, over = min(((float(climb_clearance([s], p, self.return_proof.heights[v.cfg.slot])), s)
                           for s in self.abort_holds.overheads), key=lambda c: c[0])
        self.staying.add(v.sysid)
        if self.overhead.active:  # a lost GCS now must leave it braking and hovering, not climbing on its RTL
            self.overhead.brake_soon([v], self.clock, "held below an overhead")
        self.left_alone[v.sysid] = (f"GUIDED, holding below {over.label!r} at {p[2]:.1f} m for the pilot "
                                    f"(its climb would pass {clear:.2f} m from it)")
        self.log.event("climb_blocked", sysid=v.sysid, vehicle=v.state.label, overhead=over.label,
                       at=[round(float(c), 2) for c in p], clearance_m=round(clear, 2),
                       gate_m=round(self.abort_holds.climb_gate_m(), 2),
                       reason=f"{v.state.label}: {why} ({over.label!r}: its climb to "
                              f"{self.return_proof.heights[v.cfg.slot]:.0f} m would pass {clear:.2f} m from it, "
                              f"limit {self.abort_holds.climb_gate_m():.2f} m); it holds in GUIDED for the pilot, no RTL")

    async def _reach_holds(self, vehicles: list[VehicleLink]) -> None:
        """Wait until every linked GUIDED vehicle is within HOLD_REACHED_M (horizontally) of its hold,
        which the abort moved on along the plan to where no climb meets an overhead; at most the
        time the plan takes there at half the ground speed, plus 10 s."""
        far = {v.sysid: self.abort_holds.holds[v.sysid] for v in vehicles if v.sysid in self.abort_holds.holds}

        def away(s: int) -> float:  # horizontal distance to its hold (m); 0 without a position
            enu = self.link.states[s].enu
            return 0.0 if enu is None else float(np.linalg.norm(enu[:2] - far[s][:2]))

        start = time.monotonic()
        dist = {s: away(s) for s in far}
        length = {s: sum(float(np.linalg.norm(b[:2] - a[:2])) for a, b in zip(r[:-1], r[1:])) + dist[s]
                  for s, r in self.abort_holds.routes.items() if s in far}
        deadline = start + 2.0 * max([*dist.values(), *length.values(), 0.0]) / self.mission.constraints.ground_speed \
            + 10.0
        by_id = {v.sysid: v for v in vehicles}
        step = 0  # the formation's common waypoint on its way out from under an overhead
        while time.monotonic() < deadline:
            now = time.monotonic()
            live = [s for s in self.abort_holds.routes if s in by_id and self.link.states[s].mode == GUIDED
                    and self.link.states[s].link_age(now) <= self.limits.link_timeout
                    and self.link.states[s].enu is not None]
            last = min((len(self.abort_holds.routes[s]) for s in live), default=1) - 1
            if live and step < last and all(
                    float(np.linalg.norm(self.link.states[s].enu[:2] - self.abort_holds.routes[s][step][:2])) <= ROUTE_REACHED_M
                    for s in live):  # every one has passed this waypoint: all on to the next, together
                step += 1
                await self._send_holds([by_id[s] for s in live], {s: self.abort_holds.routes[s][step] for s in live},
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
            self._guard_task = self._scope.spawn(self.guard.run(action), "return-guard")

    async def _send_guard_hold(self, v: VehicleLink, point: np.ndarray) -> CommandResult:
        return (await self._send_holds([v], {v.sysid: point}, "guard_hold"))[0]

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
        send = down_command(action)
        ids = [v.sysid for v in vehicles if v.sysid not in self.staying]
        await self.link.for_all(action, send, sysids=[s for s in ids if s not in self.guard.paused],
                                timeout=3.0)
        deadline = time.monotonic() + self.x.landed_timeout
        last_try = time.monotonic()
        while time.monotonic() < deadline:
            await self._disarm_the_landed(ids)
            pending = self.endings.still_armed(self.link.states, ids)
            if not pending:
                break
            if time.monotonic() - last_try > 3.0:
                last_try = time.monotonic()
                retry = [s for s in pending if self.link.states[s].mode not in (want, *RETURN_MODES.values())
                         and self.link.states[s].link_age() < self.limits.link_timeout and s not in self.guard.paused]
                if retry:
                    await self.link.for_all(action, send, sysids=retry, timeout=3.0)
            await asyncio.sleep(0.25)
        end = self.endings
        end.judge(self.link.states, ids, self.left_alone, self.fence.describe)
        await self.fence.finish(ids)
        self.log.event("down", vehicles={str(k): v for k, v in end.results.items()})
        if end.left_armed or end.left_armed_with_pilot:
            self.log.event("left_armed", vehicles={str(k): w for k, w in end.left_armed.items()},
                           with_pilot={str(k): w for k, w in end.left_armed_with_pilot.items()})
        self._set_phase("landed" if all(self.link.states[s].armed is False for s in ids) else "aborted")
        self.done.set()

    async def _disarm_the_landed(self, ids: list[int]) -> None:
        """Disarm (never forced) each vehicle landed, still and armed for DisarmWatch's settle
        time; record what it answered."""
        due = self.endings.disarms_due(self.link.states, ids, time.monotonic())
        if not due:
            return
        res = await self.link.for_all("disarm", lambda v: v.action.disarm(), sysids=due, timeout=3.0)
        for s, r in res.items():
            attempt = self.endings.disarm_answered(s, time.monotonic(), r.ok, r.error)
            self.log.event("disarm", sysid=s, vehicle=self.link.states[s].label, ok=r.ok, error=r.error,
                           attempt=attempt)

    # ------------------------------------------------------------------ logs and summary
    def _watch_touchdown(self, st, now: float, mt: float | None) -> None:
        """Judge a touchdown (landing or crash); a crash in flight aborts the mission."""
        td = self.endings.touchdown(st, now, mt)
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
        return self.endings.crashes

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
            "return_min_separation_m": (self.guard.min_separation if math.isfinite(self.guard.min_separation)
                                        else None),
            "return_guard_actions": self.guard.actions,
            "return_proof": self.return_proof.to_dict(),
            "vehicles": {str(s): r for s, r in self.endings.results.items()},
            "left_armed": {str(s): r for s, r in self.endings.left_armed.items()},
            "left_armed_with_pilot": {str(s): r for s, r in self.endings.left_armed_with_pilot.items()},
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
