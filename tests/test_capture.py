"""The capture plan: the camera model, what one picture sees, the pictures planned on the shipped
missions, their coverage, and the mission's inspection inputs refused by name."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil

import numpy as np
import pytest
import yaml

from gcs.cli import main
from planning.capture import band_cells, capture_plan, sees
from planning.inspection import Camera, InspectTarget, Overlap
from planning.mission_files import load_mission
from planning.site import SiteGeometry, cylinder

from .conftest import MISSIONS, SHIPPED


def test_the_gopro_defaults_give_its_field_of_view_and_gsd():
    c = Camera()
    # a pinhole of the HERO4's 2.77 mm lens on its 6.17 x 4.55 mm sensor
    assert c.fov_deg[0] == pytest.approx(2 * math.degrees(math.atan(3.085 / 2.77)))
    assert c.fov_deg[1] == pytest.approx(2 * math.degrees(math.atan(2.275 / 2.77)))
    # GSD = distance x pixel pitch / focal length: 2 m x 1.5425 um / 2.77 mm = 1.114 mm/px
    assert c.gsd_mm(2.0) == pytest.approx(2000 * (6.17 / 4000) / 2.77)
    assert Overlap(front=0.6, side=0.3).views == 4      # 1 / (0.4 x 0.7) = 3.6 -> 4
    assert Overlap(front=0.8, side=0.6).views == 13     # 1 / (0.2 x 0.4) = 12.5 -> 13
    assert Overlap(front=0.5, side=0.0).views == 2


def _one_pier():
    m = load_mission(MISSIONS / "bridge-rotation.yaml")
    return m, SiteGeometry((cylinder("P", "pier", 0.0, 0.0, 1.0, 16.0),))


def test_one_picture_sees_the_cells_in_its_frame_that_face_it():
    """A camera 3 m south of a pier's surface, level, looking north: the cells it counts are,
    by the pinhole's angles computed another way, those within half the field of view across
    and up, on the half of the pier facing it, within max incidence and GSD."""
    m, site = _one_pier()
    band = band_cells(site.solids[0], (2.0, 14.0), InspectTarget(surface="P"))
    cam = np.array([0.0, -4.0, 8.0])
    ok = sees(m, site, band, 0, cam, 0.0, 0.0)
    c = m.inspection.camera
    d = band.centres - cam
    across = np.degrees(np.arctan2(np.abs(d[:, 0]), d[:, 1]))
    up = np.degrees(np.arctan2(np.abs(d[:, 2]), d[:, 1]))
    to_cam = -d / np.linalg.norm(d, axis=1)[:, None]
    incidence = np.degrees(np.arccos(np.sum(to_cam * band.normals, axis=1)))
    gsd = np.linalg.norm(d, axis=1) * 1000 * c.pixel_mm / c.focal_length_mm / np.cos(np.radians(incidence))
    want = ((across <= c.fov_deg[0] / 2) & (up <= c.fov_deg[1] / 2) & (incidence <= m.inspection.max_incidence_deg)
            & (gsd <= m.inspection.gsd_max_mm))
    assert ok.sum() > 50
    assert np.array_equal(ok, want)
    assert (band.normals[ok, 1] < 0).all()       # only the south face
    assert np.ptp(band.z[ok]) <= 2 * 3.0 * c.half_tan[1] + 0.25  # about +-2.5 m up and down at 3 m


def test_a_pole_between_hides_what_it_stands_in_front_of():
    m, _ = _one_pier()
    site = SiteGeometry((cylinder("P", "pier", 0.0, 0.0, 1.0, 16.0), cylinder("Q", "pole", 0.0, -2.5, 0.3, 16.0)))
    band = band_cells(site.solids[0], (2.0, 14.0), InspectTarget(surface="P"))
    cam = np.array([0.0, -4.0, 8.0])
    clear = sees(m, SiteGeometry(site.solids[:1]), band, 0, cam, 0.0, 0.0)
    hidden = sees(m, site, band, 0, cam, 0.0, 0.0)
    behind = np.abs(band.centres[:, 0]) < 0.2      # straight behind the pole, as seen from the camera
    assert clear[behind].any() and not hidden[behind].any()
    assert (hidden <= clear).all() and hidden.sum() < clear.sum()
    short = SiteGeometry((site.solids[0], cylinder("Q", "pole", 0.0, -2.5, 0.3, 6.0)))  # a pole below the view
    assert np.array_equal(sees(m, short, band, 0, cam, 0.0, 0.0)[band.z > 7.0], clear[band.z > 7.0])


def test_a_band_is_cut_by_its_bearings_and_heights_and_a_prisms_faces():
    _, site = _one_pier()
    north = band_cells(site.solids[0], (8.0, 14.0), InspectTarget(surface="P", bearings_deg=(300, 60)))
    whole = band_cells(site.solids[0], (8.0, 14.0), InspectTarget(surface="P"))
    assert whole.areas.sum() == pytest.approx(2 * math.pi * 6.0)
    assert north.areas.sum() == pytest.approx(whole.areas.sum() / 3, rel=0.05)
    assert ((north.bearing >= 300) | (north.bearing <= 60)).all()
    assert north.z.min() > 8.0 and north.z.max() < 14.0
    m = load_mission(MISSIONS / "bridge-rotation.yaml")
    deck = m.site().solids[m.obstacle_index("deck")]
    east_wall = band_cells(deck, (16.0, 17.5), InspectTarget(surface="deck", faces=[1]))
    assert east_wall.centres[:, 0] == pytest.approx(88.5)            # the wall from (88.5, 1) to (88.5, 101)
    assert east_wall.normals[:, 0] == pytest.approx(1.0)             # facing east, out of the deck
    assert east_wall.areas.sum() == pytest.approx(100.0 * 1.5)


@pytest.mark.parametrize("name", SHIPPED)
def test_the_shipped_plans_pictures_keep_the_standoff_the_interval_and_the_turn_rate(planned, name):
    mp = planned(name)
    m, cp, tr = mp.mission, mp.capture, mp.trajectories
    insp = m.inspection
    site = m.site()
    windows = {x.gap_index: (x.t1, x.t4) for x in tr.transitions}
    assert cp.shots and len(cp.surfaces) == len(m.inspect_targets())
    for n in range(1, tr.n_uavs + 1):
        mine = cp.for_uav(n)
        for a, b in zip(mine, mine[1:]):
            turn = abs((b.yaw_deg - a.yaw_deg + 180) % 360 - 180)
            assert b.t - a.t >= max(insp.camera.interval_s, turn / insp.yaw_rate_deg_s) - 1e-9
        assert [s.number for s in mine] == list(range(1, len(mine) + 1))
    for s in cp.shots:
        solid = site.solids[m.obstacle_index(s.surface)]
        p, _ = tr.sample_at(s.t)
        assert np.allclose(p[s.uav - 1], s.pos, atol=1e-9)
        # the standoff, from the geometry: the pier's radius off its axis
        sd = math.hypot(s.pos[0] - solid.centre[0], s.pos[1] - solid.centre[1]) - solid.radius
        assert sd == pytest.approx(s.standoff_m, abs=1e-9)
        assert insp.d_min + insp.standoff_margin - 1e-9 <= sd <= insp.d_max - insp.standoff_margin + 1e-9
        # it faces the pier's axis: the vehicle yaws there, the gimbal keeps level within the band
        bearing = math.degrees(math.atan2(solid.centre[0] - s.pos[0], solid.centre[1] - s.pos[1])) % 360
        assert abs((s.yaw_deg - bearing + 180) % 360 - 180) < 1e-6
        assert insp.gimbal_pitch_deg[0] <= s.pitch_deg <= insp.gimbal_pitch_deg[1]
        assert s.gsd_mm <= insp.gsd_max_mm
        gi = next(g for w, g, t in m.inspect_targets() if t.surface == s.surface)
        if gi is not None:  # a gap's surface: while the formation passes the gap (top-level ones: anywhere)
            a, b = windows[gi]
            assert a - 1e-9 <= s.t <= b + 1e-9


def test_the_main_jobs_pictures_cover_the_north_face_of_pier_1(planned):
    """The README's mission: pier 1's north face, 8-14 m, seen by all three UAVs."""
    cp = planned("bridge-rotation").capture
    (s,) = cp.surfaces
    assert s.surface == "1" and s.heights == (8.0, 14.0)
    assert {x.uav for x in cp.shots} == {1, 2, 3}
    assert 0.8 <= s.coverage <= s.seen == 1.0
    assert s.pictures == len(cp.shots) and s.views_needed == 4
    assert 1.0 < s.gsd_median_mm < 3.0


def test_a_looser_rule_never_covers_less(planned, tmp_path):
    """Coverage is monotone in its rules: a coarser GSD or fewer views never covers less."""
    mp = planned("bridge-two-gaps")
    m = mp.mission
    base = {s.surface: s.coverage for s in mp.capture.surfaces}
    for change in ({"gsd_max_mm": 6.0}, {"overlap": Overlap(front=0.5, side=0.0)}):
        m2 = m.model_copy(update={"inspection": m.inspection.model_copy(update=change)})
        got = {s.surface: s.coverage for s in capture_plan(mp.trajectories, m2).surfaces}
        assert all(got[k] >= base[k] for k in base), (change, base, got)
        assert any(got[k] > base[k] for k in base), (change, base, got)


def _variant(tmp_path, change) -> str:
    d = yaml.safe_load((MISSIONS / "bridge-rotation.yaml").read_text())
    change(d)
    shutil.copy(MISSIONS / d["site"], tmp_path / d["site"])
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(d))
    return str(p)


def test_plan_prints_the_coverage_and_writes_every_picture(tmp_path, capsys):
    assert main(["plan", str(MISSIONS / "bridge-alignment.yaml"), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "note: in flight each vehicle yaws toward its surface, pitches its gimbal and triggers" in out
    cap = json.loads((tmp_path / "o" / "capture.json").read_text())
    per_uav = [sum(1 for x in cap["shots"] if x["uav"] == n) for n in (1, 2, 3)]
    assert min(per_uav) >= 3  # every UAV of the line photographs
    assert (f"pictures: {len(cap['shots'])} planned (UAV1 {per_uav[0]}, UAV2 {per_uav[1]}, UAV3 {per_uav[2]})"
            in out)
    five = next(x for x in cap["surfaces"] if x["surface"] == "5")
    assert five["coverage"] >= 0.95  # the deck-side face: all but a few scattered cells
    assert f"surface 5 (9-12 m, 7 m^2): {five['coverage']:.0%} covered with 4 views per point" in out
    assert "WARNING (coverage): surface '4' is 0% covered, target 80% (80% short; " \
           "reconfiguration.gaps[0].inspect[1]): heights 9.0-12.0 m" in out
    assert len(cap["shots"]) >= 12 and {s["surface"] for s in cap["shots"]} == {"4", "5"}
    bundle = json.loads((tmp_path / "o" / "bundle.json").read_text())
    assert "capture.json" in bundle["files"]          # the bundle's checksums cover it
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["capture"]["warnings"] and report["feasible"]


def test_a_required_coverage_not_reached_is_refused_with_what_is_short(tmp_path, capsys):
    m = _variant(tmp_path, lambda d: d["inspection"].update(required_coverage=0.95))
    assert main(["plan", m, "--out", str(tmp_path / "o"), "--no-plots"]) == 3
    err = capsys.readouterr().err
    got = re.search(r"inspection: surface '1' is (\d+)% covered, required 95% \((\d+)% short; "
                    r"reconfiguration\.gaps\[0\]\.inspect\[0\]\): heights 8\.0-8\.5 m, 13\.\d-14\.0 m", err)
    assert got, err  # what is short: the lowest and the highest band of the pier's face
    covered, short = int(got[1]), int(got[2])
    assert 80 <= covered < 95 and short == 95 - covered


def test_a_top_level_surface_is_photographed_along_the_path(tmp_path, planned):
    """Power pole 10 is in no gap of the rotation mission, whose path passes it after the gap: a
    top-level ``inspect:`` makes the UAVs that pass within the standoff band photograph it, and
    takes nothing from the gap's surface."""
    from gcs.plan.mission_plan import plan_mission

    m = load_mission(_variant(tmp_path, lambda d: d.update(inspect=[{"surface": "10", "heights": [8, 14]}])))
    cp = plan_mission(m).capture
    gap, top = cp.surfaces
    assert top.where == "inspect[0]" and top.surface == "10" and top.pictures > 0
    (x,) = planned("bridge-rotation").trajectories.transitions
    pole = [s for s in cp.shots if s.surface == "10"]
    assert {s.uav for s in pole} == {1, 3} and all(s.t > x.t4 for s in pole)
    before = planned("bridge-rotation").capture
    assert [s for s in cp.shots if s.surface == "1"] == before.shots
    assert gap.coverage == before.surfaces[0].coverage


