"""Safety monitor: the flight rules checked on every telemetry update, in its own task.

:func:`evaluate` is a pure function of the latest vehicle states (mission ENU metres, m/s,
heights above home) and the executor's current setpoints; :class:`SafetyMonitor` runs it each
time the fleet link reports a position or flight-mode sample (and at least every 50 ms, so a
silent link is noticed too) and hands the first violation to the executor's abort.

Rules (limits from the mission, :class:`SafetyLimits`):

* ``separation``   – two UAVs closer than 2 r_Q + ``execution.separation_abort_margin``;
* ``predicted_separation`` – the same, within ``execution.prediction_horizon`` seconds: each UAV's
  planned setpoint ahead plus its present tracking error and error rate;
* ``comm_range``   – two UAVs farther apart than d_com;
* ``link_lost``    – no telemetry for ``execution.link_timeout`` seconds;
* ``mode``         – a vehicle left GUIDED (a pilot or the vehicle's own failsafe took over);
* ``tracking``     – a UAV farther than ``execution.tracking_abort`` from its setpoint;
* ``altitude``     – outside [z_min, z_max] widened by ``execution.altitude_tolerance``;
* ``battery``      – below ``execution.battery_critical_pct``;
* ``geofence``     – outside the workspace rectangle by more than ``execution.geofence_margin``;
* ``positioning``  – a vehicle's fix below what the plan needs, its reported h_acc above the
  plan's limit, its EKF position test ratio above ``positioning.max_ekf_variance``, no GPS report
  for ``link_timeout``, or (when the plan needs RTK) corrections older than
  ``positioning.max_corrections_age``.  The monitor first *holds* the formation (the executor's
  clock stops) for ``positioning.hold_s``; if the positioning has not recovered by then, it aborts.

The separation rules use the vehicles' reported accuracy: a pair must keep 2 r_Q + margin plus
k sigma of their relative position uncertainty (:mod:`planning.positioning`), so that what noise
can hide is kept, while a real approach still trips the rule.
"""

from __future__ import annotations

import asyncio
import functools
import itertools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Awaitable, Callable

import numpy as np

from planning.mission import Mission
from planning.positioning import PositioningNeed, fix_label, separation_limit

from ..link.vehicle_state import GUIDED, UNKNOWN_MODE, VehicleState
from ..tasks import with_timeout
from . import flight_time

if TYPE_CHECKING:  # the link itself (and MAVSDK) only where a flight opens one
    from ..link.fleet_core import FleetCore

ALL_RULES = ("separation", "predicted_separation", "comm_range", "link_lost", "mode", "tracking", "altitude",
             "battery", "geofence", "positioning")


@dataclass(frozen=True)
class SafetyLimits:
    """Abort thresholds, metres / seconds / percent."""

    min_separation: float
    d_com: float
    link_timeout: float
    prediction_horizon: float
    tracking_abort: float
    z_low: float
    z_high: float
    fence: tuple[float, float, float, float]  # east_min, east_max, north_min, north_max
    battery_critical: float
    sigma: float = 3.0               # k of the k-sigma position uncertainty kept in separations
    need_fix: int = 0                # least GPS_RAW_INT fix type (0: no positioning rule)
    need_h_acc: float = math.inf     # largest reported h_acc (m)
    max_ekf_variance: float = 0.8
    max_corrections_age: float = math.inf  # s; finite when the plan needs RTK corrections
    positioning_hold_s: float = 5.0

    @classmethod
    def from_mission(cls, m: Mission, need: PositioningNeed | None = None) -> "SafetyLimits":
        c, x = m.constraints, m.execution
        e0, e1, n0, n1 = m.workspace.bounds_enu()
        g = x.geofence_margin
        p = x.positioning
        pos = {}
        if need is not None:
            pos = dict(need_fix=need.fix_level if need.flyable else 6, need_h_acc=max(need.max_h_acc, 0.0),
                       max_corrections_age=p.max_corrections_age if need.fix_level >= 5 else math.inf)
        return cls(min_separation=2 * c.r_q + x.separation_abort_margin, d_com=c.d_com, link_timeout=x.link_timeout,
                   prediction_horizon=x.prediction_horizon, tracking_abort=x.tracking_abort,
                   z_low=c.z_min - x.altitude_tolerance, z_high=c.z_max + x.altitude_tolerance,
                   fence=(e0 - g, e1 + g, n0 - g, n1 + g), battery_critical=x.battery_critical_pct,
                   sigma=p.sigma, max_ekf_variance=p.max_ekf_variance, positioning_hold_s=p.hold_s, **pos)

    def pair_limit(self, a: VehicleState, b: VehicleState) -> float:
        """The separation this pair must keep as measured, with their reported accuracy (m)."""
        return separation_limit(self.min_separation, a.h_acc, b.h_acc, self.sigma)


