"""The compiled cost (planning.cost_kernel) is J as planning.costs defines it, bit for bit: on the
shipped missions and the rail yard, on random sites of cylinders, prisms, slabs and a footprint
with a courtyard, bounded and not."""

import functools
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from planning.costs import CostModel, CylinderClearance, Segments, SiteScreen, StructureClearance, TurnLimits
from planning.mission_files import load_mission
from planning.planner import build_problem
from planning.site import Solid

from .random_sites import random_cylinders_and_solids

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = [ROOT / "missions" / f"bridge-{n}.yaml" for n in ("alignment", "rotation", "shrink", "two-gaps", "three-gaps")]
MISSIONS.append(ROOT / "benchmarks" / "missions" / "rail-yard.yaml")


@functools.lru_cache(maxsize=None)
def _problem(path):
    return build_problem(load_mission(path))


def _swarms(pr, rng):
    """Swarms anywhere in the box, and close about one point (where J2 and J_T are finished)."""
    centre = rng.uniform(pr.lower, pr.upper)
    for spread in (1.0, 0.2, 0.05):
        x = rng.uniform(pr.lower, pr.upper, (50, pr.lower.size))
        yield np.clip(centre + spread * (x - centre), pr.lower, pr.upper)


def _assert_bounded(model, p, seg, full, rng):
    """With bounds about J, J bit for bit below the bound and at least the bound above it, by the
    kernel and by CostModel.total alike."""
    bound = full * rng.uniform(0.95, 1.05, full.size)
    bound[::7] = np.inf
    below = full < bound
    assert 0 < below.sum() < full.size
    for got in (model.total_of_samples(p, bound), model.total(seg, bound)):
        assert np.array_equal(got[below], full[below])
        assert np.all(got[~below] >= bound[~below])


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.stem)
def test_the_kernel_is_j_bit_for_bit_on_the_missions(path):
    pr = _problem(path)
    rng = np.random.default_rng(5)
    finished = {"J2": 0, "JT": 0, "J3": 0}
    for margin in (True, False):
        model = pr.cost_model(margin)
        for x in _swarms(pr, rng):
            seg = pr.segments(x)
            full = model.total(seg)
            p = pr.layout.sample_path_major(x)
            assert np.array_equal(model.total_of_samples(p), full)
            _assert_bounded(model, p, seg, full, rng)
            terms = model.terms(seg)
            for key in finished:
                finished[key] += int((terms[key] > 0).sum())
    # every dear term did take part, or the equality proves little
    assert all(v > 0 for v in finished.values()), finished


def test_the_path_major_samples_are_the_sample_major_ones():
    pr = _problem(MISSIONS[3])
    x = np.random.default_rng(2).uniform(pr.lower, pr.upper, (30, pr.lower.size))
    assert np.array_equal(pr.layout.sample_path_major(x), pr.layout.sample_major(x).transpose(0, 2, 1))


def _random_site(rng, L):
    obs, sr, solids = random_cylinders_and_solids(rng, L, skew=0.7)
    # a building round a courtyard: inside the hole is outside the solid
    cx, cy = rng.uniform(10, 40), rng.uniform(10, 30)
    poly = Polygon([(cx - 12, cy - 10), (cx + 12, cy - 10), (cx + 12, cy + 10), (cx - 12, cy + 10)],
                   [[(cx - 8, cy - 6), (cx + 8, cy - 6), (cx + 8, cy + 6), (cx - 8, cy + 6)]])
    shapely.prepare(poly)
    solids.append(Solid(label="court", kind="building", shape="prism", base=0.0, top=9.0, polygon=poly))
    st = StructureClearance(tuple(solids), rng.uniform(1.0, 3.0, L), 1.5)
    return obs, sr, st, (cx, cy)


