"""What the field UI shows, as plain data: built from the live flight, or frozen for snapshots.

:func:`build_view` reads the fleet link, executor and plan (no side effects);
:func:`plan_view` gives the state of an idealised flight at plan time ``t`` (every UAV on its
plan), used for snapshot tests and the README screenshot.  Units: metres, seconds, percent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


from ..flight.executor import TransitionRecord
from ..plan.mission_plan import MissionPlan


@dataclass
class VehicleRow:
    sysid: int
    name: str
    link_age: float = math.inf
    mode: str = "-"
    armed: bool | None = None
    gps_fix: str = "-"
    satellites: int = 0
    h_acc: float = math.nan       # m, reported 1-sigma horizontal accuracy
    rtk_age: float = math.nan     # s since the last RTK corrections frame (NaN: no corrections feed)
    battery_pct: float = math.nan
    altitude: float = math.nan
    ground_speed: float = math.nan
    tracking_error: float = math.nan
    enu: tuple[float, float, float] | None = None
    wire: str = ""                # its own link: MAVLink version heard, own system id, signed or not
    rtt_ms: float = math.nan      # the link's latest round trip (TIMESYNC), ms
    lost_pct: float = math.nan    # packets lost from the vehicle (sequence gaps), %


@dataclass
class CheckRow:
    who: str  # vehicle label, or "" for fleet-wide items
    name: str
    ok: bool
    reason: str = ""


@dataclass
class ViewModel:
    mission: str
    connection: str = "not connected"
    phase: str = "idle"
    mission_phase: str = "-"
    clock: float = math.nan
    plan_start: float = 0.0
    plan_end: float = 0.0
    mission_elapsed: float | None = None
    paused: bool = False
    rate_factor: float = 0.0
    transitions: list[TransitionRecord] = field(default_factory=list)
    vehicles: list[VehicleRow] = field(default_factory=list)
    min_separation: float = math.nan
    separation_floor: float = 1.0      # 2 r_Q
    separation_abort: float = 1.2      # 2 r_Q + abort margin
    max_pair_distance: float = math.nan
    d_com: float = 30.0
    preflight: list[CheckRow] = field(default_factory=list)
    abort_reason: str | None = None
    outcome: str | None = None
    left_armed: list[str] = field(default_factory=list)  # "vehicle: why" for each vehicle the run left armed
    planning: bool = False
    plan_progress: float = 0.0
    plan_status: str = ""
    positioning_need: str = ""        # what the plan needs of every vehicle's positioning
    corrections: str = ""             # the RTK feed: source, age, rate, message types, station ("" if none)
    positioning_hold: bool = False    # the formation holds while positioning recovers
    plan_digest: str = ""             # the plan's digest and where it came from
    rehearsed: str = ""               # whether a rehearsal of that digest was found
    pictures: list[str] = field(default_factory=list)  # per inspected surface: taken / planned, coverage so far


def _base(mp: MissionPlan | None, name: str) -> ViewModel:
    vm = ViewModel(mission=name)
    if mp is None:
        return vm
    c, x = mp.mission.constraints, mp.mission.execution
    tr = mp.trajectories
    vm.plan_start, vm.plan_end = float(tr.t[0]), float(tr.t[-1])
    vm.separation_floor = 2 * c.r_q
    vm.separation_abort = 2 * c.r_q + x.separation_abort_margin
    vm.d_com = c.d_com
    vm.transitions = [TransitionRecord(t.shape.kind, "-".join(t.labels), t.times) for t in tr.transitions]
    vm.plan_status = ("feasible" if mp.feasible else "INFEASIBLE") + f", {tr.duration_s:.0f} s"
    if mp.provenance is not None:
        vm.plan_digest = f"{mp.provenance.short} ({mp.provenance.source})"
    return vm


def picture_lines(camera) -> list[str]:
    """A line per inspected surface: its pictures confirmed and taken of those planned, and the
    coverage the confirmed ones reach so far against the plan's (gcs.flight.camera.CameraRunner)."""
    if camera is None or not camera.active or not camera.photos:
        return []
    out = []
    for surface, n in camera.per_surface().items():
        cover = (f", {n['coverage_achieved']:.0%} covered so far (planned {n['coverage_planned']:.0%})"
                 if n.get("coverage_achieved") is not None else "")
        out.append(f"pictures of surface {surface}: {n['confirmed']} confirmed, {n['triggered']} taken of "
                   f"{n['planned']} planned{cover}" + (" (camera stopped)" if camera.stopped else ""))
    return out


def _pair_figures(positions: list[np.ndarray]) -> tuple[float, float]:
    if len(positions) < 2:
        return math.nan, math.nan
    d = [float(np.linalg.norm(a - b)) for i, a in enumerate(positions) for b in positions[i + 1:]]
    return min(d), max(d)


