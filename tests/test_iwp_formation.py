import numpy as np
import pytest

from planning.formation import (ShapeError, alignment_offsets, design_shape, min_pair_distance, polygon_offsets,
                                rotate_about_forward)
from planning.iwp import find_iwps, gap_geometry, is_iwp_gap
from planning.site import SiteGeometry, cylinder, polygon_solid

PAPER = np.array([[0, 2, 0], [-2, -1, 0], [2, -1, 0]], dtype=float)


def test_eq10_gap_midpoint_hand_computed():
    obs = np.array([[0.0, 0.0, 1.0, 10.0], [6.0, 0.0, 0.5, 10.0]])
    g = gap_geometry(SiteGeometry.from_cylinders(obs), 0, 1)
    # P_p = (1, 0), P_q = (5.5, 0): width 4.5, IWP (3.25, 0)
    assert g.width == pytest.approx(4.5)
    assert np.allclose(g.iwp, [3.25, 0.0])
    assert np.allclose(np.abs(g.axis), [0.0, 1.0])


def test_eq10_condition():
    assert is_iwp_gap(1.0, r_q=0.5, formation_safe_radius=2.7)
    assert not is_iwp_gap(0.99, r_q=0.5, formation_safe_radius=2.7)   # one UAV does not fit
    assert not is_iwp_gap(5.4, r_q=0.5, formation_safe_radius=2.7)    # the formation fits
    obs = np.array([[0, 0, 1, 10], [6, 0, 0.5, 10], [50, 0, 1, 10]], dtype=float)
    found = find_iwps(SiteGeometry.from_cylinders(obs), 0.5, 2.7)
    assert [(g.p, g.q) for g in found] == [(0, 1)]


def test_gap_between_a_box_pier_and_a_pole_is_measured_to_the_box_face():
    # box pier 2 x 4 m centred at the origin (east -1..1, north -2..2), pole r 0.5 at (4, 1):
    # nearest face point (1, 1), pole surface (3.5, 1): width 2.5, IWP (2.25, 1), axis north-south
    site = SiteGeometry((polygon_solid("P", "pier", "prism", [(-1, -2), (1, -2), (1, 2), (-1, 2)], 0.0, 12.0),
                         cylinder("pole", "pole", 4.0, 1.0, 0.5, 12.0)))
    g = gap_geometry(site, 0, 1)
    assert g.width == pytest.approx(2.5)
    assert np.allclose(g.iwp, [2.25, 1.0])
    assert np.allclose(g.normal, [1.0, 0.0]) and np.allclose(np.abs(g.axis), [0.0, 1.0])
    # a slab over them makes no gap, and footprints that overlap make none either
    deck = polygon_solid("deck", "deck", "slab", [(-3, -3), (6, -3), (6, 3), (-3, 3)], 12.0, 13.0)
    touching = cylinder("t", "pole", 0.0, -2.2, 0.5, 10.0)  # overlaps the box's south face
    found = find_iwps(SiteGeometry((*site.solids, deck, touching)), 0.5, 2.0)
    assert [(g.p, g.q) for g in found] == [(0, 1)]
    with pytest.raises(ValueError, match="touch or overlap"):
        gap_geometry(SiteGeometry((site.solids[0], touching)), 0, 1)


def test_alignment_is_a_centred_line_keeping_the_leader_in_front():
    off = alignment_offsets(PAPER, 2.0)
    assert np.allclose(off[:, [0, 2]], 0)
    assert np.allclose(off[:, 1], [2.0, 0.0, -2.0])
    assert np.allclose(off.mean(axis=0), 0)


def test_rotation_keeps_uav1_and_moves_the_others_vertically():
    off = rotate_about_forward(PAPER, np.pi / 2)
    assert np.allclose(off[0], PAPER[0])
    assert off[1, 2] == pytest.approx(2.0) and off[2, 2] == pytest.approx(-2.0)
    assert np.allclose(off[:, 0], 0, atol=1e-12)
    # rigid: pair distances unchanged for every intermediate angle
    for a in np.linspace(0, np.pi / 2, 7):
        assert min_pair_distance(rotate_about_forward(PAPER, a)) == pytest.approx(min_pair_distance(PAPER))


def test_shrink_just_enough_and_keeps_spacing():
    s = design_shape("shrink", PAPER, gap_width=4.9, r_q=0.5, spacing=2.0, margin=0.75, rotation_angle=np.pi / 2,
                     vertical_room=4)
    # allowed half-width = 4.9/2 - 0.5 - 0.75 = 1.2 -> scale 0.6
    assert s.scale == pytest.approx(0.6)
    assert min_pair_distance(s.offsets) >= 2.0
    with pytest.raises(ShapeError, match="spacing"):
        design_shape("shrink", PAPER, gap_width=3.0, r_q=0.5, spacing=2.0, margin=0.25, rotation_angle=np.pi / 2,
                     vertical_room=4)


def test_rotation_needs_vertical_room_and_auto_picks_least_change():
    with pytest.raises(ShapeError, match="altitude band"):
        design_shape("rotation", PAPER, gap_width=3.0, r_q=0.5, spacing=2.0, margin=0.25, rotation_angle=np.pi / 2,
                     vertical_room=1.0)
    wide = design_shape("auto", PAPER, gap_width=4.9, r_q=0.5, spacing=2.0, margin=0.25, rotation_angle=np.pi / 2,
                        vertical_room=4)
    assert wide.kind == "shrink"
    narrow = design_shape("auto", PAPER, gap_width=2.0, r_q=0.5, spacing=2.0, margin=0.25, rotation_angle=np.pi / 2,
                          vertical_room=4)
    assert narrow.kind == "alignment"  # 4.47 m of moves against rotation's 5.66 m
    with pytest.raises(ShapeError, match="no shape fits"):
        design_shape("auto", PAPER, gap_width=1.2, r_q=0.5, spacing=2.0, margin=0.25, rotation_angle=np.pi / 2,
                     vertical_room=1.0)


@pytest.mark.parametrize("n", [3, 6, 12])
def test_generalised_shapes_for_n_uavs(n):
    nominal = polygon_offsets(n, 2.0 + 0.5 * n)
    assert np.allclose(nominal.mean(axis=0), 0, atol=1e-12)
    line = alignment_offsets(nominal, 2.0)
    assert min_pair_distance(line) == pytest.approx(2.0)
    assert np.allclose(line.mean(axis=0), 0, atol=1e-12)
