"""The return proven before take-off (issue: faults end well): every abort point, every way home."""

from __future__ import annotations

import numpy as np
import pytest

from planning.frames import LocalFrame
from planning.mission import Obstacle
from planning.mission_files import load_mission
from planning.return_proof import (ReturnParams, brake_point, choose_return, climb_clearance, failsafe_delays,
                                   hover_end_check,
                                   hold_time, lost_hold, polyline_distance, prove_return, segment_clearance,
                                   staggered_heights, stop_distance)
from planning.trajectory import Trajectories


def _line_traj(n=3, spacing=2.0, speed=3.0, duration=30.0, z=10.0, rate=10.0, stacked=False):
    """N UAVs flying east at ``speed`` in a line along the track (or stacked vertically), home west."""
    t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
    # cruise, then brake to a stop 2 s before the end (as planned trajectories end: at rest)
    v = speed * np.clip((duration - 2.0 - t) / 8.0, 0.0, 1.0)
    x = 10.0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / rate)])
    pos = np.zeros((n, t.size, 3))
    for k in range(n):
        if stacked:
            pos[k, :, 0] = x
            pos[k, :, 2] = z + spacing * k
        else:
            pos[k, :, 0] = x - spacing * k
            pos[k, :, 2] = z
        # stacked: they start side by side (homes 3 m apart) and stack up over the first 5 s
        pos[k, :, 1] = 3.0 * k * np.clip(1.0 - t / 5.0, 0.0, 1.0) if stacked else 0.0
    vel = np.gradient(pos, t, axis=1)
    acc = np.gradient(vel, t, axis=1)
    return Trajectories(t=t, phase=np.ones(t.size, dtype=int), pos=pos, vel=vel, acc=acc, centroid=pos.mean(axis=0),
                        offsets=np.zeros((t.size, n, 3)), transitions=[], rate_hz=rate, frame=LocalFrame(0, 0, 0),
                        path_end_s=duration)


@pytest.fixture(scope="module")
def mission(mission_path):
    return load_mission(mission_path("bridge-alignment"))


def test_brake_point_and_lost_hold_by_hand():
    tr = _line_traj(speed=3.0)
    rp = ReturnParams(speed=5, climb=2.5, descent=1.5, land=0.5, brake_accel=2.5, brake_jerk=5.0, hold_s=2,
                      guid_timeout=2, fs_gcs_timeout=5, link_timeout=1.5)
    # 3 m/s at 2.5 m/s^2 built up at 5 m/s^3 after 0.1 s: 1.8 + 0.75 + 0.3 = 2.85 m (ArduCopter 4.7
    # SITL: 2.8 m), which the plan covers in 0.95 s
    assert stop_distance(3.0, rp) == pytest.approx(2.85)
    assert brake_point(tr, 5.0, rp) == pytest.approx(5.95, abs=1e-6)
    assert hold_time(tr, 5.0, rp, not_before=7.0) == pytest.approx(7.0)
    assert hold_time(tr, 5.0, rp, not_before=4.0) == pytest.approx(5.95, abs=1e-6)
    # a lost UAV runs on at its last velocity for GUID_TIMEOUT
    p = lost_hold(tr, 5.0, 2.0, 0)
    assert p == pytest.approx([10.0 + 3.0 * 5.0 + 6.0, 0.0, 10.0], abs=0.05)
    # the highest RTL height leaves first on a lost GCS, each next one stagger s later
    assert list(failsafe_delays([20.0, 26.0, 23.0], 5.0, 8.0)) == [21.0, 5.0, 13.0]


def test_climb_and_flight_clearances_by_hand(mission_path):
    """The shipped site's deck: footprint east 81.5-88.5, north 1-101, base 16 m, top 17.5 m;
    pier 5 at (85, 65), radius 1; light pole 4 at (85, 70.15), radius 0.15."""
    site = load_mission(mission_path("bridge-alignment")).site()
    over = [s for s in site.solids if s.overhead]
    assert [s.label for s in over] == ["deck"]
    starts = np.array([[80.0, 50.0, 10.0],    # beside the deck: 1.5 m from its edge all the way up
                       [85.0, 50.0, 10.0],    # under it: the climb is 3.5 m inside the slab
                       [85.0, 50.0, 18.0],    # above it: 0.5 m over its top
                       [85.0, 50.0, 10.0]])   # under it, climbing to 15 m: stops 1 m below its base
    got = climb_clearance(over, starts, np.array([20.0, 20.0, 20.0, 15.0]))
    assert got == pytest.approx([1.5, -3.5, 0.5, 1.0])
    assert climb_clearance([], starts, 20.0).tolist() == [np.inf] * 4
    # a flight east through pier 5, and one along north 67.5 (1.5 m from the pier, 2.5 m from the pole)
    assert segment_clearance(site, [80.0, 65.0, 10.0], [90.0, 65.0, 10.0]) == pytest.approx(-1.0, abs=0.02)
    assert segment_clearance(site, [80.0, 67.5, 10.0], [90.0, 67.5, 10.0]) == pytest.approx(1.5, abs=0.02)
    line = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]])
    assert polyline_distance(line, [5.0, 3.0, 0.0]) == pytest.approx(3.0)
    assert polyline_distance(line, [13.0, 14.0, 0.0]) == pytest.approx(5.0)
    assert polyline_distance(line[:1], [3.0, 4.0, 0.0]) == pytest.approx(5.0)