def build_view(name: str, mp: MissionPlan | None, link=None, executor=None, *, connection: str = "not connected",
               planning: bool = False, plan_progress: float = 0.0, rehearsed: str = "") -> ViewModel:
    """The live view: plan, fleet link states and executor, read at one instant."""
    vm = _base(mp, name)
    vm.connection, vm.planning, vm.plan_progress = connection, planning, plan_progress
    vm.rehearsed = rehearsed
    import time
    now = time.monotonic()
    feed = getattr(executor, "corrections", None)
    if link is not None:
        errs = executor.stream.tracking_errors if executor is not None else {}
        rtk_age = feed.stats.age(now) if feed is not None else math.nan
        health = link.link_health()
        configured = {v.sysid: v for v in link.config.vehicles}
        for st in link.by_slot():
            cfg = configured.get(st.sysid)
            h = health.get(st.name, {})
            wire = ""
            if cfg is not None:
                heard = h.get("mavlink_heard")
                wire = f"v{heard or cfg.mavlink_version}#{cfg.wire_sysid}" + (
                    " sig" if h.get("signing") == "signed both ways" else " UNSIG" if h.get("signing") else "")
            vm.vehicles.append(VehicleRow(
                wire=wire, rtt_ms=h.get("rtt_ms") if h.get("rtt_ms") is not None else math.nan,
                lost_pct=h.get("lost_in_pct") if h.get("lost_in_pct") is not None else math.nan,
                sysid=st.sysid, name=st.name, link_age=st.link_age(now), mode=st.mode, armed=st.armed,
                gps_fix=st.gps_fix, satellites=st.satellites, h_acc=st.h_acc, rtk_age=rtk_age,
                battery_pct=st.battery_pct, altitude=st.rel_alt, ground_speed=st.ground_speed, tracking_error=errs.get(st.sysid, math.nan),
                enu=None if st.enu is None else tuple(float(v) for v in st.enu)))
        pos = [np.array(v.enu) for v in vm.vehicles if v.enu is not None and v.link_age < 1.5]
        vm.min_separation, vm.max_pair_distance = _pair_figures(pos)
    if executor is not None:
        vm.phase, vm.mission_phase = executor.phase, executor.mission_phase
        vm.clock, vm.mission_elapsed = executor.clock, executor.mission_time
        vm.paused, vm.rate_factor = executor.paused, executor.mclock.factor
        vm.transitions = [TransitionRecord(r.shape, r.gap, dict(r.planned), dict(r.actual)) for r in executor.transitions]
        vm.pictures = picture_lines(executor.camera)
        if executor.preflight_report is not None:
            vm.preflight = [CheckRow(i.vehicle, i.name, i.ok, i.reason) for i in executor.preflight_report.items]
        vm.abort_reason, vm.outcome = executor.abort_reason, executor.outcome
        for s, why in executor.endings.armed_at_end.items():
            st = link.states.get(s) if link is not None else None
            now_ = "; now DISARMED" if st is not None and st.armed is False else ""
            vm.left_armed.append(f"{st.label if st is not None else s}: {why}{now_}")
        vm.positioning_need = executor.positioning_need.describe()
        vm.positioning_hold = executor.monitor.positioning_hold
        if feed is not None:
            st = feed.stats
            types = ",".join(str(k) for k in sorted(st.msg_types))
            age = st.age(now)
            vm.corrections = (f"RTK {feed.source.text}: {'no frame yet' if age == math.inf else f'{age:.1f} s old'}, "
                              f"{st.rate(now) / 1024:.1f} kB/s, base {st.station_id}, [{types}], {st.frames_bad} bad"
                              + ("" if st.connected else f", DOWN: {st.last_error}"))
    return vm


def plan_view(name: str, mp: MissionPlan, t: float | None, *, abort_reason: str | None = None,
              phase: str | None = None) -> ViewModel:
    """An idealised flight at plan time ``t`` (None: on the ground, before connecting)."""
    vm = _base(mp, name)
    if t is None:
        return vm
    tr = mp.trajectories
    pos, vel = tr.sample_at(t)
    vm.connection = "simulated fleet (3 vehicles)"
    vm.clock, vm.mission_elapsed = t, max(t, 0.0)
    i = int(np.clip(np.searchsorted(tr.t, t), 0, tr.t.size - 1))
    vm.mission_phase = tr.phase_name(i)
    vm.phase = phase or ("mission" if t >= 0 else "climb")
    vm.rate_factor = 1.0
    for n in range(tr.n_uavs):
        vm.vehicles.append(VehicleRow(sysid=n + 1, name=f"sim-{n + 1}", link_age=0.1, mode="GUIDED", armed=True,
                                      gps_fix="RTK_FIXED", satellites=18, h_acc=0.03, rtk_age=0.4,
                                      battery_pct=92.0 - n, altitude=float(pos[n, 2]),
                                      ground_speed=float(np.hypot(*vel[n, :2])), tracking_error=0.2 + 0.05 * n,
                                      wire=f"v2#{n + 1} sig", rtt_ms=9.0 + n, lost_pct=0.0,
                                      enu=tuple(float(v) for v in pos[n])))
    vm.min_separation, vm.max_pair_distance = _pair_figures([pos[n] for n in range(tr.n_uavs)])
    for row in vm.transitions:
        row.actual = {k: v + 0.1 for k, v in row.planned.items() if v <= t}
    vm.preflight = [CheckRow(f"sim-{n + 1} (sysid {n + 1})", item, True, "") for n in range(tr.n_uavs)
                    for item in ("connected", "GPS 3-D fix", "EKF / health", "battery", "at its start slot")]
    vm.preflight.insert(0, CheckRow("", "plan feasible", True))
    if abort_reason:
        vm.abort_reason, vm.outcome, vm.phase, vm.rate_factor = abort_reason, "aborted", phase or "aborting", 0.0
        for row in vm.vehicles:
            row.mode, row.ground_speed, row.tracking_error = "RTL", 0.4, math.nan
        vm.vehicles[1].link_age = 2.3  # the vehicle whose link was lost
    return vm
