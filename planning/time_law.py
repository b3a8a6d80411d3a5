"""The time law along the centroid path: how fast the formation flies where (issue 11, point 2).

Every UAV's position is a function of the centroid's arc length s (metres): p_n(s) = c(s) +
R(ψ(s)) ΔP_n(s), the reconfiguration blends being functions of s too.  With the path speed
ṡ(t) and x = ṡ², each UAV's velocity and acceleration are

    v_n = p_n'(s) ṡ,        a_n = p_n''(s) x + p_n'(s) s̈,        s̈ = x'(s) / 2,

so the limits |v_n| ≤ max_speed and |a_n| ≤ max_accel are limits on x and x' at each s (the
outer UAV of a turning formation has the larger |p_n'|; a tight turn the larger |p_n''|).  By
the triangle inequality |a_n| ≤ |p_n''| x + |p_n'| |s̈|, so it is enough that

    x ≤ x_cap(s) = min(V², (f·max_speed / |p_n'|)², γ f·max_accel / |p_n''|)   for every n,
    |s̈| ≤ min(A, (f·max_accel − |p_n''| x) / |p_n'|)                            for every n,

with V the mission's ground speed, A = V / speed_ramp_s the centroid's own acceleration (the
paper's ramp: 0 → V in speed_ramp_s, the same time lost as the minimum-jerk ramp it replaces),
f < 1 a fill factor and γ the share of the acceleration budget a turn may take (the rest is
left for slowing into and speeding out of it).

The method is the classic forward/backward pass over speed limits (the "phase-plane" method of
time-optimal path parametrisation, Bobrow et al. 1985, with the conservative decoupling
above): from rest at the start, accelerate as hard as allowed, never above x_cap; then from rest
at the goal, backwards, the same; the law is the smaller of the two.  It is chosen over a full
TOPP (e.g. TOPP-RA) because its bounds hold by construction for any path, it needs no solver
and runs in a few milliseconds, and the nominal speed is flown wherever the limits allow it,
which is all the missions need; it is not time-optimal in the turns (the decoupling gives away
some of the budget).  Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FILL = 0.95       # f: the law keeps every UAV within 95 % of max_speed and max_accel
TURN_SHARE = 0.7  # γ: the share of the acceleration budget a turn may use at its cruise speed


@dataclass(frozen=True)
class TimeLaw:
    """The centroid's path speed over arc length: ``s`` (M,) metres, ``speed`` (M,) m/s and
    ``t`` (M,) seconds from the start at each s."""

    s: np.ndarray
    speed: np.ndarray
    t: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    def s_at(self, t) -> np.ndarray:
        """Arc length (m) at times ``t`` (s), clipped to the path: between two samples the path
        acceleration is constant (as the passes made it), so s(t) is piecewise quadratic and
        the speed continuous."""
        t = np.clip(np.asarray(t, dtype=float), self.t[0], self.t[-1])
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        tau = t - self.t[i]
        v0, v1 = self.speed[i], self.speed[i + 1]
        a = (v1 - v0) / np.maximum(self.t[i + 1] - self.t[i], 1e-12)
        return np.minimum(self.s[i] + v0 * tau + 0.5 * a * tau * tau, self.s[i + 1])

    def t_at(self, s) -> np.ndarray:
        """Time (s) at arc lengths ``s`` (m)."""
        return np.interp(np.asarray(s, dtype=float), self.s, self.t)


def time_law(s: np.ndarray, dp_ds: np.ndarray, d2p_ds2: np.ndarray, *, v_nom: float, a_nom: float,
             v_max: float, a_max: float, fill: float = FILL, turn_share: float = TURN_SHARE,
             x_scale: np.ndarray | None = None) -> TimeLaw:
    """The fastest law within the limits (see the module's doc), from rest to rest.

    ``s``: (M,) increasing arc lengths (m); ``dp_ds``, ``d2p_ds2``: (N, M, 3) first and second
    derivatives of every UAV's position with respect to s (ENU, m/m and 1/m); ``v_nom``, ``a_nom``:
    the centroid's own cruise speed (m/s) and acceleration (m/s²); ``v_max``, ``a_max``: every
    UAV's limits; ``x_scale`` (M,) in (0, 1], a further factor on the cap of ṡ² at each sample
    (where the caller wants it slower).  Raises ValueError on inputs that cannot make a law."""
    s = np.asarray(s, dtype=float)
    if s.ndim != 1 or s.size < 2 or np.any(np.diff(s) <= 0):
        raise ValueError("s must be at least two increasing arc lengths")
    if min(v_nom, a_nom, v_max, a_max) <= 0:
        raise ValueError("speeds and accelerations must be positive")
    d1 = np.linalg.norm(np.asarray(dp_ds, dtype=float), axis=-1)      # (N, M)
    d2 = np.linalg.norm(np.asarray(d2p_ds2, dtype=float), axis=-1)    # (N, M)
    if d1.shape != (d1.shape[0], s.size) or d2.shape != d1.shape:
        raise ValueError("dp_ds and d2p_ds2 must be (N, M, 3) with M = len(s)")
    vm, am = fill * v_max, fill * a_max
    d1 = np.maximum(d1, 1e-9)
    with np.errstate(divide="ignore"):
        x_cap = np.minimum.reduce([np.full(s.size, v_nom ** 2), np.min((vm / d1) ** 2, axis=0),
                                   np.min(np.where(d2 > 1e-12, turn_share * am / d2, np.inf), axis=0)])
    if x_scale is not None:
        x_scale = np.asarray(x_scale, dtype=float)
        if x_scale.shape != s.shape or np.any(x_scale <= 0) or np.any(x_scale > 1):
            raise ValueError("x_scale must be (M,) factors in (0, 1]")
        x_cap = x_cap * x_scale
    ds = np.diff(s)

    def accel(i: int, x: float) -> float:
        """Largest |s̈| (m/s²) at sample i when x = ṡ² there."""
        room = np.min((am - d2[:, i] * x) / d1[:, i])
        return max(0.0, min(a_nom, float(room)))

    fwd = np.empty(s.size)
    fwd[0] = 0.0
    for i in range(s.size - 1):
        fwd[i + 1] = min(x_cap[i + 1], fwd[i] + 2.0 * ds[i] * accel(i, fwd[i]))
    x = np.empty(s.size)
    x[-1] = 0.0
    for i in range(s.size - 1, 0, -1):
        x[i - 1] = min(fwd[i - 1], x[i] + 2.0 * ds[i - 1] * accel(i, x[i]))
    speed = np.sqrt(np.maximum(x, 0.0))
    mean = 0.5 * (speed[1:] + speed[:-1])
    if np.any(mean <= 0):
        raise ValueError("the law stalls: some stretch of the path admits no speed at all")
    t = np.concatenate([[0.0], np.cumsum(ds / mean)])
    return TimeLaw(s=s, speed=speed, t=t)