@dataclass
class Violation:
    """One broken rule: which vehicles, the measured value against the limit, and when."""

    rule: str
    sysids: tuple[int, ...]
    message: str
    value: float
    limit: float
    sample_time: float  # monotonic time of the telemetry that showed it (or when a timeout ran out)
    detected: float = field(default_factory=flight_time.now)

    def to_dict(self) -> dict:
        return {"rule": self.rule, "sysids": list(self.sysids), "message": self.message,
                "value": round(self.value, 3), "limit": round(self.limit, 3)}


@dataclass
class Setpoint:
    """The executor's current target for one UAV and its planned positions ahead (mission ENU)."""

    pos: np.ndarray
    vel: np.ndarray
    ahead: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (tau s, planned position)

    def __post_init__(self) -> None:
        # the same as Python floats: the monitor computes with them on every telemetry update,
        # where numpy's per-call cost on 3-vectors would be most of its time
        self.pos_xyz: list[float] = np.asarray(self.pos, dtype=float).tolist()
        self.vel_xyz: list[float] = np.asarray(self.vel, dtype=float).tolist()
        self.ahead_xyz: list[list[float]] = [np.asarray(a, dtype=float).tolist() for _, a in self.ahead]


@functools.lru_cache(maxsize=8)
def prediction_taus(horizon: float) -> np.ndarray:
    """The look-ahead times (s) of the separation prediction; the executor plans setpoints at the
    same.  One read-only array per horizon (the monitor asks on every evaluation)."""
    taus = np.linspace(horizon / 4, horizon, 4)
    taus.flags.writeable = False
    return taus


def extrapolated(s: VehicleState, now: float) -> np.ndarray | None:
    """Position (ENU) advanced from its sample time to ``now`` with the measured velocity."""
    if s.enu is None:
        return None
    if s.vel_enu is None:
        return s.enu
    return s.enu + s.vel_enu * min(max(now - s.last_position, 0.0), 0.5)


def positioning_problem(s: VehicleState, limits: SafetyLimits, now: float,
                        corrections_age: float | None = None) -> str | None:
    """Why this vehicle's positioning is not what the plan needs (None when it is)."""
    if limits.need_fix <= 0:
        return None
    if now - s.last_gps > limits.link_timeout:
        return f"{s.label}: no GPS report for {now - s.last_gps:.1f} s"
    if s.fix_type < limits.need_fix:
        return (f"{s.label}: GPS fix {fix_label(s.fix_type)}, the plan needs {fix_label(limits.need_fix)} "
                f"(h_acc {s.h_acc:.2f} m)")
    if not s.h_acc <= limits.need_h_acc:
        return f"{s.label}: reported h_acc {s.h_acc:.2f} m, the plan needs <= {limits.need_h_acc:.2f} m"
    if s.ekf_pos_var > limits.max_ekf_variance:
        return f"{s.label}: EKF position test ratio {s.ekf_pos_var:.2f} above {limits.max_ekf_variance:.2f}"
    if corrections_age is not None and corrections_age > limits.max_corrections_age:
        age = "none received" if not math.isfinite(corrections_age) else f"last {corrections_age:.1f} s ago"
        return f"RTK corrections stale ({age}; limit {limits.max_corrections_age:.0f} s)"
    return None