@pytest.mark.parametrize("change, line", [
    (lambda d: d["inspection"].update(camera={"focal_length_mm": 0}),
     "inspection.camera.focal_length_mm: 0: Input should be greater than 0"),
    (lambda d: d["inspection"].update(camera={"focal_length_mm": None}),
     "inspection.camera.focal_length_mm: Input should be a valid number"),
    (lambda d: d["inspection"].update(overlap={"front": 1.0}),
     "inspection.overlap.front: 1.0: Input should be less than 1"),
    (lambda d: d["reconfiguration"]["gaps"][0]["inspect"][0].update(surface="99"),
     "reconfiguration.gaps[0].inspect[0].surface: '99': names no obstacle or structure of the site"),
    (lambda d: d["reconfiguration"]["gaps"][0]["inspect"][0].update(heights=[20, 25]),
     "reconfiguration.gaps[0].inspect[0].heights: [20.0, 25.0]: lies off '1', whose walls run from 0 to 16 m"),
    (lambda d: d["reconfiguration"]["gaps"][0]["inspect"][0].update(faces=[0]),
     "reconfiguration.gaps[0].inspect[0].faces: [0]: '1' is a cylinder: choose its side with bearings_deg"),
    (lambda d: d["inspection"].update(standoff_margin=2.0),
     "inspection.standoff_margin: 2.0: leaves no standoff for pictures"),
])
def test_bad_inspection_input_is_one_line_and_exit_2(tmp_path, capsys, change, line):
    m = _variant(tmp_path, change)
    assert main(["plan", m, "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and line in err, err
    assert not (tmp_path / "o").exists()


def test_the_coverage_figure_is_drawn_for_every_surface(planned, tmp_path):
    import matplotlib.image as mpimg

    from gcs.plan.plots import write_coverage_plot

    mp = planned("bridge-alignment")
    path = write_coverage_plot(mp, tmp_path)
    assert path == tmp_path / "coverage.png"
    img = mpimg.imread(path)
    assert img.shape[0] > 2 * 300 and img.shape[1] > 1000   # two rows of surfaces, two panels each
    assert all(len(s.views) == len(s.band.centres) for s in mp.capture.surfaces)
    m = mp.mission
    bare = m.model_copy(update={"reconfiguration": m.reconfiguration.model_copy(update={"gaps": []})})
    nothing = dataclasses.replace(mp, capture=capture_plan(mp.trajectories, bare))
    assert nothing.capture.surfaces == [] and nothing.capture.shots == []
    assert write_coverage_plot(nothing, tmp_path / "none") is None     # no surface, no figure
