import json
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from planning.geometry import centre_distance

from .conftest import SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_planned_path_is_safe_in_band_and_through_each_iwp(planned, name):
    mp = planned(name)
    plan, pr = mp.plan, mp.plan.problem
    assert plan.feasible, plan.reasons
    # dense resampling of the spline: every point clears every obstacle by its safe radius
    spl = plan.spline()
    u = np.linspace(0, pr.layout.knots[-1], 20000)
    pts = spl(u)
    d = centre_distance(pts, pr.obstacles)
    sr_u = np.interp(u, 0.5 * (pr.layout.u_samples[1:] + pr.layout.u_samples[:-1]), np.arange(pr.layout.u_samples.size - 1))
    rs = pr.safe_radius_true[np.clip(np.round(sr_u).astype(int), 0, pr.safe_radius_true.shape[0] - 1)]
    assert np.all(d >= rs - 1e-6), float((d - rs).min())
    z_lo, z_hi = pr.z_band_true
    assert pts[:, 2].min() >= z_lo - 1e-6 and pts[:, 2].max() <= z_hi + 1e-6
    assert pr.z_band_true[0] >= mp.mission.constraints.z_min and pr.z_band_true[1] <= mp.mission.constraints.z_max
    for g in pr.layout.gaps:
        assert np.min(np.linalg.norm(pts[:, :2] - g.iwp, axis=1)) < 0.5


def test_same_seed_same_plan_other_seed_other_search(planned):
    from gcs.plan.mission_plan import plan_mission

    m = planned("bridge-shrink").mission
    a, b = plan_mission(m, seed=7), plan_mission(m, seed=7)
    c = plan_mission(m, seed=8)
    assert np.array_equal(a.plan.x, b.plan.x) and a.plan.cost == b.plan.cost
    assert not np.array_equal(a.plan.x, c.plan.x)


def test_alignment_through_the_4_5_passage(planned):
    mp = planned("bridge-alignment")
    (g,) = mp.plan.layout.gaps
    assert set(g.labels) == {"4", "5"} and g.shape.kind == "alignment"
    assert g.width < 2 * mp.mission.formation_safe_radius


