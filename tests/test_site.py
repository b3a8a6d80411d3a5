"""Site geometry beyond cylinders: prisms, slabs, GeoJSON (planning.site, planning.geojson)."""

import json
import math

import numpy as np
import pytest
import yaml

from planning.constraints import check_trajectories
from planning.costs import StructureClearance, obstacle_violation
from planning.geojson import site_from_geojson, site_to_geojson
from planning.mission_checks import parse_mission
from planning.mission_files import load_mission
from planning.problems import MissionError
from planning.planner import plan_path
from planning.return_proof import choose_return, prove_return
from planning.site import polygon_solid
from planning.trajectory_build import build_trajectories

from .conftest import MISSIONS

BOX = polygon_solid("box", "pier", "prism", [(0, 0), (4, 0), (4, 2), (0, 2)], 0.0, 5.0)
DECK = polygon_solid("deck", "deck", "slab", [(0, 0), (10, 0), (10, 4), (0, 4)], 16.0, 17.5)
ELL = polygon_solid("ell", "building", "prism", [(0, 0), (6, 0), (6, 2), (2, 2), (2, 6), (0, 6)], 0.0, 8.0)


@pytest.mark.parametrize("solid, point, want", [
    (BOX, (6, 1, 2), 2.0),                          # beside a face
    (BOX, (6, 5, 2), math.hypot(2, 3)),             # beside a vertical edge
    (BOX, (2, 1, 8), 3.0),                          # above the top
    (BOX, (6, 1, 8), math.hypot(2, 3)),             # beside and above: the top edge
    (BOX, (7, 5, 9), math.sqrt(9 + 9 + 16)),        # the top corner
    (BOX, (1, 1, 2), -1.0),                         # inside: depth to the nearest face (x = 0, y = 0)
    (BOX, (2, 1, 4.5), -0.5),                       # inside, nearest the top
    (DECK, (5, 2, 13), 3.0),                        # under the deck
    (DECK, (12, 2, 16.5), 2.0),                     # level with it, beside
    (DECK, (12, 2, 13), math.hypot(2, 3)),          # below and beside: the bottom edge
    (DECK, (5, 2, 20), 2.5),                        # above it
    (ELL, (4, 4, 3), 2.0),                          # in the notch of an L: both inner faces 2 m away
    (ELL, (4, 3, 3), 1.0),                          # ... nearer the one at north 2 (a disc would say otherwise)
    (ELL, (7, 7, 3), math.sqrt(26)),                # beyond the notch: the arms' outer corners
    (ELL, (1, 5, 3), -1.0),                         # inside the L's arm
])
def test_distance_to_prisms_and_slabs_hand_computed(solid, point, want):
    assert float(solid.surface_distance(np.array(point, dtype=float))) == pytest.approx(want, abs=1e-9)


def test_distance_broadcasts_over_any_point_array():
    pts = np.array([[[6, 1, 2], [2, 1, 8]], [[5, 2, 13.0], [1, 1, 2]]], dtype=float)
    d = BOX.surface_distance(pts)
    assert d.shape == (2, 2)
    assert d[0, 0] == pytest.approx(2.0) and d[0, 1] == pytest.approx(3.0)


def _segment_path(a, b, n=41):
    return np.linspace(a, b, n)[None]


def test_j2_sees_a_wall_and_a_deck_through_the_formation_clearances():
    L = 40
    wall = StructureClearance((BOX,), np.full(L, 2.5), 0.5)
    none = np.zeros((0, 4)), np.zeros((L, 0))
    through = _segment_path([-5, 1, 3], [9, 1, 3])
    beside = _segment_path([-5, 4.6, 3], [9, 4.6, 3])    # 2.6 m from the box face: clear of c_h 2.5
    close = _segment_path([-5, 4.0, 3], [9, 4.0, 3])     # 2.0 m: inside the grown box
    over = _segment_path([-5, 1, 5.6], [9, 1, 5.6])      # 0.6 m over the top: clear of c_v 0.5
    j = [float(obstacle_violation(p, *none, wall)[0]) for p in (through, beside, close, over)]
    assert j[0] > j[2] > 0.0 and j[1] == 0.0 and j[3] == 0.0
    deck = StructureClearance((DECK,), np.full(L, 2.5), 1.0)
    under = _segment_path([-5, 2, 14.9], [15, 2, 14.9])  # 1.1 m under the deck's bottom
    grazing = _segment_path([-5, 2, 15.5], [15, 2, 15.5])
    assert float(obstacle_violation(under, *none, deck)[0]) == 0.0
    assert float(obstacle_violation(grazing, *none, deck)[0]) > 0.0


def _site_mission(structures, **execution):
    d = yaml.safe_load((MISSIONS / "bridge-rotation.yaml").read_text())
    s = yaml.safe_load((MISSIONS / d.pop("site")).read_text())
    d.update(workspace=s["workspace"], obstacles=s["obstacles"], structures=structures)
    if execution:
        d["execution"] = {**d.get("execution", {}), **execution}
    return parse_mission(d, "test")


