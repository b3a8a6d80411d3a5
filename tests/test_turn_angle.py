"""planning.turn_angle: |atan2(cross, dot)| from elementary operations, one answer on any processor,
compiled and as a ufunc alike."""

import math

import numpy as np
import pytest

from planning.turn_angle import turn_angle, turn_angles


def test_it_is_atan2_to_four_ulps_in_every_quadrant():
    rng = np.random.default_rng(4)
    cross = rng.normal(size=200_000) * 10.0 ** rng.uniform(-6, 3, 200_000)
    dot = rng.normal(size=200_000) * 10.0 ** rng.uniform(-6, 3, 200_000)
    ref = np.array([abs(math.atan2(c, d)) for c, d in zip(cross, dot)])
    got = turn_angles(cross, dot)
    ulps = np.abs(got - ref) / np.spacing(ref)
    assert ulps.max() <= 4.0, float(ulps.max())
    assert np.mean(ulps == 0) > 0.5  # most are the C library's own double
    assert np.all((got >= 0) & (got <= math.pi))


@pytest.mark.parametrize(("cross", "dot", "angle"), [
    (0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (0.0, -2.0, math.pi), (3.0, 0.0, math.pi / 2), (-3.0, 0.0, math.pi / 2),
    (1.0, 1.0, math.pi / 4), (-1.0, -1.0, 3 * math.pi / 4), (1e-300, 1.0, 1e-300), (1.0, 1e-300, math.pi / 2),
])
def test_hand_values(cross, dot, angle):
    assert turn_angle(cross, dot) == pytest.approx(angle, rel=5e-16, abs=0)
    assert turn_angles(np.array([cross]), np.array([dot]))[0] == turn_angle(cross, dot)


def test_the_compiled_function_and_the_ufunc_agree_bit_for_bit():
    rng = np.random.default_rng(9)
    cross, dot = rng.normal(size=(2, 5000))
    assert np.array_equal(turn_angles(cross, dot), np.array([turn_angle(c, d) for c, d in zip(cross, dot)]))