def test_cli_plan_writes_everything(tmp_path, mission_path, capsys):
    out = tmp_path / "out"
    code = main(["plan", str(mission_path("bridge-rotation")), "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "FEASIBLE" in printed and "planning time" in printed and "IWP 1-2" in printed
    # the brake window under the deck, and the hover's end there: UAV2 straight over UAV3
    assert "brake windows (FS_GCS_ENABLE 7" in printed
    assert "WARNING (GCS lost in a brake window): hover end: UAV2 hovers" in printed
    rep = json.loads((out / "report.json").read_text())
    assert rep["feasible"] is True
    assert set(rep["cost"]) >= {"total", "J1", "J2", "J3", "JR"}
    assert rep["planning_time_s"] > 0
    assert rep["iwps"][0]["between"] == ["1", "2"]
    assert rep["return_proof"]["hover_end"]["stacked_uavs"] == [[2, 3]]
    for key in ("min_separation_m", "max_pair_distance_m", "min_obstacle_clearance_m", "altitude_range_m",
                "max_speed_mps", "violations", "transitions"):
        assert key in rep
    tr = rep["transitions"][0]
    assert tr["shape"] == "rotation" and tr["t1"] < tr["t2"] < tr["t3"] < tr["t4"]
    plan = json.loads((out / "plan.json").read_text())
    assert len(plan["path_enu"]) == len(plan["path_geodetic"]) > 50
    lat, lon, alt = plan["path_geodetic"][0]
    assert -33.8761 < lat < -33.8750 and 151.1911 < lon < 151.1927
    for n in (1, 2, 3):
        lines = (out / "trajectories" / f"uav-{n}.csv").read_text().splitlines()
        assert lines[0] == "t,x,y,z,vx,vy,vz,lat,lon,alt,phase"
        assert len(lines) > 500
    for png in ("plan_view.png", "view_3d.png", "altitude_speed.png", "convergence.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_plan_exits_3_when_the_trajectories_break_a_rule(tmp_path, mission_path, capsys):
    # a fence 6 m inside the workspace: every UAV must keep 12 m from its edge, and the start
    # slots are 10.8 m from it; the trajectories break the fence rule (the time law would have
    # mended a speed one by slowing down)
    text = mission_path("bridge-alignment").read_text() + "execution: {fence: {margin: 6.0}}\n"
    p = tmp_path / "m.yaml"
    p.write_text(text.replace("site: light-rail-bridge.site.yaml",
                              f"site: {mission_path('bridge-alignment').parent / 'light-rail-bridge.site.yaml'}"))
    code = main(["plan", str(p), "--out", str(tmp_path / "o"), "--no-plots"])
    cap = capsys.readouterr()
    assert code == 3
    assert "REFUSED" in cap.err and "FENCE_MARGIN" in cap.err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["feasible"] is False and rep["violations"]


def _variant(tmp_path, mission_path, name: str, change) -> Path:
    import shutil

    import yaml

    d = yaml.safe_load(mission_path(name).read_text())
    change(d)
    shutil.copy(mission_path(name).parent / d["site"], tmp_path / d["site"])
    out = tmp_path / f"{name}-variant.yaml"
    out.write_text(yaml.safe_dump(d))
    return out


@pytest.mark.parametrize("change,field,words", [
    # a gap flown twice, back and forth: the two reshaping windows lie on each other
    (lambda d: d["reconfiguration"]["gaps"].__setitem__(1, {"between": ["2", "1"], "shape": "shrink", "heading_deg": 270}),
     "reconfiguration.gaps[1]", "comes within 0.00 m of gap 1-2"),
    # surfaces inspected from 2.6 m: neither gap is wide enough for one UAV that far from both sides
    (lambda d: d.update(inspection={"d_min": 2.6, "d_max": 5.0}), "reconfiguration.gaps[1].between",
     "one UAV needs 5.70 m"),
    # a heading across the passage, not along it
    (lambda d: d["reconfiguration"]["gaps"][1].update(heading_deg=0.0), "reconfiguration.gaps[1].heading_deg",
     "off the gap's passage axis"),
    # a departure point beyond the fence
    (lambda d: d["reconfiguration"]["gaps"][1].update(heading_deg=90.0, departure_distance=30.0),
     "reconfiguration.gaps[1].departure_distance", "outside the region"),
])
def test_a_multi_gap_mission_that_cannot_be_flown_is_refused_by_gap(tmp_path, mission_path, capsys, change, field,
                                                                   words):
    p = _variant(tmp_path, mission_path, "bridge-two-gaps", change)
    code = main(["plan", str(p), "--out", str(tmp_path / "o"), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert field in err and words in err and "Traceback" not in err, err


@pytest.mark.parametrize("name,gaps", [("bridge-two-gaps", 2), ("bridge-three-gaps", 3)])
def test_the_multi_gap_missions_turn_and_pass_every_gap_in_order(planned, name, gaps):
    mp = planned(name)
    assert mp.feasible, mp.reasons
    tr = mp.trajectories
    assert len(tr.transitions) == gaps
    assert {t.shape.kind for t in tr.transitions} == ({"rotation", "shrink"} if gaps == 2
                                                      else {"alignment", "shrink", "rotation"})
    listed = [tuple(g.between) for g in mp.mission.reconfiguration.gaps]
    assert [t.labels for t in tr.transitions] == listed  # flown in the order the mission lists them
    heading = np.degrees(np.arctan2(np.diff(tr.centroid[:, 0]), np.diff(tr.centroid[:, 1])))
    turned = np.ptp(np.unwrap(np.radians(heading[tr.phase[1:] != 0])))
    assert np.degrees(turned) > 120  # they turn, and come back
    # the time law slowed the turns instead of exceeding the limits
    c = mp.mission.constraints
    assert mp.check.max_speed_mps <= c.max_speed and mp.check.max_accel_mps2 <= c.max_accel