def evaluate(states: list[VehicleState], limits: SafetyLimits, rules: set[str], now: float,
             setpoints: dict[int, Setpoint] | None = None,
             corrections_age: float | None = None) -> tuple[list[Violation], dict[str, float]]:
    """Check ``rules`` over the vehicles' latest states (``corrections_age``: seconds since the
    last RTK frame, None when the fleet flies without a corrections feed).

    Returns the violations and the measured figures (``min_separation``, ``max_pair_distance``,
    ``max_tracking_error`` in metres; NaN when not measurable)."""
    out: list[Violation] = []
    setpoints = setpoints or {}
    pos = {s.sysid: extrapolated(s, now) for s in states}
    figures = {"min_separation": math.nan, "max_pair_distance": math.nan, "max_tracking_error": math.nan}

    for s in states:
        if "link_lost" in rules and s.link_age(now) > limits.link_timeout:
            age = s.link_age(now)
            out.append(Violation("link_lost", (s.sysid,), f"{s.label}: no telemetry for "
                                 f"{age:.1f} s (limit {limits.link_timeout:.1f} s): link lost",
                                 age, limits.link_timeout, s.last_heard + limits.link_timeout))
        if "mode" in rules and s.mode not in (GUIDED, UNKNOWN_MODE):
            out.append(Violation("mode", (s.sysid,), f"{s.label}: left GUIDED, now {s.mode} "
                                 "(a pilot or the vehicle's failsafe took over)", 0.0, 0.0, now))
        if "battery" in rules and s.battery_pct < limits.battery_critical:
            out.append(Violation("battery", (s.sysid,), f"{s.label}: battery {s.battery_pct:.0f} % is below "
                                 f"the critical {limits.battery_critical:.0f} %", s.battery_pct,
                                 limits.battery_critical, now))
        if "positioning" in rules:
            why = positioning_problem(s, limits, now, corrections_age)
            if why is not None:
                out.append(Violation("positioning", (s.sysid,), why, s.h_acc, limits.need_h_acc, now))
        if pos[s.sysid] is None:
            continue
        p = pos[s.sysid].tolist()
        if "altitude" in rules and not (limits.z_low <= p[2] <= limits.z_high):
            out.append(Violation("altitude", (s.sysid,), f"{s.label}: height {p[2]:.1f} m outside "
                                 f"[{limits.z_low:.1f}, {limits.z_high:.1f}] m", p[2],
                                 limits.z_low if p[2] < limits.z_low else limits.z_high, s.last_position))
        e0, e1, n0, n1 = limits.fence
        if "geofence" in rules and not (e0 <= p[0] <= e1 and n0 <= p[1] <= n1):
            out.append(Violation("geofence", (s.sysid,), f"{s.label}: at ENU ({p[0]:.1f}, {p[1]:.1f}) m, outside "
                                 f"the workspace (east {e0:.1f}..{e1:.1f}, north {n0:.1f}..{n1:.1f})",
                                 0.0, 0.0, s.last_position))
        sp = setpoints.get(s.sysid)
        if sp is not None:
            err = math.dist(p, sp.pos_xyz)
            m = figures["max_tracking_error"]
            figures["max_tracking_error"] = err if math.isnan(m) else max(m, err)
            if "tracking" in rules and err > limits.tracking_abort:
                out.append(Violation("tracking", (s.sysid,), f"{s.label}: {err:.1f} m from its setpoint "
                                     f"(limit {limits.tracking_abort:.1f} m)", err, limits.tracking_abort,
                                     s.last_position))

    fresh = [s for s in states if pos[s.sysid] is not None and s.link_age(now) <= limits.link_timeout]
    pairs = list(itertools.combinations(range(len(fresh)), 2))
    xyz = [pos[s.sysid].tolist() for s in fresh]
    pred = None
    if "predicted_separation" in rules and limits.prediction_horizon > 0 and pairs:
        taus = prediction_taus(limits.prediction_horizon).tolist()
        pred = [predict_positions(s, p, setpoints.get(s.sysid), taus) for s, p in zip(fresh, xyz)]
    dmin, dmax = math.inf, -math.inf
    for ka, kb in pairs:
        a, b = fresh[ka], fresh[kb]
        d = math.dist(xyz[ka], xyz[kb])
        dmin, dmax = min(dmin, d), max(dmax, d)
        t_sample = max(a.last_position, b.last_position, a.last_velocity, b.last_velocity)
        lim = limits.pair_limit(a, b)
        if "separation" in rules and d < lim:
            out.append(Violation("separation", (a.sysid, b.sysid), f"{a.label} and {b.label} are {d:.2f} m apart "
                                 f"(limit {lim:.2f} m with h_acc {a.h_acc:.2f}/{b.h_acc:.2f} m)", d, lim, t_sample))
        if "comm_range" in rules and d > limits.d_com:
            out.append(Violation("comm_range", (a.sysid, b.sysid), f"{a.label} and {b.label} are {d:.1f} m apart, "
                                 f"beyond the communication range {limits.d_com:.1f} m", d, limits.d_com, t_sample))
        if pred is not None:  # the pair's closest predicted approach, and when
            dp, tau = min((math.dist(qa, qb), t) for qa, qb, t in zip(pred[ka], pred[kb], taus))
            if dp < lim and d >= lim:
                out.append(Violation("predicted_separation", (a.sysid, b.sysid),
                                     f"{a.label} and {b.label} would be {dp:.2f} m apart in {tau:.1f} s "
                                     f"(limit {lim:.2f} m; now {d:.2f} m)", dp, lim, t_sample))
    if dmin < math.inf:
        figures["min_separation"], figures["max_pair_distance"] = dmin, dmax
    return out, figures


