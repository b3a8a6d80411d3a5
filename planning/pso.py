"""Particle swarm optimisers: the angle-encoded theta-PSO of the paper (Eq. 1) and a standard
Cartesian PSO used as its baseline.

Both are generic box-constrained minimisers with the same front:
``cost`` maps an (n, d) array of candidates to (n,) costs (``+inf`` allowed); the swarm is
evaluated in one call per iteration, so the hot path has no Python loop over particles.
Randomness comes only from the ``rng`` :class:`numpy.random.Generator` passed in.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

CostFn = Callable[[np.ndarray], np.ndarray]

HALF_PI = np.pi / 2


@dataclass
class PSOState:
    """What a callback sees after each iteration (iteration counts from 1)."""

    iteration: int
    best_x: np.ndarray
    best_cost: float
    nfev: int


@dataclass
class PSOResult:
    """Outcome of a PSO run: best point, its cost and the per-iteration best-cost history.

    ``history[k]`` is the global best cost after iteration k (``history[0]`` after the initial
    swarm).  ``stopped_by_callback`` tells whether a callback ended the run early.
    """

    x: np.ndarray
    cost: float
    history: np.ndarray
    nit: int
    nfev: int
    stopped_by_callback: bool = False
    message: str = ""
    extra: dict = field(default_factory=dict)


def _check_args(lower, upper, particles, iterations, rng, w, c1, c2):
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if lower.ndim != 1 or upper.shape != lower.shape or lower.size == 0:
        raise ValueError(f"lower and upper must be 1-D arrays of one length, got shapes {lower.shape} and {upper.shape}")
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ValueError("lower and upper must be finite")
    if np.any(upper < lower):
        bad = int(np.flatnonzero(upper < lower)[0])
        raise ValueError(f"upper[{bad}] = {upper[bad]} is below lower[{bad}] = {lower[bad]}")
    if int(particles) != particles or particles < 2:
        raise ValueError(f"particles must be an integer >= 2, got {particles!r}")
    if int(iterations) != iterations or iterations < 1:
        raise ValueError(f"iterations must be an integer >= 1, got {iterations!r}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    for name, v in (("w", w), ("c1", c1), ("c2", c2)):
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    return lower, upper, int(particles), int(iterations)


def _evaluate(cost: CostFn, x: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
    c = np.asarray(cost(x) if bound is None else cost(x, bound), dtype=float)
    if c.shape != (x.shape[0],):
        raise ValueError(f"cost must return an array of shape ({x.shape[0]},), got {c.shape}")
    # NaN would poison every comparison: treat it as the worst cost.
    return np.where(np.isnan(c), np.inf, c)


def angle_to_position(theta: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Eq. 1, third line: x = 1/2 [(x_max - x_min) sin(theta) + x_max + x_min].

    Maps any theta to [lower, upper] (the bounds are reached at theta = -pi/2 and +pi/2)."""
    x = np.sin(theta)
    x *= upper - lower
    x += upper
    x += lower
    x *= 0.5
    return x


