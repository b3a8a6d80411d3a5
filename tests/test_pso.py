import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planning.pso import angle_to_position, cartesian_pso, theta_pso


def sphere(x):
    return ((x - 0.3) ** 2).sum(axis=1)


def test_angle_mapping_hand_values():
    lo, hi = np.array([-2.0, 10.0]), np.array([4.0, 20.0])
    assert np.allclose(angle_to_position(np.array([-np.pi / 2, -np.pi / 2]), lo, hi), lo)
    assert np.allclose(angle_to_position(np.array([np.pi / 2, np.pi / 2]), lo, hi), hi)
    assert np.allclose(angle_to_position(np.zeros(2), lo, hi), [1.0, 15.0])
    # x = 1/2 [(xmax - xmin) sin(pi/6) + xmax + xmin] = 1/2 [6 * 0.5 + 2] = 2.5
    assert angle_to_position(np.array([np.pi / 6]), lo[:1], hi[:1])[0] == pytest.approx(2.5)


@given(theta=st.floats(-50, 50, allow_nan=False), lo=st.floats(-1e3, 1e3), width=st.floats(0, 1e3))
def test_position_stays_in_bounds_for_any_theta(theta, lo, width):
    x = angle_to_position(np.array([theta]), np.array([lo]), np.array([lo + width]))[0]
    assert lo - 1e-9 * max(1, abs(lo)) <= x <= lo + width + 1e-9 * max(1, abs(lo + width))


@pytest.mark.parametrize("opt", [theta_pso, cartesian_pso])
def test_minimises_sphere_and_history_is_monotone(opt):
    lo, hi = -np.ones(5), np.ones(5) * 2
    res = opt(sphere, lo, hi, particles=40, iterations=120, rng=np.random.default_rng(3))
    assert res.cost < 1e-3
    assert np.allclose(res.x, 0.3, atol=0.05)
    assert res.history.size == 121
    assert np.all(np.diff(res.history) <= 0)
    assert res.nfev == 40 * 121
    assert np.all(res.x >= lo) and np.all(res.x <= hi)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_deterministic_for_a_seed(seed):
    a = theta_pso(sphere, -np.ones(3), np.ones(3), particles=10, iterations=10, rng=np.random.default_rng(seed))
    b = theta_pso(sphere, -np.ones(3), np.ones(3), particles=10, iterations=10, rng=np.random.default_rng(seed))
    assert a.cost == b.cost and np.array_equal(a.x, b.x) and np.array_equal(a.history, b.history)


def test_global_rng_is_not_used():
    np.random.seed(0)
    before = np.random.get_state()[1].copy()
    theta_pso(sphere, -np.ones(2), np.ones(2), particles=5, iterations=3, rng=np.random.default_rng(1))
    assert np.array_equal(before, np.random.get_state()[1])


def test_callback_can_stop_the_run():
    seen = []

    def cb(state):
        seen.append(state.iteration)
        return state.iteration == 4

    res = theta_pso(sphere, -np.ones(2), np.ones(2), particles=6, iterations=50, rng=np.random.default_rng(0), callback=cb)
    assert seen == [1, 2, 3, 4]
    assert res.stopped_by_callback and res.nit == 4 and res.history.size == 5


def test_infinite_and_nan_costs_are_tolerated():
    def cost(x):
        c = sphere(x)
        c[x[:, 0] < 0] = np.inf
        c[x[:, 1] < -0.5] = np.nan
        return c

    res = theta_pso(cost, -np.ones(2), np.ones(2), particles=30, iterations=60, rng=np.random.default_rng(0))
    assert np.isfinite(res.cost) and res.x[0] >= 0