def _box(label, kind, shape, e0, n0, e1, n1, top, base=0.0):
    return {"label": label, "kind": kind, "shape": shape, "base": base, "top": top,
            "footprint": [{"east": e0, "north": n0}, {"east": e1, "north": n0}, {"east": e1, "north": n1},
                          {"east": e0, "north": n1}]}


WALL = _box("wall", "wall", "prism", 45, 10, 46, 26, 12.0)
SHED = _box("shed", "building", "prism", 105, 30, 115, 38, 6.0)
BRIDGE_DECK = _box("deck", "deck", "slab", 81.5, 1.0, 88.5, 101.0, 17.5, base=16.0)


def test_a_mission_with_a_wall_and_a_building_plans_and_passes_the_checker_on_true_surfaces():
    m = _site_mission([WALL, SHED])
    plan = plan_path(m)
    assert plan.feasible, plan.reasons
    traj = build_trajectories(plan)
    rep = check_trajectories(traj, m)
    assert rep.feasible, [str(v) for v in rep.violations]
    site = m.site()
    k = [site.index("wall"), site.index("shed")]
    clear = site.surface_distance(traj.pos, k)
    assert clear.min() >= m.constraints.r_q
    # the straight line from the start would have gone through the wall: the plan went round or over
    start, goal = m.enu_xyz(m.start), m.enu_xyz(m.goal)
    assert float(site.solids[k[0]].surface_distance(np.linspace(start, goal, 200)).min()) < 0.0


def test_the_return_proof_flies_out_from_under_a_deck_and_brakes_the_failsafe_there():
    m = _site_mission([BRIDGE_DECK])
    plan = plan_path(m)
    assert plan.feasible, plan.reasons
    traj = build_trajectories(plan)
    assert check_trajectories(traj, m).feasible   # the plan itself passes under the deck with clearance
    proof = choose_return(traj, m)
    assert proof.covered and proof.brake_windows, "the plan passes under the deck"
    assert proof.feasible, proof.violations
    for a, b in proof.covered:  # every covered stretch lies inside a brake window, with room to switch
        assert any(lo + 1.0 < a and b < hi - 1.0 for lo, hi in proof.brake_windows), (proof.covered, proof.brake_windows)
    # without FS_GCS_ENABLE 7 only the vehicles' own failsafe RTLs climb into the deck: the GCS's
    # return flies on out from under it
    plain = prove_return(traj, m, proof.heights, brake_under_overheads=False)
    assert plain.violations
    assert all("'deck'" in v and "its own failsafe" in v and "overhead" in v for v in plain.violations), plain.violations
    # FS_GCS_ENABLE 5 (land where it is) is proven as a landing, which never meets the deck
    land = prove_return(traj, _site_mission([BRIDGE_DECK], fs_gcs_enable=5), proof.heights,
                        brake_under_overheads=False)
    assert not any("'deck'" in v for v in land.violations + land.warnings), land.violations


def test_structures_are_validated_by_field():
    bad = [
        (_box("d", "deck", "slab", 81.5, 1, 88.5, 101, 17.5, base=0.0), "structures[0]", "slab is overhead"),
        (_box("w", "wall", "prism", 130, 10, 150, 12, 5.0), "structures[0].footprint[1]", "inside the workspace"),
        ({**WALL, "footprint": [{"east": 40, "north": 10}, {"east": 50, "north": 20}, {"east": 50, "north": 10},
                                {"east": 40, "north": 20}]}, "structures[0].footprint", "simple polygon"),
        ({**WALL, "label": "1"}, "structures[0].label", "unique"),
        ({**WALL, "top": 0.0}, "structures[0].top", "greater than 0"),
    ]
    for st, field, rule in bad:
        with pytest.raises(MissionError) as ei:
            _site_mission([st])
        assert any(p.field == field and rule in p.rule for p in ei.value.problems), (field, ei.value.problems)


def test_a_gap_cannot_name_a_slab():
    d = yaml.safe_load((MISSIONS / "bridge-rotation.yaml").read_text())
    s = yaml.safe_load((MISSIONS / d.pop("site")).read_text())
    d.update(workspace=s["workspace"], obstacles=s["obstacles"], structures=[BRIDGE_DECK])
    d["reconfiguration"]["gaps"] = [{"between": ["deck", "2"], "shape": "rotation"}]
    with pytest.raises(MissionError) as ei:
        parse_mission(d, "test")
    assert any(p.field == "reconfiguration.gaps[0].between" and "overhead slab" in p.rule for p in ei.value.problems)


def test_a_site_round_trips_through_geojson_files(tmp_path):
    m = _site_mission([WALL, BRIDGE_DECK])
    path = tmp_path / "survey.geojson"
    path.write_text(json.dumps(site_to_geojson(m)), encoding="utf-8")
    text = (MISSIONS / "bridge-rotation.yaml").read_text().replace("site: light-rail-bridge.site.yaml",
                                                                   "site: survey.geojson")
    (tmp_path / "mission.yaml").write_text(text, encoding="utf-8")
    back = load_mission(tmp_path / "mission.yaml")
    a, b = m.site(), back.site()
    assert a.labels == b.labels
    assert [(s.kind, s.shape, s.base, s.top, s.radius) for s in a.solids] == \
        [(s.kind, s.shape, s.base, s.top, s.radius) for s in b.solids]
    pts = np.random.default_rng(3).uniform([0, 0, 0], [138, 102, 20], (500, 3))
    assert np.abs(a.surface_distance(pts) - b.surface_distance(pts)).max() < 1e-6
    assert np.allclose(m.workspace.bounds_enu(), back.workspace.bounds_enu(), atol=1e-6)


