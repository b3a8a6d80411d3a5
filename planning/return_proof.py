"""The return, proven before take-off: from every point of the plan, every way the flight can end.

For each abort time t_a along the plan (every ``step_s`` seconds of the airborne plan) three kinds
of return are flown on paper, for all UAVs at once, with ArduCopter's RTL as it flies (climb
straight up at WPNAV_SPEED_UP to RTL_ALT unless already higher, straight home at RTL_SPEED /
WPNAV_SPEED at that height, descend at WPNAV_SPEED_DN, the last 10 m at LAND_SPEED):

``commanded`` – the GCS aborts at t_a: the formation brakes *together along the plan*
    (:func:`brake_point`: every UAV holds its planned position at t_a + v/(2 a), where a braking
    at ``max_accel`` from the fastest UAV's speed v ends), holds ``abort_hold_s``, climbs to the
    RTL heights, and only when every UAV has reached its height do all start home;
``failsafe`` – the GCS dies at t_a: each UAV's last position+velocity setpoint carries it on for
    GUID_TIMEOUT, it holds there until FS_GCS_TIMEOUT after the last heartbeat, then each RTLs
    on its own, all at once;
``lost-k`` – UAV k's link drops at t_a: it does the failsafe above, while the GCS, noticing after
    ``link_timeout``, brakes and returns the others as in ``commanded``.

Every pair must stay at least 2 r_Q + ``return_margin`` apart while both are in the air, and every
UAV at least r_Q + ``return_margin`` from every obstacle surface (the inspection standoff d_min is
a bar for the held shape, which the plan's checker enforces; a return only has to stay clear).
:func:`choose_return` tries each assignment of the staggered RTL heights to the formation slots
and keeps the safest (ties go to the one giving the lowest height to the emptiest battery).

Pure and synchronous; units metres, seconds, m/s; ENU with heights above the homes (z = 0 is
the ground at the start slots, where each UAV took off and lands).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from .geometry import surface_distance
from .mission import Mission
from .trajectory import Trajectories

LAND_ALT_LOW = 10.0   # m: ArduCopter's final descent at LAND_SPEED starts here
AIRBORNE_M = 0.3      # m: a UAV below this is on the ground (pairs are judged while both fly)
DT = 0.1              # s: time step of the paper flights
MAX_PERMUTE = 5       # slots up to which every height assignment is tried (5! = 120)
LOST_MARGIN_S = 2.0   # s: the others set off before a lost UAV's own RTL only if they are up this much before it


@dataclass(frozen=True)
class ReturnParams:
    """How the vehicles return (m/s, s): the mission's assumptions, or the vehicles' own values."""

    speed: float
    climb: float
    descent: float
    land: float
    brake_accel: float
    hold_s: float
    guid_timeout: float
    fs_gcs_timeout: float
    link_timeout: float
    fs_gcs_stagger: float = 0.0

    @classmethod
    def from_mission(cls, m: Mission, **overrides) -> "ReturnParams":
        x = m.execution
        p = dict(speed=x.return_speed, climb=x.return_climb_speed, descent=x.return_descent_speed,
                 land=x.land_speed, brake_accel=m.constraints.max_accel, hold_s=x.abort_hold_s,
                 guid_timeout=x.guid_timeout, fs_gcs_timeout=x.fs_gcs_timeout, link_timeout=x.link_timeout,
                 fs_gcs_stagger=x.fs_gcs_stagger)
        p.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**p)


def staggered_heights(m: Mission, n: int) -> np.ndarray:
    """The N staggered RTL heights (m above home), lowest first."""
    return m.execution.rtl_altitude + m.execution.rtl_altitude_step * np.arange(n)


def failsafe_delays(heights, base: float, stagger: float) -> np.ndarray:
    """FS_GCS_TIMEOUT of each slot (s): the highest RTL height goes first, each next ``stagger``
    seconds later, so that on a lost GCS the vehicles set off home one after another, each above
    the ones still waiting."""
    heights = np.asarray(heights, dtype=float)
    rank = np.argsort(np.argsort(-heights, kind="stable"), kind="stable")
    return base + stagger * rank


def brake_point(traj: Trajectories, t: float, accel: float) -> float:
    """Plan time at which the formation stands still if it brakes along the plan from time t.

    Braking at ``accel`` from speed v covers v^2 / (2 accel), which the plan covers at speed v in
    v / (2 accel) seconds; v is the fastest UAV's planned speed at t, so no UAV brakes harder."""
    _, vel = traj.sample_at(t)
    v = float(np.linalg.norm(vel, axis=-1).max())
    return min(t + v / (2.0 * accel), float(traj.t[-1]))