def test_a_line_flying_away_from_home_is_safe_with_the_leader_highest(mission):
    """The leader of a line must pass over the others' climbs on the way home: the proof finds that
    giving it the lowest height (it sets off first, under the others) is unsafe, and names it."""
    m = mission.model_copy(update={"obstacles": [], "structures": []})
    tr = _line_traj(n=2, spacing=3.0)
    tr.pos[1, :, 2] -= 1.0  # the follower flies a metre lower
    rp = ReturnParams.from_mission(m, fs_gcs_stagger=0.0)  # all set off together on a lost GCS
    bad = prove_return(tr, m, heights=[20.0, 23.0], params=rp)   # UAV1 leads, UAV1 lowest
    assert not bad.feasible
    assert any("UAV1 & UAV2" in v and "own failsafe" in v for v in bad.violations), bad.violations
    assert bad.worst_pair["scenario"] in ("failsafe", "lost-1", "lost-2")
    good = prove_return(tr, m, heights=[23.0, 20.0], params=rp)  # UAV1 leads, UAV1 highest
    assert good.feasible, good.violations
    assert good.worst_pair_m >= good.pair_limit_m
    best = choose_return(tr, m, params=rp)
    assert best.heights == (23.0, 20.0)


def test_a_vertical_stack_climbs_in_the_order_it_stands(mission):
    """Stacked UAVs (the rotation shape): RTL heights in the reverse order would make the lower one
    climb through the upper one; the chosen heights keep the stack's order."""
    m = mission.model_copy(update={"obstacles": [], "structures": []})
    tr = _line_traj(n=2, spacing=2.0, stacked=True)  # UAV2 2 m above UAV1
    crossing = prove_return(tr, m, heights=[23.0, 20.0])
    assert not crossing.feasible
    assert any("brakes the formation" in v for v in crossing.violations), crossing.violations
    best = choose_return(tr, m)
    assert best.feasible, best.violations
    assert best.heights[1] > best.heights[0]


def test_low_battery_gets_the_lower_height_when_both_are_safe(mission):
    m = mission.model_copy(update={"obstacles": [], "structures": []})
    tr = _line_traj(n=2, spacing=4.0)
    tr.pos[1, :, 1] = 6.0  # side by side, far apart: every assignment is safe
    tr.pos[1, :, 0] = tr.pos[0, :, 0]
    for low in (0, 1):
        best = choose_return(tr, m, battery_pct={low: 40.0, 1 - low: 95.0})
        assert best.feasible
        assert best.heights[low] == min(best.heights), f"slot {low} has the lowest battery"


def _corner_traj(speed=3.0, rate=10.0):
    """One UAV at 10 m: east along y = 0 to x = 40, a quarter circle (radius 5 m) to heading north,
    then north, slowing to a stop; home at the start."""
    t = np.arange(0.0, 40.0 + 1e-9, 1.0 / rate)
    v = speed * np.clip((36.0 - t) / 8.0, 0.0, 1.0)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / rate)])
    arc = 0.5 * np.pi * 5.0
    x = np.where(s < 30.0, 10.0 + s, np.where(s < 30.0 + arc, 40.0 + 5.0 * np.sin((s - 30.0) / 5.0), 45.0))
    y = np.where(s < 30.0, 0.0, np.where(s < 30.0 + arc, 5.0 - 5.0 * np.cos((s - 30.0) / 5.0), 5.0 + s - 30.0 - arc))
    pos = np.stack([x, y, np.full_like(x, 10.0)], axis=-1)[None]
    vel = np.gradient(pos, t, axis=1)
    return Trajectories(t=t, phase=np.ones(t.size, dtype=int), pos=pos, vel=vel, acc=np.gradient(vel, t, axis=1),
                        centroid=pos[0], offsets=np.zeros((t.size, 1, 3)), transitions=[], rate_hz=rate,
                        frame=LocalFrame(0, 0, 0), path_end_s=40.0)


