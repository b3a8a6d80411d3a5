"""Pre-flight constraint check of the final per-UAV trajectories (every sample, every UAV).

Rules (metres, seconds, ENU):
- ``separation``: every pair at least 2 r_Q apart (Eq. 7, lower bound);
- ``comm_range``: every pair within d_com (Eq. 7, upper bound);
- ``obstacle_clearance``: every UAV at least r_Q from every obstacle's true surface (cylinders,
  prisms and slabs: :mod:`planning.site`);
- ``altitude``: every UAV within [z_min, z_max] on the mission clock (take-off excluded);
- ``geofence``: every UAV inside the workspace rectangle;
- ``fence``: every UAV, take-off included, at least FENCE_MARGIN inside the fence polygon the
  vehicles hold and below FENCE_ALT_MAX - FENCE_MARGIN (:mod:`planning.fence`), when the mission
  sets a fence;
- ``standoff``: while a gap's shape is held ([t2, t3]), every UAV's distance to each surface the
  gap inspects lies in [d_min, d_max] (Eq. 8);
- ``speed`` / ``acceleration``: within max_speed / max_accel.

Consecutive violating samples of one rule and one UAV (or pair) are reported once, at the worst
sample, with the interval they span.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

import numpy as np

from .fence import fence_for, inside_distance
from .geometry import true_runs
from .positioning import spacing_for
from .mission import Mission
from .trajectory import HOLDING, TAKEOFF, Trajectories

TOL = 1e-6


@dataclass
class Violation:
    """One broken rule: which UAV(s) (1-based), when (s), where (ENU m), by how much."""

    rule: str
    uavs: tuple[int, ...]
    t: float
    t_end: float
    position: tuple[float, float, float]
    value: float
    limit: float
    message: str

    def to_dict(self) -> dict:
        d = asdict(self)
        d["uavs"] = list(self.uavs)
        d["position"] = [round(v, 3) for v in self.position]
        return d

    def __str__(self) -> str:
        return self.message


@dataclass
class CheckReport:
    """Outcome of :func:`check_trajectories` and the extreme values it saw."""

    violations: list[Violation]
    min_separation_m: float
    max_pair_distance_m: float
    min_obstacle_clearance_m: float
    altitude_range_m: tuple[float, float]
    max_speed_mps: float
    max_accel_mps2: float

    @property
    def feasible(self) -> bool:
        return not self.violations


def _report(out: list, rule: str, uavs: tuple[int, ...], mask: np.ndarray, value: np.ndarray, limit: float,
            worst: str, t: np.ndarray, where: np.ndarray, text: str) -> None:
    for a, b in true_runs(mask):
        seg = value[a:b]
        k = a + int(np.argmin(seg) if worst == "min" else np.argmax(seg))
        pos = tuple(float(v) for v in where[k])
        who = " & ".join(f"UAV{u}" for u in uavs)
        out.append(Violation(rule=rule, uavs=uavs, t=float(t[k]), t_end=float(t[b - 1]), position=pos,
                             value=float(value[k]), limit=float(limit),
                             message=f"{who} at t = {t[k]:.2f} s (from {t[a]:.2f} to {t[b - 1]:.2f} s), "
                                     f"ENU ({pos[0]:.1f}, {pos[1]:.1f}, {pos[2]:.1f}) m: {text.format(v=value[k], lim=limit)}"))


def check_trajectories(traj: Trajectories, m: Mission) -> CheckReport:
    """Check every sample of every UAV against the mission's constraints."""
    c = m.constraints
    pos, vel, acc, t = traj.pos, traj.vel, traj.acc, traj.t
    N = pos.shape[0]
    out: list[Violation] = []
    airborne = traj.phase != TAKEOFF

    min_sep, max_pair = np.inf, 0.0
    p = m.execution.positioning
    pos_need = spacing_for(p.expected_h_acc, p.sigma) if p.expected_h_acc else 0.0
    for i, j in itertools.combinations(range(N), 2):
        d = np.linalg.norm(pos[i] - pos[j], axis=-1)
        mid = 0.5 * (pos[i] + pos[j])
        min_sep, max_pair = min(min_sep, float(d.min())), max(max_pair, float(d.max()))
        _report(out, "separation", (i + 1, j + 1), d < 2 * c.r_q - TOL, d, 2 * c.r_q, "min", t, mid,
                "separation {v:.2f} m below 2*r_Q = {lim:.2f} m")
        if pos_need > 0:
            lim = 2 * c.r_q + m.execution.separation_abort_margin + pos_need
            _report(out, "separation_uncertainty", (i + 1, j + 1), d < lim - TOL, d, lim, "min", t, mid,
                    "separation {v:.2f} m below {lim:.2f} m: the abort limit plus "
                    f"{m.execution.positioning.sigma:g} sigma of receivers with h_acc "
                    f"{m.execution.positioning.expected_h_acc:.2f} m (execution.positioning.expected_h_acc)")
        _report(out, "comm_range", (i + 1, j + 1), d > c.d_com + TOL, d, c.d_com, "max", t, mid,
                "distance {v:.2f} m beyond d_com = {lim:.2f} m")

    site = m.site()
    min_clear = np.inf
    if len(site):
        sd = site.surface_distance(pos)  # (N, T, K): to the true surfaces of cylinders, prisms and slabs
        min_clear = float(sd.min())
        for n in range(N):
            for k, o in enumerate(site.solids):
                what = "obstacle" if o.shape == "cylinder" else o.shape
                _report(out, "obstacle_clearance", (n + 1,), sd[n, :, k] < c.r_q - TOL, sd[n, :, k], c.r_q, "min", t,
                        pos[n], f"{{v:.2f}} m from {what} {o.label!r} ({o.kind}) surface, below r_Q = {{lim:.2f}} m")

    e0, e1, n0, n1 = m.workspace.bounds_enu()
    fence = fence_for(m)
    z = pos[..., 2]
    zs = z[:, airborne] if airborne.any() else z
    for n in range(N):
        low = airborne & (z[n] < c.z_min - TOL)
        high = airborne & (z[n] > c.z_max + TOL)
        _report(out, "altitude", (n + 1,), low, z[n], c.z_min, "min", t, pos[n], "altitude {v:.2f} m below z_min = {lim} m")
        _report(out, "altitude", (n + 1,), high, z[n], c.z_max, "max", t, pos[n], "altitude {v:.2f} m above z_max = {lim} m")
        outside = np.maximum.reduce([e0 - pos[n, :, 0], pos[n, :, 0] - e1, n0 - pos[n, :, 1], pos[n, :, 1] - n1])
        _report(out, "geofence", (n + 1,), outside > TOL, outside, 0.0, "max", t, pos[n],
                "{v:.2f} m outside the workspace")
        if fence is not None:  # the vehicle's own fence: the plan stays FENCE_MARGIN inside it
            inside = inside_distance(fence, pos[n, :, 0], pos[n, :, 1])
            _report(out, "fence", (n + 1,), inside < fence.margin_m - TOL, inside, fence.margin_m, "min", t, pos[n],
                    "{v:.2f} m inside the vehicles' fence polygon, less than FENCE_MARGIN = {lim:g} m")
            top = fence.alt_max_m - fence.margin_m
            _report(out, "fence", (n + 1,), z[n] > top + TOL, z[n], top, "max", t, pos[n],
                    "altitude {v:.2f} m above FENCE_ALT_MAX - FENCE_MARGIN = {lim:g} m")
        sp = np.linalg.norm(vel[n], axis=-1)
        ac = np.linalg.norm(acc[n], axis=-1)
        _report(out, "speed", (n + 1,), sp > c.max_speed + TOL, sp, c.max_speed, "max", t, pos[n],
                "speed {v:.2f} m/s above max_speed = {lim} m/s")
        _report(out, "acceleration", (n + 1,), ac > c.max_accel + TOL, ac, c.max_accel, "max", t, pos[n],
                "acceleration {v:.2f} m/s^2 above max_accel = {lim} m/s^2")

    insp = m.inspection
    for tr in traj.transitions:
        if not tr.inspect:
            continue
        held = (traj.phase == HOLDING) & (t >= tr.t2 - TOL) & (t <= tr.t3 + TOL)
        for k in tr.inspect:
            label = site.solids[k].label
            sd_k = site.solids[k].surface_distance(pos)
            for n in range(N):
                _report(out, "standoff", (n + 1,), held & (sd_k[n] < insp.d_min - TOL), sd_k[n], insp.d_min, "min", t,
                        pos[n], f"standoff {{v:.2f}} m to surface {label!r} below d_min = {{lim}} m")
                _report(out, "standoff", (n + 1,), held & (sd_k[n] > insp.d_max + TOL), sd_k[n], insp.d_max, "max", t,
                        pos[n], f"standoff {{v:.2f}} m to surface {label!r} above d_max = {{lim}} m")

    out.sort(key=lambda v: (v.t, v.rule))
    return CheckReport(violations=out, min_separation_m=float(min_sep), max_pair_distance_m=float(max_pair),
                       min_obstacle_clearance_m=float(min_clear),
                       altitude_range_m=(float(zs.min()), float(zs.max())),
                       max_speed_mps=float(np.linalg.norm(vel, axis=-1).max()),
                       max_accel_mps2=float(np.linalg.norm(acc, axis=-1).max()))