def hold_time(traj: Trajectories, t: float, accel: float, not_before: float | None = None) -> float:
    """Plan time at which an aborting formation holds: where braking along the plan from t ends,
    or ``not_before`` if that is later (a UAV whose link is lost runs on with its last setpoint
    until GUID_TIMEOUT: the others then hold level with it, on the plan, rather than short of it)."""
    t_b = brake_point(traj, t, accel)
    return min(max(t_b, not_before), float(traj.t[-1])) if not_before is not None else t_b


def lost_hold(traj: Trajectories, t_heard: float, guid_timeout: float, n: int) -> np.ndarray:
    """Where UAV n holds after its setpoints stopped at plan time ``t_heard``: its last position
    target run on at its last velocity for GUID_TIMEOUT (ENU m)."""
    p, v = traj.sample_at(t_heard)
    return p[n] + v[n] * guid_timeout


class _Track:
    """A piecewise-linear track (time, position) for one UAV of one paper flight."""

    def __init__(self, p0: np.ndarray, t0: float = 0.0):
        self.t = [t0]
        self.p = [np.asarray(p0, dtype=float)]

    @property
    def end(self) -> float:
        return self.t[-1]

    @property
    def here(self) -> np.ndarray:
        return self.p[-1]

    def at(self, t: float, p) -> None:
        self.t.append(max(t, self.end))
        self.p.append(np.asarray(p, dtype=float))

    def move(self, p, speed: float) -> None:
        p = np.asarray(p, dtype=float)
        d = float(np.linalg.norm(p - self.here))
        if d > 1e-9:
            self.at(self.end + d / speed, p)

    def wait_until(self, t: float) -> None:
        if t > self.end:
            self.at(t, self.here)

    def rtl(self, height: float, home_xy: np.ndarray, rp: ReturnParams, climbed: bool = False) -> None:
        """ArduCopter's RTL from here: climb (unless ``climbed``), home at that height, descend."""
        x, y, z = self.here
        h = max(height, z)
        if not climbed and z < h:
            self.move((x, y, h), rp.climb)
        self.move((home_xy[0], home_xy[1], h), rp.speed)
        if h > LAND_ALT_LOW:
            self.move((home_xy[0], home_xy[1], LAND_ALT_LOW), rp.descent)
        self.move((home_xy[0], home_xy[1], 0.0), rp.land)

    def sample(self, grid: np.ndarray) -> np.ndarray:
        t = np.asarray(self.t)
        p = np.asarray(self.p)
        return np.stack([np.interp(grid, t, p[:, k]) for k in range(3)], axis=-1)


def _brake_tracks(traj: Trajectories, t_a: float, rp: ReturnParams, uavs, lead: tuple[float, float] | None = None,
                  hold_until: float | None = None) -> dict[int, _Track]:
    """Each UAV's track braking along the plan from plan time t_a (to ``hold_until`` if that is
    later: see :func:`hold_time`).  ``lead`` = (plan time, wall s): the track first flies the plan
    from that plan time (at wall time 0) to t_a (at that wall time)."""
    t_b = hold_time(traj, t_a, rp.brake_accel, hold_until)
    tau_b = t_b - t_a
    stop_s = 2.0 * tau_b
    pos_a, _ = traj.sample_at(t_a)
    t0 = 0.0
    if lead is not None:
        pos_0, _ = traj.sample_at(lead[0])
        t0 = lead[1]
        tracks = {n: _Track(pos_0[n]) for n in uavs}
        for n, tr in tracks.items():
            tr.at(t0, pos_a[n])
    else:
        tracks = {n: _Track(pos_a[n]) for n in uavs}
    if tau_b > 1e-6:
        for s in np.linspace(0.0, tau_b, 6)[1:]:
            wall = stop_s * (1.0 - np.sqrt(max(0.0, 1.0 - s / tau_b)))  # s(τ) = τ_b (1 - (1 - τ/τ_s)^2)
            p, _ = traj.sample_at(t_a + s)
            for n, tr in tracks.items():
                tr.at(t0 + wall, p[n])
    return tracks


