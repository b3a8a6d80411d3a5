import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planning.costs import altitude_cost, iwp_attraction, obstacle_violation, path_length, total_cost
from planning.geometry import centre_distance, surface_distance


def paths(*pts):
    return np.array([pts], dtype=float)


def test_j1_hand_computed():
    p = paths((0, 0, 0), (3, 4, 0), (3, 4, 12))
    assert path_length(p)[0] == pytest.approx(5 + 12)


def test_j2_hand_computed():
    # one segment whose midpoint is (0, 1, 5); one obstacle at the origin, r^S = 4:
    # max(1 - 1/4, 0) / (L K) = 0.75 / (1 * 1)
    obs = np.array([[0.0, 0.0, 0.5, 10.0]])
    p = paths((-1, 1, 5), (1, 1, 5))
    assert obstacle_violation(p, obs, np.array([[4.0]]))[0] == pytest.approx(0.75)
    # two obstacles, the second far away: the mean over K halves it
    obs2 = np.vstack([obs, [[100.0, 100.0, 0.5, 10.0]]])
    assert obstacle_violation(p, obs2, np.array([[4.0, 4.0]]))[0] == pytest.approx(0.375)
    # above the cylinder's top the distance grows: midpoint 3 m above a 2 m-high pole
    short = np.array([[0.0, 1.0, 0.5, 2.0]])
    # d = r + sqrt(max(h - r, 0)^2 + over^2) = 0.5 + 3 = 3.5 -> 1 - 3.5/4 = 0.125
    assert obstacle_violation(p, short, np.array([[4.0]]))[0] == pytest.approx(0.125)


def test_cylinder_distance_beside_and_above():
    obs = np.array([[0.0, 0.0, 1.0, 10.0]])
    pts = np.array([[3.0, 4.0, 5.0], [3.0, 4.0, 13.0], [0.0, 0.0, 12.0]])
    d = centre_distance(pts, obs)[:, 0]
    assert d[0] == pytest.approx(5.0)
    assert d[1] == pytest.approx(1.0 + np.hypot(4.0, 3.0))
    assert surface_distance(pts, obs)[2, 0] == pytest.approx(2.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(1, 20)), min_size=2, max_size=8),
       st.floats(0.2, 6.0))
def test_j2_zero_exactly_when_all_midpoints_clear(pts, rs):
    p = np.array([pts], dtype=float)
    obs = np.array([[0.0, 0.0, 0.1, 30.0], [5.0, -3.0, 0.3, 30.0]])
    j2 = obstacle_violation(p, obs, np.full((1, 2), rs))[0]
    mid = 0.5 * (p[0, 1:] + p[0, :-1])
    clear = np.all(centre_distance(mid, obs) >= rs)
    assert (j2 == 0.0) == clear
    assert j2 >= 0.0


def test_j2_matches_the_dense_formula_on_random_swarms():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 30, size=(50, 40, 3))
    obs = np.column_stack([rng.uniform(0, 30, (6, 2)), rng.uniform(0.1, 2, 6), rng.uniform(5, 40, 6)])
    sr = rng.uniform(2, 8, size=(39, 6))
    mid = 0.5 * (p[:, 1:] + p[:, :-1])
    dense = np.maximum(1 - centre_distance(mid, obs) / sr, 0).mean(axis=(1, 2))
    assert np.allclose(obstacle_violation(p, obs, sr), dense, rtol=1e-12, atol=1e-15)


def test_j3_band_and_ground():
    inside = paths((0, 0, 8), (1, 0, 8))
    high = paths((0, 0, 16), (1, 0, 18))   # midpoint 17 -> 2 over z_max 15
    low = paths((0, 0, 5), (1, 0, 5))      # 2 under z_min 7
    ground = paths((0, 0, 0), (1, 0, 0))
    assert altitude_cost(inside, 7, 15)[0] == 0
    assert altitude_cost(high, 7, 15)[0] == pytest.approx(2)
    assert altitude_cost(low, 7, 15)[0] == pytest.approx(2)
    assert altitude_cost(ground, 7, 15)[0] == np.inf
    assert altitude_cost(paths((0, 0, 0.5), (1, 0, -0.5)), 7, 15)[0] == np.inf  # midpoint at 0