def test_an_obstacle_in_the_run_on_is_named(mission):
    """A pole just outside a corner, where the last setpoint of a UAV whose GCS dies before the
    turn carries it on straight: the plan clears it, the failsafe return does not; refused with
    the UAV, the obstacle, the abort time and the scenario."""
    tr = _corner_traj()
    pole = Obstacle(label="P", kind="pole", east=44.0, north=-0.3, radius=0.3, height=30.0)
    m = mission.model_copy(update={"obstacles": [pole]})
    from planning.geometry import surface_distance
    assert surface_distance(tr.pos, m.obstacle_array()).min() > 1.0, "the plan itself must clear the pole"
    proof = prove_return(tr, m, heights=[20.0])
    assert not proof.feasible
    msg = next(v for v in proof.violations if "obstacle 'P'" in v)
    assert "UAV1" in msg and "abort at t = " in msg and "own failsafe" in msg


@pytest.mark.parametrize("name", ["bridge-alignment", "bridge-rotation", "bridge-shrink"])
def test_shipped_missions_have_a_proven_return(planned, name):
    mp = planned(name)
    rp = mp.return_proof
    assert rp.feasible, rp.violations
    assert rp.worst_pair_m >= rp.pair_limit_m and rp.worst_clearance_m >= rp.obstacle_limit_m
    assert sorted(rp.heights) == list(staggered_heights(mp.mission, 3))
    assert rp.abort_points >= 40
    d = rp.to_dict()
    for key in ("worst_pair_distance_m", "worst_obstacle_clearance_m", "rtl_heights_m", "fs_gcs_timeouts_s"):
        assert key in d


def test_a_wider_line_and_a_longer_guid_timeout_prove_the_alignment_for_one_lost_link(planned):
    """Issue 29, item 3: the shipped alignment (a 1.8 m line, GUID_TIMEOUT 0.5 s) is warned: a
    follower comes within 0.22 m of a lost leader on paper, before the GCS can know.  With the line
    2.4 m apart (separation_margin 2.0) and GUID_TIMEOUT 1.5 s the return with any one vehicle's
    link lost clears the pair bar, and every return stays proven (README: why it is not shipped so)."""
    from gcs.plan.mission_plan import plan_mission
    from planning.mission_checks import parse_mission

    mp = planned("bridge-alignment")
    rp = mp.return_proof
    assert rp.feasible and rp.single_link_worst_pair_m < 0.5 * rp.pair_limit_m
    assert any("UAV1 & UAV2" in w and "UAV1's link is lost" in w for w in rp.warnings), rp.warnings
    data = mp.mission.model_dump(mode="json")
    data["constraints"]["separation_margin"], data["execution"]["guid_timeout"] = 2.0, 1.5
    wide = plan_mission(parse_mission(data, source="alignment, 2.4 m line, GUID_TIMEOUT 1.5 s"))
    assert wide.feasible and wide.repair.describe() == "no repair needed"
    assert not wide.return_proof.warnings
    assert wide.return_proof.single_link_worst_pair_m >= wide.return_proof.pair_limit_m