def _commanded(traj, t_a, rp, heights, homes, uavs, lead=None, hold_until=None, lost=None,
               clear_m: float = 0.0) -> dict[int, _Track]:
    """The GCS's return: brake along the plan (to plan time ``hold_until`` if later), hold, climb
    to the RTL heights, and set off home only once every UAV is up.

    ``lost`` = (position, start, climbed) of a lost UAV's own RTL (its hold point and when its
    climb starts and ends): a UAV whose column is within ``clear_m`` of it and below it climbs
    only once it has climbed and moved off; the others set off home before its RTL starts if
    they are up LOST_MARGIN_S before, else once it has climbed."""
    tracks = _brake_tracks(traj, t_a, rp, uavs, lead, hold_until)
    held = max(t.end for t in tracks.values()) + rp.hold_s  # the whole formation holds, then climbs together
    for n, tr in tracks.items():
        start = held
        if lost is not None:
            p_lost, _, climbed = lost
            if np.linalg.norm(tr.here[:2] - p_lost[:2]) < clear_m and tr.here[2] < p_lost[2]:
                start = max(start, climbed + clear_m / rp.speed)  # never climb into a lost UAV above
        tr.wait_until(start)
        x, y, z = tr.here
        if z < heights[n]:
            tr.move((x, y, heights[n]), rp.climb)
    start_home = max(t.end for t in tracks.values())  # nobody sets off before everyone is up
    if lost is not None and start_home > lost[1] - LOST_MARGIN_S:
        start_home = max(start_home, lost[2])
    for n, tr in tracks.items():
        tr.wait_until(start_home)
        tr.rtl(heights[n], homes[n], rp, climbed=True)
    return tracks


def _failsafe(traj, t_a, rp, heights, homes, n) -> _Track:
    pos, vel = traj.sample_at(t_a)
    tr = _Track(pos[n])
    tr.at(rp.guid_timeout, lost_hold(traj, t_a, rp.guid_timeout, n))  # the target runs on with the last velocity
    tr.wait_until(float(failsafe_delays(heights, rp.fs_gcs_timeout, rp.fs_gcs_stagger)[n]))
    tr.rtl(heights[n], homes[n], rp)
    return tr


def _scenarios(traj: Trajectories, m: Mission, t_a: float, rp: ReturnParams, heights: np.ndarray, homes: np.ndarray):
    """(name, {uav: track}) of every way the flight can end at plan time t_a."""
    N = traj.n_uavs
    yield "commanded", _commanded(traj, t_a, rp, heights, homes, range(N))
    yield "failsafe", {n: _failsafe(traj, t_a, rp, heights, homes, n) for n in range(N)}
    if N > 1:
        t_seen = min(t_a + rp.link_timeout, float(traj.t[-1]))
        clear = 2 * m.constraints.r_q + m.execution.return_margin
        for k in range(N):
            others = [n for n in range(N) if n != k]
            lost = _failsafe(traj, t_a, rp, heights, homes, k)
            # until the GCS notices, the others fly on along the plan; then it brakes them level with
            # the lost UAV's hold and returns them around the lost one's own RTL
            start = float(failsafe_delays(heights, rp.fs_gcs_timeout, rp.fs_gcs_stagger)[k])
            p_lost = lost.p[1]
            climbed = start + max(0.0, heights[k] - float(p_lost[2])) / rp.climb
            tracks = _commanded(traj, t_seen, rp, heights, homes, others, lead=(t_a, rp.link_timeout),
                                hold_until=t_a + rp.guid_timeout, lost=(p_lost, start, climbed), clear_m=clear)
            tracks[k] = lost
            yield f"lost-{k + 1}", tracks