def test_jr_hand_computed():
    p = paths((0, 0, 10), (3, 4, 10), (6, 8, 10))
    iwps = np.array([[0.0, 0.0], [6.0, 8.0]])
    # nodes 1..L: (3,4): 5 and 5; (6,8): 10 and 0 -> (5+5+10+0) / (L=2 * M=2) = 5
    assert iwp_attraction(p, iwps)[0] == pytest.approx(5.0)
    assert iwp_attraction(p, np.zeros((0, 2)))[0] == 0.0


def test_total_cost_weights_and_zero_weight_on_inf():
    terms = {"J1": np.array([10.0]), "J2": np.array([0.1]), "J3": np.array([np.inf]), "JR": np.array([2.0])}
    assert total_cost(terms, (1.0, 100.0, 0.0), 0.5)[0] == pytest.approx(10 + 10 + 1)
    assert total_cost(terms, (1.0, 1.0, 1.0), 1.0)[0] == np.inf


def test_jr_is_the_mean_along_the_path_however_the_nodes_lie():
    iwps = np.array([[10.0, 5.0]])
    even = paths(*[(x, 0.0, 10.0) for x in np.linspace(0, 10, 41)])
    bunched = paths(*[(10 * u ** 3, 0.0, 10.0) for u in np.linspace(0, 1, 41)])  # nodes crowd the start
    # the mean distance from the segment y = 0, 0 <= x <= 10 to (10, 5), by quadrature
    xs = np.linspace(0, 10, 200001)
    exact = float(np.mean(np.hypot(xs - 10, 5)))
    assert iwp_attraction(even, iwps)[0] == pytest.approx(exact, rel=1e-3)
    assert iwp_attraction(bunched, iwps)[0] == pytest.approx(exact, rel=5e-3)


def test_jt_charges_a_hairpin_what_flying_it_slowly_costs():
    from planning.costs import TurnLimits, turn_cost

    limits = TurnLimits(v_nom=3.0, v_outer=4.75, a_turn=1.66, r_f=2.2)
    straight = paths(*[(x, 0.0, 10.0) for x in range(0, 41)])
    wide = paths(*[(30 * np.sin(a), 30 * (1 - np.cos(a)), 10.0) for a in np.linspace(0, np.pi, 95)])
    hairpin = paths(*[(20 + 2 * np.sin(a), 2 * (1 - np.cos(a)), 10.0) for a in np.linspace(0, np.pi, 41)])
    assert turn_cost(straight, limits)[0] == 0.0
    assert turn_cost(wide, limits)[0] == 0.0  # radius 30 m: flown at 3 m/s
    # radius 2 m: sqrt(1.66 * 2) = 1.82 m/s at most, and the outer UAV at (1 + 2.2 / 2) x the centroid's
    # speed caps it at 4.75 / 2.1 = 2.26 m/s: the half turn (6.3 m) costs 6.3 x (3 / 1.82 - 1) = 4.1 m
    assert turn_cost(hairpin, limits)[0] == pytest.approx(np.pi * 2 * (3 / np.sqrt(1.66 * 2) - 1), rel=0.1)
    assert turn_cost(hairpin, None)[0] == 0.0


