"""The return, proven before take-off: from every point of the plan, every way the flight can end.

For each abort time t_a along the plan (every ``step_s`` seconds of the airborne plan) three kinds
of return are flown on paper, for all UAVs at once, with ArduCopter's RTL as it flies (climb
straight up at WPNAV_SPEED_UP to RTL_ALT unless already higher, straight home at RTL_SPEED /
WPNAV_SPEED at that height, descend at WPNAV_SPEED_DN, the last 10 m at LAND_SPEED):

``commanded`` – the GCS aborts at t_a: the formation brakes *together along the plan*
    (:func:`brake_point`: every UAV holds its planned position where the vehicles' own braking
    from the fastest UAV's speed ends, :func:`stop_distance`), holds ``abort_hold_s``, climbs to the
    RTL heights, and only when every UAV has reached its height do all start home;
``failsafe`` – the GCS dies at t_a: each UAV's last position+velocity setpoint carries it on for
    GUID_TIMEOUT, then stops dead, the vehicle brakes past it (:func:`stop_distance`) and comes
    back; it holds there until its own FS_GCS_TIMEOUT after the last heartbeat, then RTLs;
``lost-k`` – UAV k's link drops at t_a: it does the failsafe above, while the GCS, noticing after
    ``link_timeout``, brakes and returns the others as in ``commanded``.

Inside a brake window (FS_GCS_ENABLE 7, :func:`brake_windows`) the failsafe ends in a hover under
the overhead, for the pilots.  If nobody takes them, each vehicle's low-battery failsafe ends it,
one vehicle at a time in the order their batteries run low; the proof models that end as LAND
(BATT_FS_LOW_ACT 1: an RTL would climb into the overhead, refused before take-off by
:mod:`gcs.flight.brake_hover`): straight down from the hover point.  A straight descent keeps its
horizontal distance to every other vehicle, hovering, landing or landed, so the hover's end is
safe for a pair only if their hover points are ``2 r_Q + return_margin`` apart horizontally, and
for each UAV only if the column below its hover point clears the solids that stand under it by
``r_Q + return_margin`` (:func:`hover_end_check`).  What breaks there is a warning, not a
refusal: it is reached only after the minutes of hover :mod:`gcs.flight.brake_hover` states, with a
pilot standing by each vehicle; it names the pair, so the pilots know which vehicles to take out
from under the others first.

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
import math
from dataclasses import dataclass, field

import numpy as np

from .fence import staggered_heights
from .geometry import true_runs
from .mission import Mission
from .return_policy import LOST_LIFT_EXTRA_M, ROUTE_STEP_S, climb_not_before, lost_offsets, waits_for_lost
from .site import SiteGeometry, solid_distance
from .trajectory import Trajectories

LAND_ALT_LOW = 10.0   # m: ArduCopter's final descent at LAND_SPEED starts here
AIRBORNE_M = 0.3      # m: a UAV below this is on the ground (pairs are judged while both fly)
DT = 0.1              # s: time step of the paper flights
COARSE = 8            # samples: the clearance is measured first at every COARSE-th (:func:`_near_surfaces`)
MAX_PERMUTE = 5       # slots up to which every height assignment is tried (5! = 120)
RESPONSE_S = 0.1     # s: a vehicle's response before it starts to brake


@dataclass(frozen=True)
class ReturnParams:
    """How the vehicles return (m/s, s): the mission's assumptions, or the vehicles' own values."""

    speed: float
    climb: float
    descent: float
    land: float
    brake_accel: float   # WPNAV_ACCEL: how hard the vehicles brake (m/s^2)
    hold_s: float
    guid_timeout: float
    fs_gcs_timeout: float
    link_timeout: float
    fs_gcs_stagger: float = 0.0
    brake_jerk: float = 5.0   # PSC_JERK_XY: how fast their braking builds up (m/s^3)
    fs_land: bool = False     # FS_GCS_ENABLE 5: a vehicle on its own GCS failsafe lands where it is

    @classmethod
    def from_mission(cls, m: Mission, **overrides) -> "ReturnParams":
        x = m.execution
        p = dict(speed=x.return_speed, climb=x.return_climb_speed, descent=x.return_descent_speed,
                 land=x.land_speed, brake_accel=x.vehicle_accel, brake_jerk=x.vehicle_jerk, hold_s=x.abort_hold_s,
                 guid_timeout=x.guid_timeout, fs_gcs_timeout=x.fs_gcs_timeout, link_timeout=x.link_timeout,
                 fs_gcs_stagger=x.fs_gcs_stagger, fs_land=x.fs_gcs_enable == 5)
        p.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**p)


def failsafe_delays(heights, base: float, stagger: float) -> np.ndarray:
    """FS_GCS_TIMEOUT of each slot (s): the highest RTL height goes first, each next ``stagger``
    seconds later, so that on a lost GCS the vehicles set off home one after another, each above
    the ones still waiting."""
    heights = np.asarray(heights, dtype=float)
    rank = np.argsort(np.argsort(-heights, kind="stable"), kind="stable")
    return base + stagger * rank


def stop_distance(speed: float, rp: ReturnParams) -> float:
    """How far past the point where its target stopped a vehicle moving at ``speed`` comes to
    rest (m): ArduCopter brakes at WPNAV_ACCEL, built up at PSC_JERK_XY, after about 0.1 s of
    response.  Measured on ArduCopter 4.7 SITL at 3 m/s: 2.8 m (this gives 2.85 m)."""
    if speed <= 0:
        return 0.0
    return speed * speed / (2.0 * rp.brake_accel) + speed * rp.brake_accel / (2.0 * rp.brake_jerk) \
        + speed * RESPONSE_S


def brake_point(traj: Trajectories, t: float, rp: ReturnParams) -> float:
    """Plan time at which the formation stands still if it brakes along the plan from time t.

    The fastest UAV (speed v) needs :func:`stop_distance` to stop; the plan covers that at speed v
    in stop_distance / v seconds, so no UAV has to brake harder than the vehicles can."""
    _, vel = traj.sample_at(t)
    v = float(np.linalg.norm(vel, axis=-1).max())
    return min(t + (stop_distance(v, rp) / v if v > 1e-6 else 0.0), float(traj.t[-1]))


def hold_time(traj: Trajectories, t: float, rp: ReturnParams, not_before: float | None = None,
              covered: tuple[tuple[float, float], ...] = ()) -> float:
    """Plan time at which an aborting formation holds: where braking along the plan from t ends,
    or ``not_before`` if that is later (a UAV whose link is lost runs on with its last setpoint
    until GUID_TIMEOUT: the others then hold level with it, on the plan, rather than short of it).
    A hold inside a ``covered`` interval (:func:`covered_times`: some UAV under an overhead) moves
    on along the plan to its end, so the climb to the RTL heights starts in the clear."""
    t_b = brake_point(traj, t, rp)
    if not_before is not None:
        t_b = max(t_b, not_before)
    for a, b in covered:
        if a <= t_b < b:
            t_b = b
    return min(t_b, float(traj.t[-1]))


COVER_MARGIN_M = 1.0  # m: a commanded hold out from under an overhead keeps its climb this much beyond the proof's
#                         clearance, for the vehicles' approach to the hold and drift in the climb
BRAKE_MARGIN_S = 2.0  # s: a brake window starts this much before the first abort that needs it, ends after the last
FS_BRAKE = 7          # FS_GCS_ENABLE "Brake or Land"


def in_windows(t: float, windows: tuple[tuple[float, float], ...]) -> bool:
    return any(a <= t <= b for a, b in windows)


def climb_clearance(over, start: np.ndarray, heights) -> np.ndarray:
    """Distance (m) from each straight vertical climb, from ``start`` (..., 3; ENU m) up to
    ``heights`` (m, broadcast against start[..., 2]), to the nearest of the overhead solids
    ``over`` (negative inside one; inf without overheads).  A climb that starts above a solid's
    top is clear of it by its height above the top."""
    start = np.asarray(start, dtype=float)
    top_of_climb = np.broadcast_to(np.asarray(heights, dtype=float), start.shape[:-1])
    out = np.full(start.shape[:-1], np.inf)
    for s in over:
        s_h = s.horizontal_distance(start[..., 0], start[..., 1])
        s_v = np.maximum(s.base - top_of_climb, start[..., 2] - s.top)
        out = np.minimum(out, solid_distance(s_h, s_v))
    return out


def segment_clearance(site: SiteGeometry, a: np.ndarray, b: np.ndarray, step_m: float = 0.2) -> float:
    """Smallest distance (m) from the straight flight a -> b (ENU m) to any solid's surface,
    sampled every ``step_m`` metres and at both ends (inf on a site without solids)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if not len(site):
        return math.inf
    k = max(2, int(math.ceil(float(np.linalg.norm(b - a)) / step_m)) + 1)
    pts = a + np.linspace(0.0, 1.0, k)[:, None] * (b - a)
    return float(site.surface_distance(pts).min())


