"""Where each UAV faces (planning.headings): toward its surface at every planned picture, along
the formation's travel otherwise, and never turning faster than the inspection's yaw rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.headings import max_turn_rate, travel_headings, uav_headings

from .conftest import SHIPPED


def _diff(a, b) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_uav_faces_each_of_its_pictures_and_turns_within_the_yaw_rate(name, planned):
    mp = planned(name)
    traj, rate = mp.trajectories, mp.mission.inspection.yaw_rate_deg_s
    h = uav_headings(traj, mp.capture, rate)
    assert h.shape == (traj.n_uavs, traj.t.size)
    assert np.all((h >= 0.0) & (h < 360.0))
    assert max_turn_rate(traj.t, h) <= rate * (1 + 1e-9)
    shots = [s for n in range(1, traj.n_uavs + 1) for s in mp.capture.for_uav(n)]
    assert shots, "every shipped mission inspects something"
    for s in shots:
        i = int(np.searchsorted(traj.t, s.t))
        assert math.isclose(traj.t[i], s.t, abs_tol=1e-9)  # pictures fall on the plan's own time grid
        assert _diff(h[s.uav - 1, i], s.yaw_deg) < 1e-6, (s.uav, s.number, h[s.uav - 1, i], s.yaw_deg)


def test_without_pictures_every_uav_faces_the_way_the_formation_travels(planned):
    mp = planned("bridge-rotation")
    traj = mp.trajectories
    travel = travel_headings(traj)
    h = uav_headings(traj, None, 60.0)
    # rate-limited only where the travel heading itself turns faster than 60 deg/s
    assert np.all(h == h[0]) and max_turn_rate(traj.t, h) <= 60.0 * (1 + 1e-9)
    v = np.gradient(traj.centroid, axis=0)
    fast = np.hypot(v[:, 0], v[:, 1]) > 1e-3
    compass = np.degrees(np.arctan2(v[:, 0], v[:, 1])) % 360.0
    assert max(_diff(a, b) for a, b in zip(travel[fast], compass[fast])) < 1e-9
    # the rate limit's lag aside, the schedule is the travel heading
    assert np.median([_diff(a, b) for a, b in zip(h[0], travel)]) < 1e-9


def test_a_uav_turns_toward_its_first_picture_before_it_and_back_after_its_last(planned):
    mp = planned("bridge-rotation")
    traj, rate = mp.trajectories, mp.mission.inspection.yaw_rate_deg_s
    h, travel = uav_headings(traj, mp.capture, rate), travel_headings(traj)
    for n in range(1, traj.n_uavs + 1):
        shots = mp.capture.for_uav(n)
        if not shots:
            continue
        first, last = shots[0], shots[-1]
        lead = 180.0 / rate
        # long before the first and long after the last picture it faces the way it travels
        away = (traj.t < first.t - lead) | (traj.t > last.t + 2 * lead)
        assert max(_diff(a, b) for a, b in zip(h[n - 1][away], travel[away])) < 1e-6
        # and its turn toward its surface starts no earlier than the longest turn needs
        i0 = int(np.searchsorted(traj.t, first.t - lead))
        if i0 > 0:
            assert _diff(h[n - 1][i0 - 1], travel[i0 - 1]) < 1e-6


def test_a_yaw_rate_must_be_positive(planned):
    with pytest.raises(ValueError, match="yaw_rate_deg_s must be positive, got 0"):
        uav_headings(planned("bridge-rotation").trajectories, None, 0.0)


def test_compass_degrees_never_reach_360():
    """-1e-15 % 360 is 360.0 in floating point: a path due north a rounding step west of it (the
    along-deck mission's straight line) must still head 0 deg, not 360."""
    from planning.geometry import compass_deg

    assert compass_deg(-1e-15) == 0.0 and compass_deg(720.0) == 0.0 and compass_deg(-90.0) == 270.0
    got = compass_deg(np.array([-1e-15, 359.5, -10.0, 360.0]))
    assert got.tolist() == [0.0, 359.5, 350.0, 0.0]