def ring_radius(k: int, n: int, iterations: int, growth: float | None) -> int:
    """The ring neighbourhood's radius at iteration k (from 1) of a swarm of n: it grows as
    1 + floor(n / 2) (k / (growth K))^2 from the two nearest neighbours (k = 1) to the whole
    swarm at k = growth K and after; ``growth`` None: the whole swarm throughout."""
    if growth is None:
        return n // 2
    return min(n // 2, int(round(1 + (n // 2) * min(1.0, k / (growth * iterations)) ** 2)))


def neighbourhood_best(pbest_cost: np.ndarray, radius: int) -> np.ndarray:
    """For each particle i of a ring (indices mod n), the index of the lowest personal-best cost
    among particles i - radius .. i + radius; the swarm's best for everyone once the ring
    covers the swarm (radius >= n / 2)."""
    n = pbest_cost.size
    if 2 * radius + 1 >= n:
        return np.full(n, int(np.argmin(pbest_cost)))
    idx = _ring(n, radius)
    return idx[np.arange(n), np.argmin(pbest_cost[idx], axis=1)]


@functools.lru_cache(maxsize=256)
def _ring(n: int, radius: int) -> np.ndarray:
    """(n, 2 radius + 1): row i holds i - radius .. i + radius mod n (read-only)."""
    idx = (np.arange(n)[:, None] + np.arange(-radius, radius + 1)[None, :]) % n
    idx.flags.writeable = False
    return idx


Move = Callable[[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int], tuple[np.ndarray, np.ndarray]]


def run_swarm(cost: CostFn, decode: Callable[[np.ndarray], np.ndarray], pos: np.ndarray, vel: np.ndarray,
              move: Move, *, iterations: int, bounded: bool = False,
              callback: Callable[[PSOState], bool | None] | None = None) -> tuple[PSOResult, np.ndarray]:
    """The loop every swarm here shares (theta-PSO, the Cartesian PSO, SPSO), as scipy.optimize's
    solvers share their front: evaluate the swarm, keep each particle's personal best, the
    history and the callback; the optimiser's own part is ``move``.

    ``pos`` (n, d) are the particles in the optimiser's own coordinates (angles, or the box
    itself), ``vel`` their increments; ``decode(pos)`` gives the points of the box to evaluate
    (one or many).  ``move(k, pos, vel, pbest_pos, pbest_cost, g)`` is iteration k's update (k
    from 1; ``g`` the index of the swarm's best so far) and returns the new ``(pos, vel)``.
    ``bounded`` and ``callback`` as in :func:`theta_pso`.  Returns the result (its ``x`` decoded)
    and the best particle in the optimiser's coordinates."""
    n = pos.shape[0]
    c = _evaluate(cost, decode(pos))
    pbest_pos, pbest_cost = pos.copy(), c.copy()
    g = int(np.argmin(pbest_cost))
    history = [pbest_cost[g]]
    nfev, stopped, it = n, False, 0
    for it in range(1, iterations + 1):
        pos, vel = move(it, pos, vel, pbest_pos, pbest_cost, g)
        c = _evaluate(cost, decode(pos), pbest_cost if bounded else None)
        nfev += n
        better = c < pbest_cost
        pbest_pos[better] = pos[better]
        pbest_cost[better] = c[better]
        g = int(np.argmin(pbest_cost))
        history.append(pbest_cost[g])
        if callback is not None and callback(PSOState(it, np.array(decode(pbest_pos[g])), float(pbest_cost[g]), nfev)):
            stopped = True
            break
    best = pbest_pos[g].copy()
    return PSOResult(x=np.array(decode(best)), cost=float(pbest_cost[g]), history=np.asarray(history), nit=it,
                     nfev=nfev, stopped_by_callback=stopped,
                     message="stopped by callback" if stopped else "maximum number of iterations reached"), best


def theta_pso(cost: CostFn, lower, upper, *, particles: int = 100, iterations: int = 150,
              rng: np.random.Generator, w: float = 0.6, c1: float = 2.0, c2: float = 1.5,
              w_end: float | None = 0.1, dtheta_max: float = HALF_PI, neighbourhood_growth: float | None = None,
              centre_start: bool = False, bounded: bool = False, callback: Callable[[PSOState], bool | None] | None = None) -> PSOResult:
    """Minimise ``cost`` over the box [lower, upper] with the angle-encoded PSO (Eq. 1).

    Each particle is a phase-angle vector theta in [-pi/2, pi/2]^d with increment Delta theta in
    [-dtheta_max, dtheta_max]^d (both clamped after every update; the paper's bound is pi/2, the
    default here, and a smaller one is the velocity limit a Cartesian PSO has).  The update is

        Delta theta <- w Delta theta + c1 r1 (lambda_i - theta) + c2 r2 (lambda_g - theta)
        theta       <- theta + Delta theta
        x           =  1/2 [(x_max - x_min) sin theta + x_max + x_min]

    The initial swarm is a random path: positions uniform in the box (so theta = arcsin(2u - 1)),
    increments uniform in [-pi/2, pi/2]; r1, r2 uniform in [0, 1), drawn independently per
    particle, dimension and iteration
    (the paper prints r_1 twice; the second is r_2).  lambda_i / lambda_g are the personal /
    global best angles.  The inertia weight falls linearly from ``w`` to ``w_end`` over the run
    (``w_end=None`` keeps it constant).

    ``neighbourhood_growth`` (None: the paper's global best throughout) makes lambda_g the best
    personal best of the particle's ring neighbourhood, which grows from its two nearest
    neighbours to the whole swarm by iteration ``neighbourhood_growth`` x ``iterations``
    (:func:`ring_radius`; Suganthan's growing neighbourhood, 1999).  Eq. 1 is unchanged; until
    the ring covers the swarm, parts of it explore other basins instead of all following the
    first good one.  The result is always the swarm's best.

    ``centre_start``: particle 0 starts at theta = 0, the centre of the box (for a path layout,
    every leg straight: :func:`planning.path.build_layout`), instead of its random draw; the
    numbers drawn are the same, so every other particle starts where it would have.

    ``bounded``: after the first swarm, call ``cost(x, bound)`` with ``bound`` the particles'
    personal-best costs (n,).  The run only asks whether a particle beat its personal best, so
    the cost may return, for a particle that did not, any value >= its bound instead of its cost
    (and skip the work: :meth:`planning.planner.PlanningProblem.cost`); the run is then the same.

    ``callback(state)`` runs after every iteration; returning True stops the run.  Returns a
    :class:`PSOResult`; ``history`` has iterations + 1 entries.
    """
    lower, upper, n, iters = _check_args(lower, upper, particles, iterations, rng, w, c1, c2)
    if not (np.isfinite(dtheta_max) and 0 < dtheta_max <= HALF_PI):
        raise ValueError(f"dtheta_max must be in (0, pi/2] rad, got {dtheta_max!r}")
    if neighbourhood_growth is not None and not (np.isfinite(neighbourhood_growth) and 0 < neighbourhood_growth <= 1):
        raise ValueError(f"neighbourhood_growth must be in (0, 1] (a share of the iterations) or None, "
                         f"got {neighbourhood_growth!r}")
    if w_end is not None and (not np.isfinite(w_end) or w_end < 0):
        raise ValueError(f"w_end must be a finite number >= 0 or None, got {w_end!r}")
    w_of = (lambda k: w) if w_end is None else (lambda k: w + (w_end - w) * (k - 1) / max(iters - 1, 1))
    d = lower.size
    # the algorithm's "random path connecting start and target": positions uniform in the box,
    # their angles theta = arcsin(2u - 1) in [-pi/2, pi/2] (uniform angles would crowd the swarm
    # against the walls, where sin is flat: the arcsine density)
    theta = np.arcsin(rng.uniform(-1.0, 1.0, size=(n, d)))
    dtheta = rng.uniform(-HALF_PI, HALF_PI, size=(n, d))
    if centre_start:
        theta[0] = 0.0

    def move(it, theta, dtheta, pbest_theta, pbest_cost, g):
        r1, r2 = rng.random((2, n, d))  # the same numbers as two draws of (n, d) in turn
        social = pbest_theta[neighbourhood_best(pbest_cost, ring_radius(it, n, iters, neighbourhood_growth))]
        # dtheta = w dtheta + c1 r1 (lambda_i - theta) + c2 r2 (lambda_g - theta), in place
        dtheta *= w_of(it)
        r1 *= c1
        r1 *= pbest_theta - theta
        dtheta += r1
        r2 *= c2
        social -= theta
        r2 *= social
        dtheta += r2
        np.maximum(dtheta, -dtheta_max, out=dtheta)
        np.minimum(dtheta, dtheta_max, out=dtheta)
        theta = theta + dtheta
        np.maximum(theta, -HALF_PI, out=theta)
        np.minimum(theta, HALF_PI, out=theta)
        return theta, dtheta

    return run_swarm(cost, lambda t: angle_to_position(t, lower, upper), theta, dtheta, move, iterations=iters,
                     bounded=bounded, callback=callback)[0]


def cartesian_pso(cost: CostFn, lower, upper, *, particles: int = 100, iterations: int = 150,
                  rng: np.random.Generator, w: float = 0.7298, c1: float = 1.49618, c2: float = 1.49618,
                  vmax_fraction: float = 0.2, bounded: bool = False,
                  callback: Callable[[PSOState], bool | None] | None = None) -> PSOResult:
    """Standard (Cartesian-encoded) global-best PSO on the same box, the paper's baseline.

    Velocities are clamped to ``vmax_fraction`` of each dimension's range and positions are
    clipped to the bounds (a particle hitting a wall loses that velocity component).  r1, r2 are
    drawn per particle and dimension, the usual choice.  ``bounded`` as in :func:`theta_pso`.
    Same result type as :func:`theta_pso`.
    """
    lower, upper, n, iters = _check_args(lower, upper, particles, iterations, rng, w, c1, c2)
    d = lower.size
    span = upper - lower
    vmax = vmax_fraction * span
    x = rng.uniform(lower, upper, size=(n, d))
    v = rng.uniform(-vmax, vmax, size=(n, d))

    def move(it, x, v, pbest_x, pbest_cost, g):
        r1 = rng.random((n, d))
        r2 = rng.random((n, d))
        v = w * v + c1 * r1 * (pbest_x - x) + c2 * r2 * (pbest_x[g] - x)
        np.clip(v, -vmax, vmax, out=v)
        x = x + v
        hit = (x < lower) | (x > upper)
        v[hit] = 0.0
        np.clip(x, lower, upper, out=x)
        return x, v

    return run_swarm(cost, lambda x: x, x, v, move, iterations=iters, bounded=bounded, callback=callback)[0]