@dataclass
class ReturnProof:
    """The worst the return comes to over every abort point and scenario, and what breaks."""

    heights: tuple[float, ...]           # RTL height of each slot (m above home)
    fs_gcs_timeouts: tuple[float, ...]   # FS_GCS_TIMEOUT of each slot (s): the failsafe departure order
    pair_limit_m: float
    obstacle_limit_m: float
    worst_pair_m: float
    worst_pair: dict                     # uavs (1-based), t_abort, after_s, scenario
    worst_clearance_m: float
    worst_clearance: dict                # uav, obstacle, t_abort, after_s, scenario
    abort_points: int
    params: ReturnParams
    violations: list[str] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return not self.violations

    def to_dict(self) -> dict:
        return {"feasible": self.feasible, "rtl_heights_m": [round(h, 2) for h in self.heights],
                "fs_gcs_timeouts_s": [round(t, 2) for t in self.fs_gcs_timeouts],
                "pair_limit_m": round(self.pair_limit_m, 3), "obstacle_limit_m": round(self.obstacle_limit_m, 3), "worst_pair_distance_m": round(self.worst_pair_m, 3),
                "worst_pair": self.worst_pair, "worst_obstacle_clearance_m": round(self.worst_clearance_m, 3),
                "worst_clearance": self.worst_clearance, "abort_points": self.abort_points,
                "assumed": {k: round(v, 3) for k, v in self.params.__dict__.items()},
                "violations": self.violations[:20]}


def prove_return(traj: Trajectories, m: Mission, heights=None, params: ReturnParams | None = None,
                 step_s: float = 1.0) -> ReturnProof:
    """Fly every return on paper (see the module doc) with RTL ``heights`` per slot (default:
    staggered by slot).  Violations name the pair or UAV, the abort time and the scenario; at most
    one per pair (or UAV and obstacle) and scenario, at its worst abort point."""
    if step_s <= 0:
        raise ValueError(f"step_s must be > 0, not {step_s}")
    N = traj.n_uavs
    rp = params or ReturnParams.from_mission(m)
    heights = np.asarray(staggered_heights(m, N) if heights is None else heights, dtype=float)
    if heights.shape != (N,):
        raise ValueError(f"heights must give one RTL height per slot ({N}), got {heights.shape}")
    homes = traj.start_slots()[:, :2]
    c = m.constraints
    limit = 2 * c.r_q + m.execution.return_margin
    obstacles = m.obstacle_array()
    airborne_t = traj.t[(traj.pos[:, :, 2].min(axis=0) > 1.0)]
    t_first, t_last = (float(airborne_t[0]), float(airborne_t[-1])) if airborne_t.size else (0.0, 0.0)
    aborts = np.arange(t_first, t_last + 1e-9, step_s)
    obstacle_limit = c.r_q + m.execution.return_margin

    worst_pair = (np.inf, {})
    worst_clear = (np.inf, {})
    found: dict[tuple, tuple[float, str]] = {}
    for t_a in aborts:
        for name, tracks in _scenarios(traj, m, float(t_a), rp, heights, homes):
            end = max(tr.end for tr in tracks.values())
            grid = np.arange(0.0, end + DT, DT)
            pos = np.stack([tracks[n].sample(grid) for n in range(N)])  # (N, G, 3)
            up = pos[:, :, 2] > AIRBORNE_M
            for i, j in itertools.combinations(range(N), 2):
                both = up[i] & up[j]
                if not both.any():
                    continue
                d = np.linalg.norm(pos[i] - pos[j], axis=-1)
                d = np.where(both, d, np.inf)
                g = int(np.argmin(d))
                info = {"uavs": [i + 1, j + 1], "t_abort": round(float(t_a), 2), "after_s": round(float(grid[g]), 2),
                        "scenario": name}
                if d[g] < worst_pair[0]:
                    worst_pair = (float(d[g]), info)
                if d[g] < limit - 1e-6:
                    key = ("pair", i, j, name)
                    if key not in found or d[g] < found[key][0]:
                        found[key] = (float(d[g]), f"return: UAV{i + 1} & UAV{j + 1} come {d[g]:.2f} m apart "
                                      f"(limit 2*r_Q + return_margin = {limit:.2f} m) {grid[g]:.1f} s after an "
                                      f"abort at t = {t_a:.1f} s ({_what(name)})")
            if not obstacles.size:
                continue
            sd = surface_distance(pos, obstacles)  # (N, G, K)
            for n in range(N):
                s = np.where(up[n][:, None], sd[n], np.inf)
                g, k = np.unravel_index(int(np.argmin(s)), s.shape)
                val = float(s[g, k])
                if not np.isfinite(val):
                    continue
                label = m.obstacles[k].label
                info = {"uav": n + 1, "obstacle": label, "t_abort": round(float(t_a), 2),
                        "after_s": round(float(grid[g]), 2), "scenario": name}
                if val < worst_clear[0]:
                    worst_clear = (val, info)
                if val < obstacle_limit - 1e-6:
                    key = ("obstacle", n, k, name)
                    if key not in found or val < found[key][0]:
                        found[key] = (val, f"return: UAV{n + 1} comes {val:.2f} m from obstacle {label!r} "
                                      f"(limit r_Q + return_margin = {obstacle_limit:.2f} m) {grid[g]:.1f} s after an abort at t = "
                                      f"{t_a:.1f} s ({_what(name)})")
    fs = failsafe_delays(heights, rp.fs_gcs_timeout, rp.fs_gcs_stagger)
    return ReturnProof(heights=tuple(float(h) for h in heights), fs_gcs_timeouts=tuple(float(t) for t in fs),
                       pair_limit_m=limit, obstacle_limit_m=obstacle_limit, worst_pair_m=worst_pair[0],
                       worst_pair=worst_pair[1], worst_clearance_m=worst_clear[0], worst_clearance=worst_clear[1],
                       abort_points=int(aborts.size), params=rp,
                       violations=[msg for _, msg in sorted(found.values())])