def test_plan_refuses_a_mission_whose_return_cannot_be_made_safe(tmp_path, mission_path):
    """A return margin wider than the formation's spacing: no assignment of heights can keep the
    pairs apart on the way home; plan exits 3 naming the pair, the abort time and the scenario."""
    import subprocess
    import sys

    src = mission_path("bridge-shrink")
    text = src.read_text().replace("site: light-rail-bridge.site.yaml",
                                   f"site: {src.parent / 'light-rail-bridge.site.yaml'}")
    bad = tmp_path / "wide-margin.yaml"
    bad.write_text(text + "\nexecution: {return_margin: 2.5}\n")
    p = subprocess.run([sys.executable, "-m", "gcs.cli", "plan", str(bad), "--out", str(tmp_path / "out"),
                        "--no-plots", "--no-suggest"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 3, p.stdout + p.stderr
    assert "REFUSED" in p.stderr and "Traceback" not in p.stderr
    lines = [x for x in p.stderr.splitlines() if x.strip().startswith("- return:")]
    assert lines and all("UAV" in x and "abort at t = " in x for x in lines), p.stderr
    import json
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["feasible"] is False and report["return_proof"]["feasible"] is False
    assert report["return_proof"]["worst_pair_distance_m"] < report["return_proof"]["pair_limit_m"]


def test_the_hover_ends_descents_by_hand(mission):
    """A low-battery LAND from the brake hover goes straight down: the pair test is the horizontal
    distance between hover points (whatever the order they come down in), the column's the
    distance from the vertical below each hover to the solids standing on the ground."""
    pole = Obstacle(label="P", kind="pole", east=5.0, north=3.0, radius=0.5, height=30.0)
    m = mission.model_copy(update={"obstacles": [pole], "structures": []})
    e, n = m.enu_xy(pole)
    hover = np.array([[e - 5.0, n - 3.0, 10.0], [e - 4.5, n - 3.0, 14.0], [e, n - 3.0, 10.0]])
    d, clear = hover_end_check(hover, m.site())
    assert d[0, 1] == pytest.approx(0.5) and d[0, 2] == pytest.approx(5.0) and d[1, 2] == pytest.approx(4.5)
    assert np.isinf(np.diag(d)).all()
    assert clear == pytest.approx([np.sqrt(34.0) - 0.5, np.hypot(4.5, 3.0) - 0.5, 2.5])


@pytest.mark.parametrize("name, stacked", [("bridge-alignment", ()), ("bridge-rotation", ((1, 2),))])
def test_the_proof_names_the_vehicles_stacked_in_the_brake_hover(planned, name, stacked):
    """Under the deck the rotation mission flies UAV2 straight over UAV3: a GCS lost there leaves
    them hovering so, and the first battery failsafe LAND would come down through or onto the
    other.  Said as a warning (the pilots have the hover's minutes), naming who goes out first;
    the alignment mission's vehicles hover apart and land apart."""
    proof = planned(name).return_proof
    assert proof.feasible and proof.brake_windows
    assert proof.hover_stacked == stacked
    hover = proof.to_dict()["hover_end"]
    assert hover["worst_column_clearance_m"] >= proof.obstacle_limit_m
    if stacked:
        assert proof.hover_end_pair_m < 0.1
        assert hover["stacked_uavs"] == [[2, 3]]
        msg = proof.hover_warnings[0]
        assert msg.startswith("hover end: UAV2 hovers") and "4.0 m above it" in msg
        assert "UAV3 out from under UAV2 sideways first" in msg
    else:
        assert proof.hover_end_pair_m >= proof.pair_limit_m and not proof.hover_warnings


@pytest.mark.parametrize("seed", range(4))
def test_the_closest_approaches_measured_in_part_are_the_argmin_of_all(seed):
    """planning.return_proof._near_surfaces measures a fraction of the samples (every 8th, and
    the stretches that might hold the closest): on random sites (cylinders, a prism and two slabs)
    random walks of random speeds that dip in and out of the air and through solids, and straight
    lines at a pier and past it, each
    UAV's closest approach per flight (distance, sample, solid) is exactly the argmin of every
    sample against every solid, ties included."""
    from planning.return_proof import AIRBORNE_M, _near_surfaces
    from planning.site import SiteGeometry, cylinder

    from .random_sites import random_cylinders_and_solids

    rng = np.random.default_rng(seed)
    obs, _, solids = random_cylinders_and_solids(rng, 1)
    site = SiteGeometry(tuple(cylinder(str(i), "pier", *o) for i, o in enumerate(obs)) + tuple(solids))
    flights = []
    for G in rng.integers(1, 400, 5):
        step = rng.normal(0, 1, (3, G, 3)) * rng.uniform(0.01, 0.6, (3, G, 1))  # a sample's move, m
        pos = np.cumsum(step, axis=1) + np.array([rng.uniform(0, 50), rng.uniform(0, 40), rng.uniform(0, 12)])
        if G > 3:
            pos[0, G // 3] = pos[0, G // 3 + 1]  # the same point twice: a tie
        flights.append(("f", np.arange(G) * 0.1, pos))
    for _ in range(3):  # straight at a pier and on, as a return flies: the distance falls at full rate
        G = int(rng.integers(50, 300))
        aim = np.array([*obs[rng.integers(len(obs))][:2], rng.uniform(1, 6)])
        start = aim + rng.normal(0, 1, (3, 1, 3)) * [[[15.0, 15.0, 2.0]]]
        t = np.linspace(0.0, 2.0, G)[None, :, None]
        flights.append(("line", np.arange(G) * 0.1, start + (aim + rng.normal(0, 0.5, 3) - start) * t))
    ups = [pos[:, :, 2] > AIRBORNE_M for _, _, pos in flights]
    got = _near_surfaces(site, flights, ups)
    want = every_sample_closest(site, flights, ups)
    for a, b in zip(got, want):
        assert np.array_equal(a, b), (seed, a, b)
    assert np.isfinite(got[0]).sum() > 10


def every_sample_closest(site, flights, ups):
    """(distance, sample, solid), each (N, F): each UAV's closest approach over each flight where it
    is up, measured at every sample against every solid, flight by flight (inf, 0, 0: never up)."""
    N, F = ups[0].shape[0], len(flights)
    val, g, k = np.full((N, F), np.inf), np.zeros((N, F), dtype=int), np.zeros((N, F), dtype=int)
    for f, ((_, _, pos), up) in enumerate(zip(flights, ups)):
        full = site.surface_distance(pos)  # (N, G, K)
        for n in range(N):
            s = np.where(up[n][:, None], full[n], np.inf)
            gg, kk = np.unravel_index(int(np.argmin(s)), s.shape)
            if np.isfinite(s[gg, kk]):
                val[n, f], g[n, f], k[n, f] = s[gg, kk], gg, kk
    return val, g, k
