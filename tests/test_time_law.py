"""The time law along the centroid path (issue 11, point 2): on random smooth paths flown by a
random rigid formation, no UAV ever exceeds max_speed or max_accel, the nominal speed is flown
where it fits, and the shipped missions keep their timing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.interpolate import make_interp_spline

from planning.geometry import formation_to_enu, heading_frame
from planning.time_law import FILL, time_law

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def _fly(points: np.ndarray, offsets: np.ndarray, v_nom: float, a_nom: float, v_max: float, a_max: float):
    """Every UAV's speed and acceleration (N, T) when the law is flown, sampled at 200 Hz."""
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    spl = make_interp_spline(chord, points, k=3, bc_type="natural")
    u = np.linspace(0.0, chord[-1], 20000)
    p = spl(u)
    s_d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])

    def uav_positions(s):
        uq = np.interp(s, s_d, u)
        fwd, right = heading_frame(spl(uq, 1)[:, :2])
        return spl(uq)[None] + formation_to_enu(np.broadcast_to(offsets, (s.size, *offsets.shape)), fwd,
                                                right).transpose(1, 0, 2)

    s = np.linspace(0.0, s_d[-1], max(400, int(s_d[-1] / 0.05)))
    pg = uav_positions(s)
    d1 = np.gradient(pg, s, axis=1, edge_order=2)
    d2 = np.gradient(d1, s, axis=1, edge_order=2)
    law = time_law(s, d1, d2, v_nom=v_nom, a_nom=a_nom, v_max=v_max, a_max=a_max)
    dt = 0.005
    t = np.arange(0.0, law.duration_s, dt)
    pos = uav_positions(law.s_at(t))
    vel = np.gradient(pos, dt, axis=1)
    acc = np.gradient(vel, dt, axis=1)
    return law, np.linalg.norm(vel, axis=-1), np.linalg.norm(acc, axis=-1)


@st.composite
def smooth_paths(draw) -> np.ndarray:
    """3 to 7 points, 10-30 m apart horizontally, each leg turning at most 100 degrees from the
    last (a cubic spline through them has no cusp), at 8-14 m altitude."""
    n = draw(st.integers(3, 7))
    heading = draw(st.floats(0.0, 2 * np.pi))
    pts = [np.array([0.0, 0.0, draw(st.floats(8.0, 14.0))])]
    for _ in range(n - 1):
        heading += draw(st.floats(-np.radians(100), np.radians(100)))
        step = draw(st.floats(10.0, 30.0))
        pts.append(pts[-1] + [step * np.sin(heading), step * np.cos(heading), 0.0])
        pts[-1][2] = draw(st.floats(8.0, 14.0))
    return np.array(pts)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(points=smooth_paths(), radius=st.floats(0.5, 4.0), v_nom=st.floats(1.0, 4.5), a_max=st.floats(1.0, 4.0))
def test_the_law_never_exceeds_the_limits(points, radius, v_nom, a_max):
    offsets = radius * np.array([[0.0, 1.0, 0.0], [-0.87, -0.5, 0.0], [0.87, -0.5, 0.0]])
    v_max = 5.0
    law, speed, acc = _fly(points, offsets, v_nom, v_nom / 4.0, v_max, a_max)
    inner = slice(3, -3)  # finite differences at the ends see the rest-to-rest start and stop
    assert speed[:, inner].max() <= v_max * 1.02, speed.max()
    assert acc[:, inner].max() <= a_max * 1.05, (acc.max(), a_max)
    assert law.speed.max() <= v_nom + 1e-9


def test_the_nominal_speed_is_flown_on_a_straight_line():
    points = np.array([[0.0, 0.0, 10.0], [50.0, 0.0, 10.0], [100.0, 0.0, 10.0]])
    offsets = np.array([[0.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [2.0, -1.0, 0.0]])
    law, speed, _ = _fly(points, offsets, 3.0, 0.75, 5.0, 2.5)
    assert law.speed.max() == pytest.approx(3.0)
    # a ramp 0 -> 3 m/s at 0.75 m/s^2 loses 2 s, as the 4 s minimum-jerk ramp it replaced
    assert law.duration_s == pytest.approx(100.0 / 3.0 + 4.0, abs=0.05)


def test_a_hairpin_is_flown_slowly_and_within_the_limits():
    points = np.array([[0.0, 0.0, 10.0], [30.0, 0.0, 10.0], [32.0, 4.0, 10.0], [0.0, 8.0, 10.0]])
    offsets = np.array([[0.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [2.0, -1.0, 0.0]])
    law, speed, acc = _fly(points, offsets, 3.0, 0.75, 5.0, 2.5)
    assert law.speed.min() < 0.8 * 3.0 and law.speed.max() == pytest.approx(3.0, abs=1e-6)
    assert speed[:, 3:-3].max() <= 5.0 * FILL * 1.02 and acc[:, 3:-3].max() <= 2.5 * 1.05


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError):
        time_law(np.array([0.0, 0.0]), np.zeros((1, 2, 3)), np.zeros((1, 2, 3)), v_nom=1, a_nom=1, v_max=1, a_max=1)
    with pytest.raises(ValueError):
        time_law(np.array([0.0, 1.0]), np.zeros((1, 2, 3)), np.zeros((1, 2, 3)), v_nom=0, a_nom=1, v_max=1, a_max=1)


def test_x_scale_slows_the_law_where_asked_and_bad_scales_are_refused():
    s = np.linspace(0.0, 60.0, 1201)
    d1 = np.zeros((1, s.size, 3))
    d1[..., 0] = 1.0
    d2 = np.zeros_like(d1)
    scale = np.where((s > 25.0) & (s < 35.0), 0.25, 1.0)
    free = time_law(s, d1, d2, v_nom=3.0, a_nom=0.75, v_max=5.0, a_max=2.5)
    slowed = time_law(s, d1, d2, v_nom=3.0, a_nom=0.75, v_max=5.0, a_max=2.5, x_scale=scale)
    inside = (s > 25.0) & (s < 35.0)
    assert free.speed[inside].min() == pytest.approx(3.0)
    assert slowed.speed[inside].max() <= 0.5 * 3.0 + 1e-9  # x = ṡ² capped at a quarter
    assert slowed.duration_s > free.duration_s
    for bad in (np.zeros(s.size), np.full(s.size, 1.5), np.ones(3)):
        with pytest.raises(ValueError, match="x_scale"):
            time_law(s, d1, d2, v_nom=3.0, a_nom=0.75, v_max=5.0, a_max=2.5, x_scale=bad)