def _what(scenario: str) -> str:
    if scenario == "commanded":
        return "the GCS brakes the formation and returns it"
    if scenario == "failsafe":
        return "the GCS is lost and every vehicle returns on its own failsafe"
    return f"UAV{scenario.split('-')[1]}'s link is lost: it returns on its failsafe, the GCS returns the others"


def choose_return(traj: Trajectories, m: Mission, params: ReturnParams | None = None,
                  battery_pct: dict[int, float] | None = None, step_s: float = 1.0) -> ReturnProof:
    """The assignment of the staggered RTL heights to the slots whose return is safest.

    Every assignment is proven (up to MAX_PERMUTE slots; beyond, the UAVs farthest from home on
    average get the highest heights).  The winner: proven safe first, then the largest worst pair
    distance (to 0.25 m), then the lowest height for the lowest battery (``battery_pct``: slot ->
    percent), then the slot order."""
    N = traj.n_uavs
    levels = staggered_heights(m, N)
    if N > MAX_PERMUTE:
        homes = traj.start_slots()[:, :2]
        far = np.linalg.norm(traj.pos[:, :, :2] - homes[:, None, :], axis=-1).mean(axis=1)
        order = np.argsort(np.argsort(far))
        return prove_return(traj, m, levels[order], params, step_s)
    best, best_key = None, None
    for perm in itertools.permutations(range(N)):
        heights = levels[list(perm)]
        proof = prove_return(traj, m, heights, params, step_s)
        battery_cost = 0.0
        if battery_pct:
            battery_cost = float(sum(perm[n] * (100.0 - battery_pct.get(n, 100.0)) for n in range(N)))
        key = (not proof.feasible, -round(proof.worst_pair_m / 0.25), battery_cost, perm)
        if best_key is None or key < best_key:
            best, best_key = proof, key
    assert best is not None
    return best


__all__ = ["ReturnParams", "ReturnProof", "brake_point", "choose_return", "failsafe_delays", "hold_time", "lost_hold",
           "prove_return", "staggered_heights"]