def predict_positions(s: VehicleState, p: list[float], sp: Setpoint | None,
                      taus: list[float]) -> list[tuple[float, float, float]]:
    """The predicted positions (ENU m) of a vehicle at ``p`` now, ``taus`` seconds ahead.

    With a setpoint: its planned positions ahead plus the present error and error rate x tau (the
    plan's own manoeuvres are not mistaken for a collision course).  Without: straight-line motion.
    Python floats, not numpy: three vehicles' four look-aheads are cheaper so, each value computed
    as numpy computes ``ahead + (p - sp) + tau * (v - v_sp)``."""
    v = s.vel_enu.tolist() if s.vel_enu is not None else [0.0, 0.0, 0.0]
    if sp is None or len(sp.ahead_xyz) != len(taus):
        return [(p[0] + t * v[0], p[1] + t * v[1], p[2] + t * v[2]) for t in taus]
    o = [p[0] - sp.pos_xyz[0], p[1] - sp.pos_xyz[1], p[2] - sp.pos_xyz[2]]
    r = [v[0] - sp.vel_xyz[0], v[1] - sp.vel_xyz[1], v[2] - sp.vel_xyz[2]]
    return [(a[0] + o[0] + t * r[0], a[1] + o[1] + t * r[1], a[2] + o[2] + t * r[2])
            for t, a in zip(taus, sp.ahead_xyz)]