def test_the_j2_screen_never_changes_j2():
    """The raster screen only skips midpoints that clear every safe radius and grown solid: J2 with
    and without it is the same on random cylinders, prisms and slabs, radii and clearances varying
    along the path, and paths that leave the raster; a screen drawn without the structures does
    not screen them."""
    from planning.costs import Segments, SiteScreen, StructureClearance

    from .random_sites import random_cylinders_and_solids

    rng = np.random.default_rng(7)
    solids_hit = 0
    for _ in range(20):
        L = 60
        obs, sr, solids = random_cylinders_and_solids(rng, L)
        st = StructureClearance(tuple(solids), rng.uniform(1.0, 3.0, L), 1.5)
        paths = np.cumsum(rng.normal(0, 1.5, (40, L + 1, 3)), axis=1) + np.array([25.0, 20.0, 8.0])
        paths[:3] += np.array([60.0, 0.0, 0.0])  # some off the raster entirely
        screen = SiteScreen.build(obs, sr.max(axis=0), (0.0, 50.0, 0.0, 40.0), cell=0.7, pad=2.0, structures=st)
        seg = Segments.of(paths)
        plain = obstacle_violation(paths, obs, sr, None, seg)
        assert np.array_equal(obstacle_violation(paths, obs, sr, None, seg, screen), plain)
        assert (plain > 0).any()
        with_st = obstacle_violation(paths, obs, sr, st, seg)
        assert np.allclose(obstacle_violation(paths, obs, sr, st, seg, screen), with_st, rtol=0, atol=1e-15)
        K = obs.shape[0]
        solids_hit += int((with_st * (L * (K + 3)) > plain * (L * K) + 1e-9).sum())
        cyl_only = SiteScreen.build(obs, sr.max(axis=0), (0.0, 50.0, 0.0, 40.0), cell=0.7, pad=2.0)
        assert np.allclose(obstacle_violation(paths, obs, sr, st, seg, cyl_only), with_st, rtol=0, atol=1e-15)
    assert solids_hit > 20  # paths did reach into the solids' grown volumes


def test_jt_charges_the_braking_a_short_kink_needs():
    """A kink one centimetre long costs next to nothing by its length, but the formation must slow
    to the kink's speed and back: (V - v)^2 / a_ramp metres more."""
    from planning.costs import TurnLimits, turn_cost

    pts = [(x, 0.0, 10.0) for x in range(0, 11)] + [(10.01, 0.01, 10.0)] + [(x, 0.0, 10.0) for x in range(11, 21)]
    kinked = paths(*pts)
    straight = paths(*[(x, 0.0, 10.0) for x in range(0, 21)])
    plain = TurnLimits(v_nom=3.0, v_outer=4.75, a_turn=1.66, r_f=2.2)
    braking = TurnLimits(v_nom=3.0, v_outer=4.75, a_turn=1.66, r_f=2.2, a_ramp=0.75)
    assert turn_cost(straight, braking)[0] == 0.0
    extra = turn_cost(kinked, braking)[0] - turn_cost(kinked, plain)[0]
    # the sharper corner turns 45 degrees within half a metre: v = sqrt(1.66 / 1.6) ~ 1 m/s at most
    assert extra >= (3.0 - 1.1) ** 2 / 0.75
    assert turn_cost(kinked, plain)[0] < 2.0


@pytest.mark.parametrize("name", ["bridge-rotation", "bridge-three-gaps"])
def test_the_swarms_segments_come_straight_from_the_decision_vectors(name):
    """The cost takes each path's samples from the decision vector in one affine map per component
    (PathLayout.sample_major): the same segments, and so the same cost terms, as decoding the
    nodes, sampling the spline and differencing the samples."""
    from pathlib import Path

    from planning.costs import Segments
    from planning.mission_files import load_mission
    from planning.planner import build_problem

    pr = build_problem(load_mission(Path(__file__).resolve().parents[1] / "missions" / f"{name}.yaml"))
    x = np.random.default_rng(3).uniform(pr.lower, pr.upper, size=(50, pr.lower.size))
    direct = Segments.from_samples(pr.layout.sample_major(x))
    sampled = Segments.of(pr.layout.sample(x))
    for f in ("dx", "dy", "dz", "mx", "my", "mz", "h", "s"):
        assert np.allclose(getattr(direct, f), getattr(sampled, f), rtol=0, atol=1e-9), f
    a, b = pr.terms(x), pr.path_terms(pr.layout.sample(x))
    for k in a:
        assert np.allclose(a[k], b[k], rtol=1e-12, atol=1e-12), k
    assert (b["J2"] > 0).any() and (b["JT"] > 0).any()  # the terms that could differ do not vanish