def test_geojson_problems_name_the_feature():
    good = site_to_geojson(_site_mission([WALL]))
    feats = good["features"]
    hole = json.loads(json.dumps(feats[-1]))
    hole["geometry"]["coordinates"].append([[151.1916, -33.8757], [151.1917, -33.8757], [151.1917, -33.8756],
                                            [151.1916, -33.8757]])
    kind = json.loads(json.dumps(feats[1]))
    kind["properties"]["kind"] = "deck"
    line = {"type": "Feature", "properties": {"label": "x"}, "geometry": {"type": "LineString", "coordinates": []}}
    with pytest.raises(MissionError) as ei:
        site_from_geojson({"type": "FeatureCollection", "features": [hole, kind, line]}, "survey.geojson")
    fields = {p.field for p in ei.value.problems}
    assert {"features[0].geometry", "features[1].properties.kind", "features[2].geometry.type", "features"} <= fields
    assert "survey.geojson" in str(ei.value)


def test_outline_distance_matches_shapely_on_concave_and_holed_footprints():
    import shapely
    from shapely.geometry import Polygon

    from planning.site import Solid, outline_distance

    holed = Polygon([(0, 0), (10, 0), (10, 8), (0, 8)], [[(3, 3), (6, 3), (6, 5), (3, 5)]])
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-5, 15, 4000), rng.uniform(-5, 13, 4000)
    for poly in (ELL.polygon, holed, DECK.polygon):
        want = shapely.distance(shapely.points(x, y), poly.boundary)
        assert np.abs(outline_distance(Solid("p", "other", "prism", 0.0, 1.0, polygon=poly).edges, x, y)
                      - want).max() < 1e-9


def test_cylinder_distances_are_the_numpy_formula_bit_for_bit():
    """The compiled pass (planning.site_kernel) gives what the broadcast through solid_distance
    gives: beside, above, inside, on the axis, on the rim and on the top, any point array shape."""
    from planning.site import SiteGeometry, solid_distance

    rng = np.random.default_rng(5)
    rows = np.column_stack([rng.uniform(0, 30, 8), rng.uniform(0, 20, 8), rng.uniform(0.1, 3, 8),
                            rng.uniform(2, 15, 8)])
    pts = np.column_stack([rng.uniform(-5, 35, 4000), rng.uniform(-5, 25, 4000), rng.uniform(-1, 20, 4000)])
    pts[:8, :2] = rows[:, :2]                          # on each axis
    pts[8:16, 0] = rows[:, 0] + rows[:, 2]             # on each rim ...
    pts[8:16, 1] = rows[:, 1]
    pts[16:24, :2] = rows[:, :2]                       # ... and each top
    pts[16:24, 2] = rows[:, 3]
    site = SiteGeometry.from_cylinders(rows)
    x, y, z = pts[:, 0, None], pts[:, 1, None], pts[:, 2, None]
    want = solid_distance(np.hypot(x - rows[:, 0], y - rows[:, 1]) - rows[:, 2], np.maximum(-z, z - rows[:, 3]))
    got = site.surface_distance(pts)
    assert np.array_equal(got, want)
    assert (got < 0).any() and (got > 0).any() and (got == 0).any()
    grid = pts[:3990].reshape(3, 665, 2, 3)[:, ::2]    # a non-contiguous (3, 333, 2, 3) view
    assert np.array_equal(site.surface_distance(grid), want[:3990].reshape(3, 665, 2, 8)[:, ::2])


def test_the_memoised_return_proof_is_the_plain_one(planned):
    """prove_return samples the plan through a memo (planning.return_proof._Samples) and measures
    the flights' clearances at a fraction of their samples (_near_surfaces): the same proof,
    figure for figure, as sampling the plan afresh each time and measuring every sample of
    every flight against every solid."""
    import planning.return_proof as rp

    from .test_return_proof import every_sample_closest

    mp = planned("bridge-two-gaps")
    memo = rp.prove_return(mp.trajectories, mp.mission, step_s=2.0)

    class Fresh(rp._Samples):  # no memo: every sample computed again
        def sample_at(self, t):
            return self.traj.sample_at(t)

    calls = []

    def everything(site, flights, ups):
        calls.append(len(flights))
        return every_sample_closest(site, flights, ups)

    saved = rp._near_surfaces, rp._memoised
    rp._near_surfaces, rp._memoised = everything, Fresh
    try:
        plain = rp.prove_return(mp.trajectories, mp.mission, step_s=2.0)
    finally:
        rp._near_surfaces, rp._memoised = saved
    assert len(calls) == plain.abort_points > 10
    assert repr(plain) == repr(memo)
