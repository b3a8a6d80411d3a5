"""Per-UAV trajectories from a centroid plan (paper, Section III-C): P*_n = P*_F + R_IF ΔP_n.

Timeline (mission clock, seconds): the mission clock starts (t = 0) when the formation leaves its
start slots.  Before it, during ``takeoff`` (t < 0), every UAV climbs straight up from the
ground below its start slot.  The centroid then follows the planned path with a minimum-jerk
speed ramp (0 -> ground speed over ``speed_ramp_s``), constant path speed, and a ramp back to 0 at
the goal, after which the formation holds for ``HOLD_S`` seconds.

At each gap the offsets blend nominal -> shape over [t1, t2] (transforming), stay on the shape
over [t2, t3] (holding) and blend back over [t3, t4] (restoring), each blend a quintic
smoothstep in time, so positions, velocities and accelerations are continuous.  t1 is at the
approach waypoint A, t2/t3 ``transition_distance`` before/after the IWP, t4 at the departure
waypoint D.

Output: ENU metres, m/s, m/s^2 on a fixed-rate grid (``trajectory.rate_hz``), with t = 0 on a
sample.  Nothing here is tied to three UAVs.
"""

from __future__ import annotations

import numpy as np

from .formation import Shape
from .geometry import formation_to_enu, heading_frame, smoothstep5
from .mission import Mission
from .planner import CentroidPlan
from .problems import MissionError, MissionProblem
from .time_law import time_law
from .trajectory import HOLD, HOLDING, NOMINAL, RESTORING, TAKEOFF, TRANSFORMING, Trajectories, Transition

HOLD_S = 2.0
OVERSAMPLE = 4  # internal samples per output sample, for accurate finite differences
LAW_SPACING_M = 0.05  # m between the samples the time law is computed on
HEADING_BASE_M = 0.5  # m either side: the formation heads along the path's chord over this
LIMIT_SHARE = 0.98    # a UAV over this share of max_speed / max_accel slows the law there
SLOW_REACH_M = 1.0    # m either side of such a point where the law is slowed
SLOW_PASSES = 10      # at most this many slow-downs (each halves ṡ² there)