def _shipped(name):
    from pathlib import Path

    from planning.mission_files import load_mission
    from planning.planner import build_problem

    return build_problem(load_mission(Path(__file__).resolve().parents[1] / "missions" / f"{name}.yaml"))


@pytest.mark.parametrize("name", ["bridge-rotation", "bridge-three-gaps"])
def test_a_term_gives_a_path_the_same_value_whichever_paths_share_the_swarm(name):
    """Segments.take: every term of a subset of the swarm equals, bit for bit, the same rows of
    the term of the whole swarm (what lets CostModel.total finish only some paths)."""
    from planning.costs import Segments
    from planning.scratch import Scratch

    pr = _shipped(name)
    model = pr.cost_model()
    rng = np.random.default_rng(7)
    centre = rng.uniform(pr.lower, pr.upper)
    x = np.clip(centre + 0.2 * (rng.uniform(pr.lower, pr.upper, (60, pr.lower.size)) - centre), pr.lower, pr.upper)
    seg = pr.segments(x, Scratch())
    whole = model.terms(seg)
    assert (whole["J2"] > 0).any() and (whole["JT"] > 0).any()
    for rows in (np.array([5]), np.array([0, 1, 2, 3]), np.sort(rng.choice(60, 23, replace=False))):
        sub = seg.take(rows)
        for key in ("J2", "JT"):
            assert np.array_equal(model.term(key, sub), whole[key][rows]), (key, rows.size)
    # and a swarm made in a scratch is the swarm made afresh
    fresh = model.terms(Segments.from_samples(pr.layout.sample_major(x)))
    for key in whole:
        assert np.array_equal(fresh[key], whole[key]), key


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), spread=st.floats(0.0, 1.0), share=st.floats(0.0, 1.0))
def test_bounded_cost_is_exact_below_the_bound_and_at_least_the_bound_above(seed, spread, share):
    """CostModel.total(seg, bound): J bit for bit where J < bound, and some value >= bound where
    J >= bound (so a particle's comparison with its personal best never changes); whatever share
    of the paths is left at each stage (a copy of them, or the whole swarm: TAKE_SHARE)."""
    pr = _two_gaps()
    rng = np.random.default_rng(seed)
    x = rng.uniform(pr.lower, pr.upper, (40, pr.lower.size))
    full = pr.cost(x)
    bound = full * rng.uniform(1.0 - spread, 1.0 + spread, full.size)
    bound[rng.random(full.size) < share] = np.inf  # these are always finished
    bounded = pr.cost(x, bound)
    below = full < bound
    assert np.array_equal(bounded[below], full[below])
    assert np.all(bounded[~below] >= bound[~below])


@functools.lru_cache(maxsize=1)
def _two_gaps():
    return _shipped("bridge-two-gaps")


@pytest.mark.parametrize("optimiser", ["theta", "cartesian"])
def test_the_bounded_cost_does_not_change_the_run(optimiser):
    """The planner's bounded evaluation (the optimiser passes its personal bests; CostModel.total
    stops where J cannot beat them) gives the same run as the full J: the same plan, bit for bit,
    and the same best-cost history."""
    from planning.planner import optimiser_settings
    from planning.pso import cartesian_pso, theta_pso

    pr = _shipped("bridge-shrink")
    kwargs = optimiser_settings(pr.mission.planner, optimiser)
    opt = theta_pso if optimiser == "theta" else cartesian_pso
    runs = [opt(cost, pr.lower, pr.upper, particles=40, iterations=40, rng=np.random.default_rng(11),
                bounded=bounded, **kwargs)
            for cost, bounded in ((pr.cost, False), (pr.swarm_cost(), True))]
    assert np.array_equal(runs[0].x, runs[1].x)
    assert np.array_equal(runs[0].history, runs[1].history)
    assert runs[0].history[-1] < runs[0].history[0]  # the run did improve