@pytest.mark.parametrize("screened", [True, False])
def test_the_kernel_is_j_bit_for_bit_on_random_sites(screened):
    """Cylinders (paths beside and above their tops), prisms, slabs and a courtyard building,
    clearances varying along the path, paths off the raster, turns and the altitude band."""
    rng = np.random.default_rng(11)
    L, hit_solid, hit_hole = 60, 0, 0
    for trial in range(12):
        obs, sr, st, (cx, cy) = _random_site(rng, L)
        screen = (SiteScreen.build(obs, sr.max(axis=0), (0.0, 50.0, 0.0, 40.0), cell=0.7, pad=2.0, structures=st)
                  if screened else None)
        model = CostModel(CylinderClearance.of(obs, sr, L), st, (4.0, 14.0), rng.uniform(0, 40, (2, 2)),
                          TurnLimits(v_nom=3.0, v_outer=4.75, a_turn=1.66, r_f=2.2, a_ramp=0.75 if trial % 2 else None),
                          screen, (1.0, 500.0, 10.0), 2.0, 1.0)
        paths = np.cumsum(rng.normal(0, 1.2, (40, L + 1, 3)), axis=1) + np.array([25.0, 20.0, 8.0])
        paths[:3] += np.array([60.0, 0.0, 0.0])        # off the raster
        paths[3:8, :, :2] += np.array([cx, cy]) - paths[3:8, :1, :2]  # starting in the courtyard
        paths[3:8, :, :2] = np.array([cx, cy]) + 0.1 * (paths[3:8, :, :2] - np.array([cx, cy]))
        seg = Segments.of(paths)
        p = np.ascontiguousarray(paths.transpose(2, 0, 1))
        full = model.total(seg)
        assert np.array_equal(model.total_of_samples(p), full)
        _assert_bounded(model, p, seg, full, rng)
        j2 = model.term("J2", seg)
        plain = CostModel(CylinderClearance.of(obs, sr, L), None, (4.0, 14.0), np.zeros((0, 2)))
        cyl_only = plain.term("J2", seg) * (L * len(obs))
        hit_solid += int((j2 * (L * (len(obs) + len(st.solids))) > cyl_only + 1e-9).sum())
        # the courtyard building alone: nothing for the paths in its courtyard, by both
        court = CostModel(None, StructureClearance(st.solids[-1:], st.clear_h, st.clear_v), (4.0, 14.0),
                          np.zeros((0, 2)), beta=(0.0, 1.0, 0.0))
        in_court = court.total_of_samples(p)
        assert np.array_equal(in_court, court.total(seg))
        hit_hole += int((in_court[3:8] == 0).sum())
        assert np.all(in_court[8:] >= 0) and (in_court > 0).any()
    assert hit_solid > 20
    assert hit_hole == 12 * 5  # a path wholly in the courtyard clears the building


def test_a_zero_weight_leaves_its_term_out_and_infinity_stays():
    """J3's +inf below the ground counts only with beta3 > 0, as total_cost has it."""
    pr = _problem(MISSIONS[0])
    x = np.random.default_rng(1).uniform(pr.lower, pr.upper, (8, pr.lower.size))
    seg = pr.segments(x)
    base = pr.cost_model()
    for beta in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, 1.0, 1.0)):
        m = CostModel(base.cylinders, base.structures, (-1.0, 1e9) if beta[2] else base.z_band, base.iwps_xy,
                      base.turns, base.screen, beta, 0.0, 0.0)
        assert np.array_equal(m.total_of_samples(pr.layout.sample_path_major(x)), m.total(seg))
    low = CostModel(base.cylinders, base.structures, (50.0, 60.0), base.iwps_xy, base.turns, base.screen,
                    (1.0, 1.0, 1.0), 1.0, 1.0)
    ground = pr.layout.sample_path_major(x)
    ground[2] -= 100.0  # every path below the ground
    assert np.all(np.isinf(low.total_of_samples(ground)))


def test_every_call_has_the_one_signature_the_kernel_is_compiled_for():
    """Read-only inputs (a broadcast safe radius, a frozen sample array) are copied, not given to
    numba as another type: a second signature would compile the kernel again, for seconds, in
    the middle of a plan (CI saw a bad-input check take 21 s so)."""
    from planning.cost_kernel import swarm_total

    pr = _problem(MISSIONS[1])
    x = np.random.default_rng(4).uniform(pr.lower, pr.upper, (6, pr.lower.size))
    p = pr.layout.sample_path_major(x)
    p.flags.writeable = False
    bound = np.full(6, 1e9)
    bound.flags.writeable = False
    L = p.shape[2] - 1
    obs = np.array([[10.0, 0.0, 1.0, 8.0]])
    broadcast = CostModel(CylinderClearance.of(obs, np.broadcast_to(np.array([3.0]), (L, 1)), L), None, (1.0, 20.0),
                          np.zeros((0, 2)), beta=(1.0, 1.0, 1.0))
    for model in (pr.cost_model(True), pr.cost_model(False), broadcast):
        model.total_of_samples(p)
        model.total_of_samples(p, bound)
    pr.cost_of_nodes(pr.layout.decode(x))
    assert len(swarm_total.signatures) == 1, swarm_total.signatures