@pytest.mark.parametrize("kwargs, match", [
    ({"lower": [0, 0], "upper": [1]}, "one length"),
    ({"lower": [2.0], "upper": [1.0]}, "below"),
    ({"lower": [0.0], "upper": [np.inf]}, "finite"),
    ({"particles": 1}, "particles"),
    ({"iterations": 0}, "iterations"),
    ({"rng": 42}, "Generator"),
    ({"w": -1.0}, "w must"),
    ({"dtheta_max": 0.0}, "dtheta_max"),
    ({"dtheta_max": 2.0}, "dtheta_max"),
    ({"neighbourhood_growth": 0.0}, "neighbourhood_growth"),
    ({"neighbourhood_growth": 1.5}, "neighbourhood_growth"),
])
def test_eager_value_errors(kwargs, match):
    args = {"lower": [0.0], "upper": [1.0], "particles": 4, "iterations": 2, "rng": np.random.default_rng(0)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        theta_pso(sphere, args.pop("lower"), args.pop("upper"), **args)


def test_dtheta_max_bounds_every_step_of_every_particle():
    """With |Δθ| <= dtheta_max, after k iterations the best point lies within k dtheta_max (in
    angle) of the initial particle it came from: rebuild the initial swarm from the same seed."""
    lo, hi, n, d, k, cap = np.zeros(3), np.full(3, 10.0), 6, 3, 4, 1e-4
    res = theta_pso(sphere, lo, hi, particles=n, iterations=k, rng=np.random.default_rng(7), dtheta_max=cap)
    theta0 = np.arcsin(np.random.default_rng(7).uniform(-1.0, 1.0, size=(n, d)))
    best = np.arcsin(np.clip((2 * res.x - hi - lo) / (hi - lo), -1, 1))
    assert np.min(np.max(np.abs(theta0 - best), axis=1)) <= k * cap + 1e-12
    # and the paper's pi/2 lets the same run travel much further
    free = theta_pso(sphere, lo, hi, particles=n, iterations=k, rng=np.random.default_rng(7))
    far = np.arcsin(np.clip((2 * free.x - hi - lo) / (hi - lo), -1, 1))
    assert np.min(np.max(np.abs(theta0 - far), axis=1)) > 100 * k * cap


def test_ring_neighbourhood_hand_values():
    from planning.pso import neighbourhood_best, ring_radius

    costs = np.array([5.0, 1.0, 4.0, 3.0, 2.0, 6.0, 7.0, 8.0])
    # radius 1: each particle sees itself and the particles either side, round the ring
    assert neighbourhood_best(costs, 1).tolist() == [1, 1, 1, 4, 4, 4, 5, 0]
    assert neighbourhood_best(costs, 2).tolist() == [1, 1, 1, 1, 4, 4, 4, 1]
    assert neighbourhood_best(costs, 4).tolist() == [1] * 8  # the whole ring: the global best
    # 100 particles, 150 iterations, whole swarm from 0.85 x 150 = 127.5 on
    radii = [ring_radius(k, 100, 150, 0.85) for k in range(1, 151)]
    assert radii[0] == 1 and radii[63] == round(1 + 50 * (64 / 127.5) ** 2) == 14
    assert all(a <= b for a, b in zip(radii, radii[1:])) and radii[127] == 50 and radii[100] == 32
    assert ring_radius(1, 100, 150, None) == 50


def test_the_social_term_follows_the_neighbourhood_best():
    """Eq. 1 with w = c1 = 0: every particle's first step goes c2 r2 of the way to the best of its
    ring neighbourhood (radius 1 at the first iteration), not to the swarm's best; rebuilt from the
    seed and compared with the points the cost was asked for."""
    seen = []

    def recording(x):
        seen.append(x.copy())
        return sphere(x)

    lo, hi, n, d, c2 = np.full(2, -1.0), np.full(2, 1.0), 10, 2, 1.2
    theta_pso(recording, lo, hi, particles=n, iterations=20, rng=np.random.default_rng(3), w=0.0, c1=0.0, c2=c2,
              dtheta_max=1.5, neighbourhood_growth=1.0)
    rng = np.random.default_rng(3)
    theta0 = np.arcsin(rng.uniform(-1.0, 1.0, size=(n, d)))
    rng.uniform(-np.pi / 2, np.pi / 2, size=(n, d))  # the initial increments (w = 0 forgets them)
    rng.random((n, d))  # r1
    r2 = rng.random((n, d))
    cost0 = sphere(np.sin(theta0))
    nb = [min((i - 1) % n, i, (i + 1) % n, key=lambda j: cost0[j]) for i in range(n)]
    step = np.clip(c2 * r2 * (theta0[nb] - theta0), -1.5, 1.5)
    expect = np.sin(np.clip(theta0 + step, -np.pi / 2, np.pi / 2))
    assert np.allclose(seen[1], expect, rtol=0, atol=1e-12)
    assert len(set(nb)) > 1  # the neighbourhoods' bests differ: a global best would not give this


def test_cost_with_wrong_shape_is_an_error():
    with pytest.raises(ValueError, match="shape"):
        theta_pso(lambda x: x, [0.0, 0.0], [1.0, 1.0], particles=3, iterations=1, rng=np.random.default_rng(0))


def test_spso_baseline_decodes_onto_the_layout_and_is_reproducible():
    from pathlib import Path

    from planning.mission_files import load_mission
    from planning.planner import build_problem
    from planning.spso import SphericalEncoding, spso

    m = load_mission(Path(__file__).resolve().parents[1] / "missions" / "bridge-rotation.yaml")
    pr = build_problem(m)
    enc = SphericalEncoding(pr.layout, pr.box, pr.z_band)
    lay = pr.layout
    assert enc.lower.size == 3 * lay.free_nodes.size + lay.gap_nodes.shape[0]
    y = np.random.default_rng(3).uniform(enc.lower, enc.upper, size=(20, enc.lower.size))
    nodes = enc.nodes(y)
    fixed = np.setdiff1d(np.arange(lay.nodes_fixed.shape[0]), lay.free_nodes)
    assert np.allclose(nodes[:, fixed, :2], lay.nodes_fixed[fixed, :2])  # start, A, IWP, D, goal stay
    e0, e1, n0, n1 = pr.box
    free = nodes[:, lay.free_nodes]
    assert free[..., 0].min() >= e0 and free[..., 0].max() <= e1 and free[..., 1].min() >= n0 and free[..., 1].max() <= n1
    assert free[..., 2].min() >= pr.z_band[0] - 1e-9 and free[..., 2].max() <= pr.z_band[1] + 1e-9
    a, na = spso(pr.cost_of_nodes, enc, particles=20, iterations=10, rng=np.random.default_rng(5))
    b, nb = spso(pr.cost_of_nodes, enc, particles=20, iterations=10, rng=np.random.default_rng(5), bounded=True)
    # the same run whether or not the cost may stop at the personal bests
    assert a.cost == b.cost and np.array_equal(na, nb) and np.array_equal(a.history, b.history) and a.nfev == 20 * 11
    assert np.all(np.diff(a.history) <= 0) and a.cost == pytest.approx(pr.cost_of_nodes(na[None])[0])


def test_centre_start_puts_particle_zero_at_the_centre_and_leaves_the_rest():
    """``centre_start``: the first swarm's particle 0 is the box's centre (theta = 0), every other
    particle is the random draw it would have been (the same numbers drawn)."""
    lo, hi, n = np.array([-4.0, 0.0, 10.0]), np.array([2.0, 1.0, 30.0]), 6
    firsts = {}
    for centre in (False, True):
        seen = []

        def recording(x, seen=seen):
            seen.append(x.copy())
            return sphere(x)

        theta_pso(recording, lo, hi, particles=n, iterations=1, rng=np.random.default_rng(5), centre_start=centre)
        firsts[centre] = seen[0]
    assert np.array_equal(firsts[True][0], (lo + hi) / 2)
    assert not np.allclose(firsts[False][0], (lo + hi) / 2)
    assert np.array_equal(firsts[True][1:], firsts[False][1:])


def test_the_mission_planner_starts_one_particle_on_the_straight_path():
    """A shipped mission's θ-PSO (``planner.centre_particle``, on by default) evaluates the straight
    path first: the along-deck mission, a straight line between start and goal with nothing in
    the way, has it as its optimum, J = its length exactly."""
    from planning.mission_files import load_mission
    from planning.planner import plan_path

    from .conftest import MISSIONS

    m = load_mission(MISSIONS / "bridge-deck.yaml")
    straight = float(np.linalg.norm(np.subtract(
        [m.goal.east, m.goal.north, m.goal.up], [m.start.east, m.start.north, m.start.up])))
    plan = plan_path(m, seed=3)
    assert plan.cost == pytest.approx(straight, abs=1e-9)
    off = plan_path(m.model_copy(update={"planner": m.planner.model_copy(update={"centre_particle": False})}), seed=3)
    assert off.cost > straight + 1e-6  # all random: the swarm only comes near it