def build_trajectories(plan: CentroidPlan, *, rate_hz: float | None = None,
                       offsets: np.ndarray | None = None,
                       slow_stretches: tuple[tuple[float, float, float], ...] = ()) -> Trajectories:
    """Turn a centroid plan into timed per-UAV trajectories.

    ``offsets`` overrides the mission's nominal formation (used to scale to more UAVs; the
    plan's shapes are then re-derived by the caller).  ``slow_stretches``: (from, to, factor) stretches of
    the centroid's path (arc length, m) flown at most ``factor`` (in (0, 1]) of the speed the law
    would give there (:mod:`planning.repair` slows where the return proof binds).  Raises
    :class:`MissionError` when two gaps' reconfiguration windows overlap.
    """
    problem = plan.problem
    m: Mission = problem.mission
    layout = problem.layout
    rate = float(rate_hz or m.trajectory.rate_hz)
    dt = 1.0 / rate
    dtf = dt / OVERSAMPLE
    nominal = m.offsets if offsets is None else np.asarray(offsets, dtype=float)
    N = nominal.shape[0]

    spl = plan.spline()
    U = layout.knots[-1]
    u_d = np.linspace(0.0, U, max(2000, int(U / 0.05)))
    p_d = spl(u_d)
    s_d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p_d, axis=0), axis=1))])
    S = float(s_d[-1])
    c = m.constraints

    # the reconfiguration windows, in arc length: A, IWP - td, IWP + td, D of every gap
    s_knot = np.interp(layout.knots, u_d, s_d)
    td = m.reconfiguration.transition_distance
    windows = []
    for gp in layout.gaps:
        s_i = s_knot[gp.node_iwp]
        shape: Shape = gp.shape
        if offsets is not None:
            shape = Shape(shape.kind, nominal, shape.offsets, shape.angle, shape.scale, shape.reason)
        windows.append((gp, shape, (s_knot[gp.node_a], s_i - td, s_i + td, s_knot[gp.node_d])))
    for (ga, _, wa), (gb, _, wb) in zip(windows, windows[1:]):
        if wb[0] < wa[3]:
            raise MissionError(m.name, [MissionProblem(
                field="reconfiguration.approach_distance", value=m.reconfiguration.approach_distance,
                rule=f"the reshaping for gap {'-'.join(gb.labels)} would start ({wb[0]:.1f} m along the path) before "
                     f"gap {'-'.join(ga.labels)} is restored ({wa[3]:.1f} m); use shorter approach/departure "
                     "distances or move the gaps apart")])

    def heading_tangent(s_q: np.ndarray) -> np.ndarray:
        """The formation's forward direction (unsnormalised, (M, 2)) at arc lengths s_q: the chord
        of the centroid path over ±HEADING_BASE_M.  On a straight stretch it is the tangent; where
        the spline nearly stops and kinks (two waypoints close together), the tangent turns within
        centimetres and the formation would spin faster than the time law's grid resolves, while
        the chord turns over 2 HEADING_BASE_M."""
        lo = np.interp(np.clip(s_q - HEADING_BASE_M, 0.0, S), s_d, u_d)
        hi = np.interp(np.clip(s_q + HEADING_BASE_M, 0.0, S), s_d, u_d)
        return (spl(hi) - spl(lo))[:, :2]

    def geometry(s_q: np.ndarray):
        """Centroid, heading frame and formation offsets at arc lengths s_q: positions are
        functions of s alone (the blends too), so the time law can bound their derivatives."""
        u_q = np.interp(s_q, s_d, u_d)
        fwd_q, right_q = heading_frame(heading_tangent(s_q))
        off = np.broadcast_to(nominal, (s_q.size, N, 3)).copy()
        ph = np.full(s_q.size, NOMINAL)
        for _, shape, (sa, s2, s3, sd) in windows:
            sig = np.where(s_q < s3, smoothstep5((s_q - sa) / (s2 - sa)), 1.0 - smoothstep5((s_q - s3) / (sd - s3)))
            win = (s_q >= sa) & (s_q <= sd)
            off[win] = shape.blend(sig[win])
            ph = np.where((s_q >= sa) & (s_q < s2), TRANSFORMING, ph)
            ph = np.where((s_q >= s2) & (s_q < s3), HOLDING, ph)
            ph = np.where((s_q >= s3) & (s_q < sd), RESTORING, ph)
        return spl(u_q), fwd_q, right_q, off, ph

    # the time law: every UAV within max_speed / max_accel, the nominal speed where it fits
    s_g = np.linspace(0.0, S, max(400, int(np.ceil(S / LAW_SPACING_M)) + 1))
    cg, fg, rg, og, _ = geometry(s_g)
    p_g = cg[None] + formation_to_enu(og, fg, rg).transpose(1, 0, 2)
    d1 = np.gradient(p_g, s_g, axis=1, edge_order=2)
    d2 = np.gradient(d1, s_g, axis=1, edge_order=2)

    # take-off: every UAV climbs from the ground under its start slot to the slot
    start_centroid = spl(0.0)
    fwd0, right0 = heading_frame(heading_tangent(np.array([0.0])))
    slots0 = start_centroid[None] + formation_to_enu(nominal[None], fwd0, right0)[0]
    climb = float(np.max(slots0[:, 2]))
    T_to = np.ceil(1.875 * climb / m.trajectory.takeoff_speed / dt) * dt

    # The law bounds the derivatives it sees on its grid; a feature narrower than the grid (the
    # spline nearly stopping and kinking between two close waypoints) can still put a UAV over
    # its limits for an instant.  So the flown trajectory is measured as the checker measures it,
    # and wherever some UAV exceeds LIMIT_SHARE of a limit the law is slowed there (x = ṡ² halved
    # within SLOW_REACH_M) and rebuilt, up to SLOW_PASSES times.
    slow = np.ones(s_g.size)
    for a, b, factor in slow_stretches:
        if not 0.0 < factor <= 1.0:
            raise ValueError(f"a slow stretch's factor must be in (0, 1], not {factor}")
        slow[(s_g >= a) & (s_g <= b)] *= factor ** 2  # the law caps x = ṡ²
    reach = max(1, int(round(SLOW_REACH_M / (s_g[1] - s_g[0]))))
    for attempt in range(SLOW_PASSES + 1):
        law = time_law(s_g, d1, d2, v_nom=c.ground_speed, a_nom=c.ramp_accel,
                       v_max=c.max_speed, a_max=c.max_accel, x_scale=slow)
        T_path = law.duration_s
        t_f = np.arange(-round(T_to / dtf), round((T_path + HOLD_S) / dtf) + 1) * dtf
        path_mask = t_f >= 0.0
        s_t = law.s_at(np.clip(t_f, 0.0, T_path))
        centroid, fwd, right, offsets_f, phase = geometry(s_t)
        pos = centroid[None] + formation_to_enu(offsets_f, fwd, right).transpose(1, 0, 2)
        pre = ~path_mask
        if pre.any():
            frac = smoothstep5((t_f[pre] + T_to) / T_to)
            pos[:, pre, :2] = slots0[:, None, :2]
            pos[:, pre, 2] = slots0[:, None, 2] * frac[None]
            centroid[pre, :2] = start_centroid[:2]
            centroid[pre, 2] = start_centroid[2] * frac
        vel = np.gradient(pos, dtf, axis=1, edge_order=2)
        acc = np.gradient(vel, dtf, axis=1, edge_order=2)
        over = ((np.linalg.norm(acc, axis=-1) > LIMIT_SHARE * c.max_accel)
                | (np.linalg.norm(vel, axis=-1) > LIMIT_SHARE * c.max_speed)).any(axis=0)
        over &= path_mask & (t_f <= T_path)
        if not over.any() or attempt == SLOW_PASSES:
            break
        hit = np.zeros(s_g.size)
        hit[np.clip(np.searchsorted(s_g, s_t[over]), 0, s_g.size - 1)] = 1.0
        slow[np.convolve(hit, np.ones(2 * reach + 1), mode="same") > 0] *= 0.5

    phase = np.where(path_mask, phase, TAKEOFF)
    transitions: list[Transition] = []
    for gp, shape, win in windows:
        t1, t2, t3, t4 = (float(x) for x in law.t_at(np.array(win)))
        transitions.append(Transition(gap_index=gp.index, labels=gp.labels, shape=shape, t1=t1, t2=t2, t3=t3,
                                      t4=t4, inspect=gp.inspect))
    phase = np.where(t_f > T_path, HOLD, phase)

    # paper's Delta d_n / Delta V_n per transition window
    seg = np.linalg.norm(np.diff(pos, axis=1), axis=-1)
    seg_c = np.linalg.norm(np.diff(centroid, axis=0), axis=-1)
    for tr in transitions:
        for a, b, dname, vname in ((tr.t1, tr.t2, "delta_d_in", "delta_v_in"), (tr.t3, tr.t4, "delta_d_out", "delta_v_out")):
            w = (t_f[:-1] >= a) & (t_f[:-1] < b)
            dd = seg[:, w].sum(axis=1) - seg_c[w].sum()
            setattr(tr, dname, dd)
            setattr(tr, vname, dd / max(b - a, 1e-9))

    keep = slice(0, None, OVERSAMPLE)
    # t = 0 must land on an output sample: the fine grid starts at an integer number of dt before 0
    return Trajectories(t=np.round(t_f[keep], 9), phase=phase[keep], pos=pos[:, keep].copy(), vel=vel[:, keep].copy(),
                        acc=acc[:, keep].copy(), centroid=centroid[keep].copy(), offsets=offsets_f[keep].copy(),
                        transitions=transitions, rate_hz=rate, frame=m.frame, path_end_s=T_path)