class SafetyMonitor:
    """Runs :func:`evaluate` on every telemetry update and calls ``on_violation`` once.

    ``rules`` is the set of rules in force (the executor widens it as the flight progresses);
    ``setpoints`` the executor's current targets.  Figures are accumulated while ``recording``."""

    def __init__(self, link: FleetCore, limits: SafetyLimits,
                 on_violation: Callable[[Violation], Awaitable[None]]):
        self.link = link
        self.limits = limits
        self.on_violation = on_violation
        self.rules: set[str] = set()
        self.setpoints: dict[int, Setpoint] = {}
        self.recording = False
        self.tripped: Violation | None = None
        self.min_separation = math.inf
        self.max_pair_distance = 0.0
        self.max_tracking_error = 0.0
        self.latest: dict[str, float] = {}
        self.evaluations = 0
        self.sysids: list[int] | None = None  # vehicles still under GCS control (None = all)
        self._abort_task: asyncio.Task | None = None
        self.corrections_age: Callable[[], float] | None = None  # set when a corrections feed runs
        self.positioning_hold = False       # the executor's clock stands while this is set
        self.positioning_since: float | None = None
        self.positioning_events: list[dict] = []
        self.on_event: Callable[..., None] = lambda kind, **f: None

    async def run(self) -> None:
        while True:
            try:
                await with_timeout(self.link.updated.wait(), self._next_deadline())
            except asyncio.TimeoutError:
                pass
            self.link.updated.clear()
            self.check_now()

    def _next_deadline(self) -> float:
        """Sleep until the next update, or until the next link could time out (at most 50 ms)."""
        if "link_lost" not in self.rules:
            return 0.05
        now = flight_time.now()
        due = [s.last_heard + self.limits.link_timeout - now for s in self.link.states.values()
               if math.isfinite(s.last_heard) and (self.sysids is None or s.sysid in self.sysids)]
        return float(min([0.05, *[max(d + 0.001, 0.001) for d in due]]))

    def check_now(self) -> list[Violation]:
        now = flight_time.now()
        states = [s for s in self.link.states.values() if self.sysids is None or s.sysid in self.sysids]
        age = self.corrections_age() if self.corrections_age is not None else None
        violations, fig = evaluate(states, self.limits, self.rules, now, self.setpoints, age)
        violations = self._positioning(violations, now)
        self.evaluations += 1
        self.latest = fig
        if self.recording:
            if not math.isnan(fig["min_separation"]):
                self.min_separation = min(self.min_separation, fig["min_separation"])
                self.max_pair_distance = max(self.max_pair_distance, fig["max_pair_distance"])
            if not math.isnan(fig["max_tracking_error"]):
                self.max_tracking_error = max(self.max_tracking_error, fig["max_tracking_error"])
        if violations and self.tripped is None:
            if violations[0].rule == "positioning":
                self.positioning_hold = False
            self.tripped = violations[0]
            self._abort_task = asyncio.get_running_loop().create_task(self.on_violation(violations[0]), name="abort")
        return violations


    def _positioning(self, violations: list[Violation], now: float) -> list[Violation]:
        """Positioning violations first hold the formation; they abort only once the hold has
        lasted ``positioning_hold_s`` without recovery.  Returns the violations that abort now."""
        if self.tripped is not None:
            return violations  # aborting already: no more holds
        pos = [v for v in violations if v.rule == "positioning"]
        rest = [v for v in violations if v.rule != "positioning"]
        if len(pos) > 1:  # one positioning problem of the fleet, naming every vehicle it concerns
            ids = tuple(sorted({i for v in pos for i in v.sysids}))
            others = len(pos) - 1
            pos = [Violation("positioning", ids, f"{pos[0].message} (and {others} more: vehicles "
                             f"{', '.join(str(i) for i in ids)})", pos[0].value, pos[0].limit, pos[0].sample_time)]
        if pos or self.positioning_since is not None:
            # positioning is degraded: a separation that trips only because the uncertainty grew
            # (the pair is still beyond 2 r_Q + margin as measured) is the positioning failing, and
            # holding longer cannot make it safe: abort now, under the positioning rule
            for v in rest:
                if v.rule in ("separation", "predicted_separation") and v.value >= self.limits.min_separation:
                    why = pos[0].message if pos else "positioning degraded"
                    return [Violation("positioning", v.sysids, f"{why}; {v.message}: the position uncertainty now "
                                      "covers the formation's spacing", v.value, v.limit, v.sample_time)]
        if not pos:
            if self.positioning_since is not None:
                held = now - self.positioning_since
                self.positioning_since, self.positioning_hold = None, False
                self._note("positioning_recovered", held_s=round(held, 1))
            return rest
        if self.positioning_since is None:
            self.positioning_since, self.positioning_hold = now, True
            self._note("positioning_hold", reason=pos[0].message, sysids=list(pos[0].sysids),
                       hold_s=self.limits.positioning_hold_s)
        held = now - self.positioning_since
        if held >= self.limits.positioning_hold_s:
            v = pos[0]
            v.message = f"{v.message}; held {held:.1f} s and it did not recover"
            return rest + [v] if rest else [v]
        return rest

    def _note(self, kind: str, **fields) -> None:
        self.positioning_events.append({"event": kind, **fields})
        self.on_event(kind, **fields)