def polyline_distance(points: np.ndarray, q: np.ndarray) -> float:
    """Smallest distance (m) from point q (3,) to the polyline through ``points`` (W, 3), ENU m."""
    pts = np.asarray(points, dtype=float)
    q = np.asarray(q, dtype=float)
    if len(pts) == 1:
        return float(np.linalg.norm(pts[0] - q))
    a, d = pts[:-1], np.diff(pts, axis=0)
    u = np.clip(np.einsum("ij,ij->i", q - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(a + u[:, None] * d - q, axis=1).min())


def _climbs_meet(over, start: np.ndarray, heights: np.ndarray, clear_m: float) -> np.ndarray:
    """(T,) True where some UAV's straight climb from ``start`` (N, T, 3) to its RTL height
    (``heights``, (N,)) comes within ``clear_m`` of one of the overhead solids ``over``."""
    if not over:
        return np.zeros(start.shape[1], dtype=bool)
    return (climb_clearance(over, start, np.asarray(heights, dtype=float)[:, None]) < clear_m).any(axis=0)


def brake_windows(traj: Trajectories, site: SiteGeometry, heights: np.ndarray, clear_m: float, rp: ReturnParams
                  ) -> tuple[tuple[float, float], ...]:
    """Plan-time intervals (s) in which the vehicles must hold FS_GCS_ENABLE 7 (brake and hover)
    instead of RTL: a GCS lost at such a time leaves some UAV, after its GUID_TIMEOUT run-on
    (:func:`lost_hold`), where its own RTL would climb within ``clear_m`` of an overhead.  Each
    run of such abort times (at every plan sample) is widened by BRAKE_MARGIN_S on both sides
    (the switch is a parameter write in flight) and overlapping windows merge."""
    over = [s for s in site.solids if s.overhead]
    if not over:
        return ()
    ts = traj.t  # the plan's own samples (lost_hold at each, for every UAV at once)
    need = _climbs_meet(over, traj.pos + traj.vel * rp.guid_timeout, heights, clear_m)
    out: list[list[float]] = []
    for a, b in true_runs(need):
        lo, hi = float(ts[a]) - BRAKE_MARGIN_S, float(ts[b - 1]) + BRAKE_MARGIN_S
        if out and lo <= out[-1][1]:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return tuple((a, b) for a, b in out)


def covered_times(traj: Trajectories, site: SiteGeometry, heights: np.ndarray, clear_m: float
                  ) -> tuple[tuple[float, float], ...]:
    """Plan-time intervals (s) during which some UAV, climbing straight up from its planned position
    to its RTL height as ArduCopter's RTL does, would come within ``clear_m`` of an overhead solid
    (a slab such as a bridge deck).  The vertical segment from z to H clears a solid F x [base,
    top] by the distance of s_h and max(base - H, z - top) (:func:`planning.site.solid_distance`)."""
    over = [s for s in site.solids if s.overhead]
    if not over:
        return ()
    mask = _climbs_meet(over, traj.pos, heights, clear_m)
    last = traj.t.size - 1
    return tuple((float(traj.t[a]), float(traj.t[min(b, last)])) for a, b in true_runs(mask))


def hover_end_check(hover: np.ndarray, site: SiteGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The hover's end on a low-battery LAND (see the module doc) from the hover points ``hover``
    (N, 3; ENU m): the (N, N) horizontal distances between them (m; inf on the diagonal) and each
    straight descent's (N,) clearance from the solids that stand below an overhead's base (m; inf
    without such solids).  Overheads are left out: the descent leaves them, and the hover itself is
    judged against them with the failsafe flight."""
    hover = np.asarray(hover, dtype=float)
    d = np.linalg.norm(hover[:, None, :2] - hover[None, :, :2], axis=-1)
    np.fill_diagonal(d, np.inf)
    ground = [s for s in site.solids if not s.overhead]
    foot = hover.copy()
    foot[:, 2] = 0.0
    return d, climb_clearance(ground, foot, hover[:, 2])


def lost_hold(traj: Trajectories, t_heard: float, guid_timeout: float, n: int) -> np.ndarray:
    """Where UAV n holds after its setpoints stopped at plan time ``t_heard``: its last position
    target run on at its last velocity for GUID_TIMEOUT (ENU m)."""
    p, v = traj.sample_at(t_heard)
    return p[n] + v[n] * guid_timeout


class _Samples:
    """A plan whose :meth:`Trajectories.sample_at` is memoised by time: the paper flights sample
    the same plan times over and over (every scenario of an abort point, every height assignment
    of :func:`choose_return`).  The arrays handed out are read-only, so no track can change a
    sample another shares; every other attribute is the plan's."""

    def __init__(self, traj: Trajectories):
        self.traj = traj
        self._memo: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.pieces: dict[tuple, object] = {}  # paper-flight pieces that no RTL height changes (_shared)

    def __getattr__(self, name: str):
        return getattr(self.traj, name)

    def sample_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        key = float(t)
        hit = self._memo.get(key)
        if hit is None:
            p, v = self.traj.sample_at(key)
            p.flags.writeable = False
            v.flags.writeable = False
            hit = self._memo[key] = (p, v)
        return hit


def _memoised(traj) -> _Samples:
    return traj if isinstance(traj, _Samples) else _Samples(traj)


def _shared(traj, key: tuple, make):
    """``make()`` once per ``key`` for a memoised plan (:class:`_Samples`): the pieces of the paper
    flights that do not depend on the RTL heights (the brake along the plan, a failsafe's run-on
    and stop) are flown alike for every height assignment :func:`choose_return` tries."""
    pieces = getattr(traj, "pieces", None)
    if pieces is None:
        return make()
    hit = pieces.get(key)
    if hit is None:
        hit = pieces[key] = make()
    return hit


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

    def extend(self, ts: np.ndarray, ps: np.ndarray) -> None:
        """Many :meth:`at` at once: times ``ts`` (K,), positions ``ps`` (K, 3)."""
        self.t.extend(np.maximum.accumulate(np.maximum(np.asarray(ts, dtype=float), self.end)).tolist())
        self.p.extend(np.asarray(ps, dtype=float))

    def copy(self) -> "_Track":
        """A track of its own with the same points (the points are never changed in place)."""
        out = _Track.__new__(_Track)
        out.t, out.p = list(self.t), list(self.p)
        return out

    def move(self, p, speed: float) -> None:
        p = np.asarray(p, dtype=float)
        step = p - self.here
        d = math.sqrt(float(step.dot(step)))  # np.linalg.norm's value, without its overhead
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

    def land(self, rp: ReturnParams) -> None:
        """ArduCopter's LAND from here: straight down, at LAND_SPEED the last LAND_ALT_LOW metres."""
        x, y, z = self.here
        if z > LAND_ALT_LOW:
            self.move((x, y, LAND_ALT_LOW), rp.descent)
        self.move((x, y, 0.0), rp.land)

    def sample(self, grid: np.ndarray) -> np.ndarray:
        t = np.asarray(self.t)
        p = np.asarray(self.p)
        out = np.empty((grid.size, 3))
        for k in range(3):
            out[:, k] = np.interp(grid, t, p[:, k])
        return out


def _brake_tracks(traj: Trajectories, t_a: float, rp: ReturnParams, uavs, lead: tuple[float, float] | None = None,
                  hold_until: float | None = None, dz: dict[int, float] | None = None,
                  covered: tuple[tuple[float, float], ...] = ()) -> dict[int, _Track]:
    """Each UAV's track braking along the plan from plan time t_a (to ``hold_until`` if that is
    later: see :func:`hold_time`).  ``lead`` = (plan time, wall s): the track first flies the plan
    from that plan time (at wall time 0) to t_a (at that wall time).  ``dz``: a height change (m)
    each UAV makes while it brakes, at the climb speed (:func:`lost_offsets`).  The tracks are the
    caller's to extend (copies of the ones every height assignment shares)."""
    key = ("brake", float(t_a), rp, tuple(uavs), lead, hold_until, tuple(sorted((dz or {}).items())), covered)
    shared = _shared(traj, key, lambda: _braked(traj, t_a, rp, uavs, lead, hold_until, dz, covered))
    return {n: tr.copy() for n, tr in shared.items()}


def _braked(traj, t_a, rp, uavs, lead, hold_until, dz, covered) -> dict[int, _Track]:
    """:func:`_brake_tracks`, flown."""
    t_b = hold_time(traj, t_a, rp, hold_until, covered)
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
    dz = dz or {}

    def lift(n: int, wall):
        """m risen (or sunk) by wall time ``wall`` (s, one or many) at the climb speed."""
        d = dz.get(n, 0.0)
        return d * np.minimum(1.0, np.maximum(0.0, wall) * rp.climb / abs(d)) if d else 0.0

    # five steps for a brake; a hold moved on along the plan (out from under an overhead) is
    # flown through the plan's own points every ROUTE_STEP_S, as the flight's waypoints are, not
    # cut across in five straight lines
    if tau_b > 1e-6:
        steps = np.linspace(0.0, tau_b, max(5, math.ceil(tau_b / ROUTE_STEP_S)) + 1)[1:]
        walls = stop_s * (1.0 - np.sqrt(np.maximum(0.0, 1.0 - steps / tau_b)))  # s(τ) = τ_b (1 - (1 - τ/τ_s)^2)
        plan = np.stack([traj.sample_at(t_a + s)[0] for s in steps])  # (K, N, 3)
        for n, tr in tracks.items():
            points = plan[:, n, :].copy()
            points[:, 2] += lift(n, walls)
            tr.extend(t0 + walls, points)
    for n, tr in tracks.items():
        d = dz.get(n, 0.0)
        done = abs(d) / rp.climb if d else 0.0
        if t0 + done > tr.end:
            tr.at(t0 + done, tr.here + np.array([0.0, 0.0, d - lift(n, tr.end - t0)]))
    return tracks


def _commanded(traj, t_a, rp, heights, homes, uavs, lead=None, hold_until=None, lost=None,
               clear_m: float = 0.0, covered: tuple[tuple[float, float], ...] = ()) -> dict[int, _Track]:
    """The GCS's return: brake along the plan (to plan time ``hold_until`` if later), hold, climb
    to the RTL heights, and set off home only once every UAV is up.

    ``lost`` = (position, start, climbed) of a lost UAV's own RTL (its hold point and when its
    climb starts and ends): a UAV whose column is within ``clear_m`` of it and below it climbs
    only once it has climbed and moved off; the others set off home before its RTL starts if
    they are up LOST_MARGIN_S before, else once it has climbed.  ``climbed`` = inf: the lost UAV
    brakes and hovers (FS_GCS_ENABLE 7 under an overhead), so a UAV below it stays where it holds,
    for the pilot, and the others need not wait for it."""
    dz = None
    if lost is not None:
        pos_a, _ = traj.sample_at(t_a)
        dz = lost_offsets({n: float(pos_a[n][2]) for n in uavs}, float(lost[0][2]), clear_m + LOST_LIFT_EXTRA_M)
    tracks = _brake_tracks(traj, t_a, rp, uavs, lead, hold_until, dz, covered)
    held = max(t.end for t in tracks.values()) + rp.hold_s  # the whole formation holds, then climbs together
    staying = set()
    for n, tr in tracks.items():
        start = held
        if lost is not None:  # never climb into a lost UAV above: after it has climbed and gone, or never
            after = climb_not_before(tr.here, lost[0], lost[2], clear_m, rp.speed)
            if after == math.inf:
                staying.add(n)  # under a hovering lost UAV: it stays where it holds, for the pilot
                continue
            start = max(start, after)
        tr.wait_until(start)
        x, y, z = tr.here
        if z < heights[n]:
            tr.move((x, y, heights[n]), rp.climb)
    going = {n: tr for n, tr in tracks.items() if n not in staying}
    start_home = max((t.end for t in going.values()), default=0.0)  # nobody sets off before everyone is up
    if lost is not None and waits_for_lost(start_home, lost[1], lost[2]):
        start_home = lost[2]
    for n, tr in going.items():
        tr.wait_until(start_home)
        tr.rtl(heights[n], homes[n], rp, climbed=True)
    return tracks


def _failsafe(traj, t_a, rp, heights, homes, n, brake: bool = False) -> _Track:
    """UAV n on its own GCS failsafe after the GCS's last setpoint at plan time t_a: run on, stop,
    wait for FS_GCS_TIMEOUT, then RTL (or LAND with FS_GCS_ENABLE 5); ``brake``: FS_GCS_ENABLE 7
    is set (a brake window), so it brakes and hovers where it stopped, for the pilot."""
    tr = _shared(traj, ("run-on", float(t_a), rp, n), lambda: _run_on(traj, t_a, rp, n)).copy()
    tr.wait_until(float(failsafe_delays(heights, rp.fs_gcs_timeout, rp.fs_gcs_stagger)[n]))
    if brake:
        return tr
    if rp.fs_land:
        tr.land(rp)
    else:
        tr.rtl(heights[n], homes[n], rp)
    return tr


def _run_on(traj, t_a, rp, n) -> _Track:
    """UAV n's run-on after its last setpoint at plan time t_a, and its stop (:func:`_failsafe`)."""
    pos, vel = traj.sample_at(t_a)
    tr = _Track(pos[n])
    hold = lost_hold(traj, t_a, rp.guid_timeout, n)  # the target runs on with the last velocity
    v = vel[n] * np.array([1.0, 1.0, 0.0])
    speed = float(np.linalg.norm(v))
    if speed > 1e-6:  # the target stops dead; the vehicle brakes past it, then comes back
        d = stop_distance(speed, rp)
        tr.at(rp.guid_timeout + 2.0 * d / speed, hold + v * d / speed)
        tr.move(hold, max(speed / 2.0, 0.5))
    else:
        tr.at(rp.guid_timeout, hold)
    return tr


def _scenarios(traj: Trajectories, m: Mission, t_a: float, rp: ReturnParams, heights: np.ndarray, homes: np.ndarray,
               covered: tuple[tuple[float, float], ...] = (), brake: tuple[tuple[float, float], ...] = ()):
    """(name, {uav: track}) of every way the flight can end at plan time t_a."""
    N = traj.n_uavs
    braking = in_windows(t_a, brake)
    yield "commanded", _commanded(traj, t_a, rp, heights, homes, range(N), covered=covered)
    yield "failsafe", {n: _failsafe(traj, t_a, rp, heights, homes, n, braking) for n in range(N)}
    if N > 1:
        t_seen = min(t_a + rp.link_timeout, float(traj.t[-1]))
        clear = 2 * m.constraints.r_q + m.execution.return_margin
        for k in range(N):
            others = [n for n in range(N) if n != k]
            lost = _failsafe(traj, t_a, rp, heights, homes, k, braking)
            # until the GCS notices, the others fly on along the plan; then it brakes them level with
            # the lost UAV's hold and returns them around the lost one's own RTL
            start = float(failsafe_delays(heights, rp.fs_gcs_timeout, rp.fs_gcs_stagger)[k])
            p_lost = lost.p[1]
            climbed = math.inf if braking else \
                start + (0.0 if rp.fs_land else max(0.0, heights[k] - float(p_lost[2])) / rp.climb)
            tracks = _commanded(traj, t_seen, rp, heights, homes, others, lead=(t_a, rp.link_timeout),
                                hold_until=t_a + rp.guid_timeout, lost=(p_lost, start, climbed), clear_m=clear,
                                covered=covered)
            tracks[k] = lost
            yield f"lost-{k + 1}", tracks


@dataclass
class ReturnProof:
    """The worst the return comes to over every abort point, and what breaks.

    ``violations`` (refusing) come from the GCS-commanded return and the lost-GCS failsafe;
    ``warnings`` from a single vehicle's lost link (the GCS cannot steer that vehicle, and a
    formation tighter than a vehicle's run-on and braking cannot always part in time: said on
    every plan, for the operator and the planner, but not refused)."""

    heights: tuple[float, ...]           # RTL height of each slot (m above home)
    fs_gcs_timeouts: tuple[float, ...]   # FS_GCS_TIMEOUT of each slot (s): the failsafe departure order
    pair_limit_m: float
    obstacle_limit_m: float
    worst_pair_m: float                  # over the commanded and failsafe returns
    worst_pair: dict                     # uavs (1-based), t_abort, after_s, scenario
    worst_clearance_m: float
    worst_clearance: dict                # uav, obstacle, t_abort, after_s, scenario
    single_link_worst_pair_m: float      # over the single-lost-link returns
    single_link_worst_clearance_m: float
    abort_points: int
    params: ReturnParams
    covered: tuple[tuple[float, float], ...] = ()  # plan times (s) when a climb would meet an overhead
    brake_windows: tuple[tuple[float, float], ...] = ()  # plan times (s) the vehicles hold FS_GCS_ENABLE 7
    violations: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    violation_times: tuple[float, ...] = ()  # plan times (s) of the aborts the violations are at their worst
    # the hover's end in a brake window, on a low-battery LAND (:func:`hover_end_check`)
    hover_end_pair_m: float = math.inf        # smallest horizontal distance between two hover points (m)
    hover_end_clearance_m: float = math.inf   # smallest clearance of a descent from the hover (m)
    hover_stacked: tuple[tuple[int, int], ...] = ()  # slot pairs (upper, lower; 0-based) hovering within the pair bar
    hover_warnings: list[str] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return not self.violations

    def to_dict(self) -> dict:
        return {"feasible": self.feasible, "rtl_heights_m": [round(h, 2) for h in self.heights],
                "fs_gcs_timeouts_s": [round(t, 2) for t in self.fs_gcs_timeouts],
                "pair_limit_m": round(self.pair_limit_m, 3), "obstacle_limit_m": round(self.obstacle_limit_m, 3),
                "worst_pair_distance_m": round(self.worst_pair_m, 3), "worst_pair": self.worst_pair,
                "worst_obstacle_clearance_m": round(self.worst_clearance_m, 3), "worst_clearance": self.worst_clearance,
                "single_link_worst_pair_distance_m": round(self.single_link_worst_pair_m, 3),
                "single_link_worst_obstacle_clearance_m": round(self.single_link_worst_clearance_m, 3),
                "covered_s": [[round(a, 2), round(b, 2)] for a, b in self.covered],
                "brake_windows_s": [[round(a, 2), round(b, 2)] for a, b in self.brake_windows],
                "abort_points": self.abort_points, "assumed": {k: round(v, 3) for k, v in self.params.__dict__.items()},
                "violations": self.violations[:20], "warnings": self.warnings[:20],
                "hover_end": {"modelled": "LAND (BATT_FS_LOW_ACT 1) straight down from the brake hover",
                              "worst_pair_horizontal_m": _finite(self.hover_end_pair_m),
                              "worst_column_clearance_m": _finite(self.hover_end_clearance_m),
                              "stacked_uavs": [[a + 1, b + 1] for a, b in self.hover_stacked],
                              "warnings": self.hover_warnings[:20]}}


def _finite(x: float) -> float | None:
    return round(float(x), 3) if math.isfinite(x) else None


class _Tally:
    """Worst pair distance and obstacle clearance of one class of scenarios, and what broke."""

    def __init__(self):
        self.pair = (np.inf, {})
        self.clear = (np.inf, {})
        self.found: dict[tuple, tuple[float, str, float]] = {}  # key -> (distance, message, abort time)

    def pair_at(self, d: float, info: dict, limit: float, key: tuple, message) -> None:
        if d < self.pair[0]:
            self.pair = (d, info)
        if d < limit - 1e-6 and (key not in self.found or d < self.found[key][0]):
            self.found[key] = (d, message(), info["t_abort"])

    def clear_at(self, d: float, info: dict, limit: float, key: tuple, message) -> None:
        if d < self.clear[0]:
            self.clear = (d, info)
        if d < limit - 1e-6 and (key not in self.found or d < self.found[key][0]):
            self.found[key] = (d, message(), info["t_abort"])

    def messages(self) -> list[str]:
        return [msg for _, msg, _ in sorted(self.found.values())]

    def abort_times(self) -> tuple[float, ...]:
        """The plan times (s) of the aborts at which what broke is at its worst, each once, in order."""
        return tuple(sorted({t for _, _, t in self.found.values()}))


def prove_return(traj: Trajectories, m: Mission, heights=None, params: ReturnParams | None = None,
                 step_s: float = 1.0, brake_under_overheads: bool = True) -> ReturnProof:
    """Fly every return on paper (see the module doc) with RTL ``heights`` per slot (default:
    staggered by slot).  Violations name the pair or UAV, the abort time and the scenario; at most
    one per pair (or UAV and obstacle) and scenario, at its worst abort point.
    ``brake_under_overheads=False``: no brake windows (firmware without FS_GCS_ENABLE 7)."""
    if step_s <= 0:
        raise ValueError(f"step_s must be > 0, not {step_s}")
    N = traj.n_uavs
    traj = _memoised(traj)
    rp = params or ReturnParams.from_mission(m)
    heights = np.asarray(staggered_heights(m, N) if heights is None else heights, dtype=float)
    if heights.shape != (N,):
        raise ValueError(f"heights must give one RTL height per slot ({N}), got {heights.shape}")
    homes = traj.start_slots()[:, :2]
    c = m.constraints
    limit = 2 * c.r_q + m.execution.return_margin
    obstacle_limit = c.r_q + m.execution.return_margin
    site = m.site()
    covered = covered_times(traj, site, heights, obstacle_limit + COVER_MARGIN_M)
    brake = brake_windows(traj, site, heights, obstacle_limit, rp) if covered and brake_under_overheads else ()
    airborne_t = traj.t[(traj.pos[:, :, 2].min(axis=0) > 1.0)]
    t_first, t_last = (float(airborne_t[0]), float(airborne_t[-1])) if airborne_t.size else (0.0, 0.0)
    aborts = np.arange(t_first, t_last + 1e-9, step_s)
    proven, single, hover = _Tally(), _Tally(), _Tally()
    pairs = list(itertools.combinations(range(N), 2))
    pair_i = np.array([i for i, _ in pairs], dtype=int)
    pair_j = np.array([j for _, j in pairs], dtype=int)
    stacked: dict[tuple[int, int], tuple[float, tuple[int, int]]] = {}
    for t_a in aborts:
        flights = []
        for name, tracks in _scenarios(traj, m, float(t_a), rp, heights, homes, covered, brake):
            end = max(tr.end for tr in tracks.values())
            grid = np.arange(0.0, end + DT, DT)
            flights.append((name, grid, np.stack([tracks[n].sample(grid) for n in range(N)])))  # (N, G, 3)
        ups = [pos[:, :, 2] > AIRBORNE_M for _, _, pos in flights]
        # true surfaces, so a climb into a deck counts; inf where no closest can be
        near = _near_surfaces(site, flights, ups) if len(site) else None
        for f, ((name, grid, pos), up) in enumerate(zip(flights, ups)):
            if name == "failsafe" and in_windows(float(t_a), brake):
                _judge_hover_end(pos[:, -1, :], site, float(t_a), limit, obstacle_limit, hover, stacked)
            tally = single if name.startswith("lost-") else proven
            # every pair at once: (P, G) distances where both fly, each pair's closest sample
            both = up[pair_i] & up[pair_j]
            dists = np.where(both, np.linalg.norm(pos[pair_i] - pos[pair_j], axis=-1), np.inf)
            closest = dists.argmin(axis=1)
            flies = both.any(axis=1)
            for q, (i, j) in enumerate(pairs):
                if not flies[q]:
                    continue
                g = int(closest[q])
                dg = dists[q, g]
                info = {"uavs": [i + 1, j + 1], "t_abort": round(float(t_a), 2), "after_s": round(float(grid[g]), 2),
                        "scenario": name}
                tally.pair_at(float(dg), info, limit, ("pair", i, j, name),
                              lambda: f"return: UAV{i + 1} & UAV{j + 1} come {dg:.2f} m apart (limit 2*r_Q + "
                                      f"return_margin = {limit:.2f} m) {grid[g]:.1f} s after an abort at t = "
                                      f"{t_a:.1f} s ({_what(name)})")
            if near is None:
                continue
            for n in range(N):
                val, g, k = float(near[0][n, f]), int(near[1][n, f]), int(near[2][n, f])
                if not np.isfinite(val):
                    continue
                label = site.solids[k].label
                info = {"uav": n + 1, "obstacle": label, "t_abort": round(float(t_a), 2),
                        "after_s": round(float(grid[g]), 2), "scenario": name}
                tally.clear_at(val, info, obstacle_limit, ("obstacle", n, k, name),
                               lambda: f"return: UAV{n + 1} comes {val:.2f} m from obstacle {label!r} (limit r_Q + "
                                       f"return_margin = {obstacle_limit:.2f} m) {grid[g]:.1f} s after an abort at "
                                       f"t = {t_a:.1f} s ({_what(name)})" + _overhead_hint(site.solids[k], name))
    fs = failsafe_delays(heights, rp.fs_gcs_timeout, rp.fs_gcs_stagger)
    return ReturnProof(heights=tuple(float(h) for h in heights), fs_gcs_timeouts=tuple(float(t) for t in fs),
                       pair_limit_m=limit, obstacle_limit_m=obstacle_limit, worst_pair_m=proven.pair[0],
                       worst_pair=proven.pair[1], worst_clearance_m=proven.clear[0], worst_clearance=proven.clear[1],
                       single_link_worst_pair_m=single.pair[0], single_link_worst_clearance_m=single.clear[0],
                       abort_points=int(aborts.size), params=rp, covered=covered, brake_windows=brake, violations=proven.messages(),
                       warnings=single.messages(), violation_times=proven.abort_times(), hover_end_pair_m=hover.pair[0], hover_end_clearance_m=hover.clear[0],
                       hover_stacked=tuple(sorted(order for _, order in stacked.values())),
                       hover_warnings=hover.messages())


def _measured(G: int) -> np.ndarray:
    """The samples of a flight of G that :func:`_near_surfaces` measures first: every
    :data:`COARSE`-th and the last, in order."""
    c = np.arange(0, G, COARSE)
    return c if c[-1] == G - 1 else np.append(c, G - 1)


def _near_surfaces(site: SiteGeometry, flights: list, ups: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each UAV's closest approach to a surface over each of one abort point's paper flights,
    where it is up: (distance m, sample, solid), each (N, F) for F flights (inf, 0, 0 where it is
    never up); the first sample and solid of the smallest, as an argmin over all the samples and
    solids would give, measured at a fraction of them.

    A surface distance changes by at most the distance moved (it is a true Euclidean distance,
    :func:`planning.site.solid_distance`), so the closest approach to any solid between two samples
    measured with closest approaches D_a and D_b, b - a samples apart and at most L metres a
    sample between them, is at least (D_a + D_b - L (b - a)) / 2.  Every :data:`COARSE`-th sample (and each flight's
    last) is measured; a stretch between two is measured too when that bound does not exceed
    the closest approach measured so far on that flight.  One call for each step over all the
    flights, point by point (:meth:`SiteGeometry.surface_distance`): the values are the ones a
    call per flight gives."""
    pos = np.concatenate([f[2] for f in flights], axis=1)  # (N, Gt, 3)
    up = np.concatenate(ups, axis=1)                          # (N, Gt)
    N = up.shape[0]
    F = len(flights)
    sizes = [f[1].size for f in flights]
    starts = np.cumsum([0] + sizes[:-1])
    local = [_measured(G) for G in sizes]
    coarse = np.concatenate([s0 + c for s0, c in zip(starts, local)])
    flight_of = np.repeat(np.arange(F), sizes)                # (Gt,)
    sc = site.surface_distance(pos[:, coarse])                # (N, C, K)
    dc = sc.min(axis=-1)                                      # (N, C)
    # the stretches between two measured samples of a flight, all flights at once (a flight of one
    # sample has none): where each starts among the samples and among the measured ones, its length
    c_start = np.cumsum([0] + [c.size for c in local[:-1]])   # each flight's first measured one
    multi = [f for f in range(F) if local[f].size >= 2]
    rn = rg = np.zeros(0, dtype=int)
    if multi:
        s_first = np.concatenate([starts[f] + local[f][:-1] for f in multi])  # (S,) sample a stretch starts at
        s_coarse = np.concatenate([c_start[f] + np.arange(local[f].size - 1) for f in multi])  # (S,)
        s_len = np.concatenate([np.diff(local[f]) for f in multi])            # (S,) samples
        s_flight = np.concatenate([np.full(local[f].size - 1, f) for f in multi])
        moved2 = (np.diff(pos, axis=1) ** 2).sum(axis=-1)     # (N, Gt - 1) squared m a sample
        moved2[:, starts[1:] - 1] = 0.0  # no step from one flight's end to the next one's start
        step = np.sqrt(np.maximum.reduceat(moved2, s_first, axis=1)) + 1e-9  # (N, S) the most, per stretch
        best = np.minimum.reduceat(np.where(up[:, coarse], dc, np.inf), c_start, axis=1)  # (N, F)
        lower = (dc[:, s_coarse] + dc[:, s_coarse + 1] - step * s_len[None, :]) / 2.0  # (N, S)
        ok = lower <= best[:, s_flight] + 1e-9                # (N, S)
        # each sample's stretch: the one its COARSE block starts, the last one for the flight's end
        stretch = np.full(up.shape[1], -1)
        s0_of = np.cumsum([0] + [local[f].size - 1 for f in multi])
        for q, f in enumerate(multi):
            G = sizes[f]
            stretch[starts[f]:starts[f] + G] = s0_of[q] + np.minimum(np.arange(G) // COARSE, local[f].size - 2)
        need = np.where(stretch >= 0, ok[:, np.maximum(stretch, 0)], False)  # (N, Gt)
        need[:, coarse] = False
        need &= up
        rn, rg = np.nonzero(need)
    sr = site.surface_distance(pos[rn, rg]) if rn.size else np.zeros((0, len(site)))  # (M, K)
    # every measured sample where its UAV is up: (UAV, sample, its closest solid and distance)
    cn, cg = np.nonzero(up[:, coarse])
    rows_n = np.r_[cn, rn]
    rows_g = np.r_[coarse[cg], rg]
    rows = np.concatenate([sc[cn, cg], sr]) if rows_n.size else np.zeros((0, len(site)))
    k = rows.argmin(axis=1) if rows.size else np.zeros(0, dtype=int)
    v = rows[np.arange(rows_n.size), k]
    group = rows_n * F + flight_of[rows_g]
    order = np.lexsort((rows_g, v, group))  # by UAV and flight, then distance, then sample: the first
    first = order[np.unique(group[order], return_index=True)[1]]
    val = np.full((N, F), np.inf)
    g_out = np.zeros((N, F), dtype=int)
    k_out = np.zeros((N, F), dtype=int)
    gi = group[first]
    val.flat[gi] = v[first]
    g_out.flat[gi] = rows_g[first] - starts[flight_of[rows_g[first]]]
    k_out.flat[gi] = k[first]
    return val, g_out, k_out


def _judge_hover_end(points: np.ndarray, site: SiteGeometry, t_a: float, limit: float, obstacle_limit: float,
                     tally: "_Tally", stacked: dict) -> None:
    """Tally the hover's end (:func:`hover_end_check`) from the failsafe flight's hover points
    (N, 3) after a GCS lost at plan time t_a; ``stacked`` keeps, per pair within ``limit``, its
    closest hover and which of the two is the upper."""
    d, clear = hover_end_check(points, site)
    for i, j in itertools.combinations(range(len(points)), 2):
        h = float(d[i, j])
        hi, lo = (i, j) if points[i, 2] >= points[j, 2] else (j, i)
        if h < limit - 1e-6 and ((i, j) not in stacked or h < stacked[(i, j)][0]):
            stacked[(i, j)] = (h, (hi, lo))
        tally.pair_at(h, {"uavs": [i + 1, j + 1], "t_abort": round(t_a, 2), "scenario": "hover-end"}, limit,
                      ("hover-pair", i, j),
                      lambda: f"hover end: UAV{hi + 1} hovers {h:.2f} m (horizontally) from UAV{lo + 1}, "
                              f"{points[hi, 2] - points[lo, 2]:.1f} m above it, under the overhead after a GCS lost "
                              f"at t = {t_a:.1f} s (limit 2*r_Q + return_margin = {limit:.2f} m): the first whose "
                              "battery failsafe lands it (LAND) comes down through or onto the other; their pilots "
                              f"must take them before that, UAV{lo + 1} out from under UAV{hi + 1} sideways first")
    for n in range(len(points)):
        c = float(clear[n])
        if not math.isfinite(c):
            continue
        tally.clear_at(c, {"uav": n + 1, "t_abort": round(t_a, 2), "scenario": "hover-end"}, obstacle_limit,
                       ("hover-column", n),
                       lambda: f"hover end: UAV{n + 1}'s LAND from its hover after a GCS lost at t = {t_a:.1f} s "
                               f"comes {c:.2f} m from a solid below it (limit r_Q + return_margin = "
                               f"{obstacle_limit:.2f} m); its pilot must take it before its battery failsafe")


def _overhead_hint(solid, scenario: str) -> str:
    """What to change when a return meets an overhead: the GCS's own return flies on along the plan
    to clear it, a vehicle on its own failsafe climbs where its GUID_TIMEOUT run-on stopped it."""
    if not solid.overhead or scenario == "commanded":
        return ""
    return (f": {solid.label!r} is overhead (base {solid.base:g} m) and a vehicle on its own RTL climbs straight up "
            "from wherever its GUID_TIMEOUT run-on stopped it")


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
    percent), then the slot order.  Single-link warnings break ties before the battery does."""
    N = traj.n_uavs
    traj = _memoised(traj)  # one memo for every assignment's proof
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
        key = (not proof.feasible, len(proof.violations), -round(proof.worst_pair_m / 0.25), len(proof.warnings),
               -round(proof.single_link_worst_pair_m / 0.25), battery_cost, perm)
        if best_key is None or key < best_key:
            best, best_key = proof, key
    assert best is not None
    return best


__all__ = ["ReturnParams", "ReturnProof", "brake_point", "choose_return", "failsafe_delays", "hold_time",
           "hover_end_check", "lost_hold",
           "lost_offsets", "prove_return", "staggered_heights", "stop_distance"]
