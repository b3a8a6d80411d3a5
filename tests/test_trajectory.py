import numpy as np
import pytest

from planning.trajectory import HOLDING, NOMINAL, TAKEOFF

from .conftest import SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_centroid_of_uavs_is_the_planned_centroid(planned, name):
    tr = planned(name).trajectories
    assert np.allclose(tr.pos.mean(axis=0), tr.centroid, atol=1e-9)
    # and the centroid follows the planned path: every centroid sample lies on the path samples
    samples = planned(name).plan.samples
    flying = tr.phase != TAKEOFF
    d = np.min(np.linalg.norm(tr.centroid[flying][:, None, :] - samples[None], axis=-1), axis=1)
    spacing = np.linalg.norm(np.diff(samples, axis=0), axis=1).max()  # about 1 m
    assert d.max() < 0.5 * spacing + 0.05, (d.max(), spacing)


@pytest.mark.parametrize("name", SHIPPED)
def test_offsets_follow_the_t1_t4_schedule(planned, name):
    mp = planned(name)
    tr = mp.trajectories
    nominal = mp.mission.offsets
    assert len(tr.transitions) == len(mp.mission.reconfiguration.gaps)  # none on the deck: held all the way
    outside = np.ones(tr.t.size, dtype=bool)
    for x in tr.transitions:
        outside &= (tr.t < x.t1) | (tr.t > x.t4)
        held = (tr.t >= x.t2) & (tr.t <= x.t3)
        assert held.sum() >= 5
        assert np.allclose(tr.offsets[held], x.shape.offsets, atol=1e-9)
        inner = (tr.t > x.t2 + 1e-6) & (tr.t < x.t3 - 1e-6)
        assert inner.any() and np.all(tr.phase[inner] == HOLDING)
        assert x.t1 < x.t2 < x.t3 < x.t4
    for a, b in zip(tr.transitions, tr.transitions[1:]):
        assert a.t4 < b.t1  # one reshaping at a time, in the order the mission lists the gaps
    assert np.allclose(tr.offsets[outside], nominal, atol=1e-9)
    assert (tr.phase[(tr.t > 0) & outside & (tr.t < tr.path_end_s)] == NOMINAL).all()


@pytest.mark.parametrize("name", SHIPPED)
def test_velocity_is_continuous(planned, name):
    tr = planned(name).trajectories
    dt = 1.0 / tr.rate_hz
    dv = np.linalg.norm(np.diff(tr.vel, axis=1), axis=-1)
    # a velocity step would show as a jump far beyond what max_accel allows in one sample
    assert dv.max() <= planned(name).mission.constraints.max_accel * dt * 1.05
    assert np.all(np.isfinite(tr.acc))
    assert tr.rate_hz >= 10
    assert np.allclose(np.diff(tr.t), dt, atol=1e-6)
    assert 0.0 in np.round(tr.t, 6)


def test_rotation_reproduces_the_paper_timing(planned):
    mp = planned("bridge-rotation")
    tr = mp.trajectories
    (x,) = tr.transitions
    assert x.shape.kind == "rotation"
    for got, want in zip((x.t1, x.t2, x.t3, x.t4), (20, 26, 27, 35)):
        assert abs(got - want) <= 1.5, (x.times, (20, 26, 27, 35))
    win = (tr.t >= x.t1 - 2) & (tr.t <= x.t4 + 2)
    z = tr.pos[:, win, 2]
    centroid_z = tr.centroid[win, 2]
    # UAV1 stays on the centroid's altitude; UAV2 climbs 2 m and UAV3 descends 2 m at the IWP
    assert np.max(np.abs(z[0] - centroid_z)) < 1e-9
    held = (tr.t >= x.t2) & (tr.t <= x.t3)
    assert np.allclose(tr.pos[1, held, 2] - tr.centroid[held, 2], 2.0, atol=1e-6)
    assert np.allclose(tr.pos[2, held, 2] - tr.centroid[held, 2], -2.0, atol=1e-6)


def test_takeoff_climbs_vertically_to_the_start_slots(planned):
    tr = planned("bridge-alignment").trajectories
    to = tr.phase == TAKEOFF
    assert to.any() and tr.t[to].max() < 0
    assert np.allclose(tr.pos[:, to][:, 0, 2], 0.0)
    for n in range(3):
        assert np.ptp(tr.pos[n, to, 0]) < 1e-9 and np.ptp(tr.pos[n, to, 1]) < 1e-9
    i0 = int(np.flatnonzero(np.isclose(tr.t, 0.0))[0])
    assert np.allclose(tr.vel[:, i0], 0.0, atol=0.05)


def test_delta_v_accounts_for_the_longer_routes(planned):
    x = planned("bridge-alignment").trajectories.transitions[0]
    # UAV1 (the leader) keeps its offset, the other two move: they need extra distance
    assert abs(x.delta_d_in[0]) < 0.05
    assert np.any(np.abs(x.delta_d_in[1:]) > 0.3)
    assert np.allclose(x.delta_v_in, x.delta_d_in / (x.t2 - x.t1))


def _slid_together(k: int):
    """The shrink mission's default plan with free waypoints k and k+1 slid as far towards each
    other as the layout allows (0.1 of their spacing apart) and a metre apart sideways: the
    spline nearly stops and kinks between them."""
    from pathlib import Path

    from planning.mission_files import load_mission
    from planning.planner import build_problem, finish_plan, plan_path

    m = load_mission(Path(__file__).resolve().parents[1] / "missions" / "bridge-shrink.yaml")
    pr = build_problem(m)
    p = plan_path(m, problem=pr)
    lay = pr.layout
    assert lay.free_nodes[k + 1] == lay.free_nodes[k] + 1, "the two waypoints must share a leg"
    x = p.x.copy()
    x[3 * k + 2], x[3 * (k + 1) + 2] = pr.upper[3 * k + 2], pr.lower[3 * (k + 1) + 2]
    x[3 * k], x[3 * (k + 1)] = 0.0, 1.0
    return m, finish_plan(pr, x, p.result, 0.0, "theta")


@pytest.mark.parametrize("k", [0, 1, 2, 3, 4])
def test_waypoints_slid_together_are_flown_within_the_limits(k):
    """A kink narrower than the time law's grid: the formation heads along the chord and the law
    slows where a UAV would still exceed a limit, so the checker passes the flight."""
    from planning.constraints import check_trajectories
    from planning.trajectory_build import build_trajectories

    m, plan = _slid_together(k)
    tr = build_trajectories(plan)
    report = check_trajectories(tr, m)
    assert report.feasible, [str(v) for v in report.violations[:3]]
    assert np.linalg.norm(tr.acc, axis=-1).max() <= m.constraints.max_accel
    assert np.linalg.norm(tr.vel, axis=-1).max() <= m.constraints.max_speed


def test_without_the_chord_heading_and_slow_down_such_a_kink_breaks_max_accel(monkeypatch):
    import planning.trajectory_build as T
    from planning.constraints import check_trajectories

    m, plan = _slid_together(0)
    monkeypatch.setattr(T, "SLOW_PASSES", 0)
    monkeypatch.setattr(T, "HEADING_BASE_M", 1e-6)
    tr = T.build_trajectories(plan)
    assert np.linalg.norm(tr.acc, axis=-1).max() > 2 * m.constraints.max_accel
    assert not check_trajectories(tr, m).feasible
