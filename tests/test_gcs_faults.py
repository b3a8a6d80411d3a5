"""Safety monitor and abort against faults injected into the simulated fleet (issue: GCS core)."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gcs.flight import flight_time

from .gcs_helpers import fly_sim
from .load import slowdown
from .truth import common_grid, min_separation


def _speed(tr, t0, t1, horizontal=False):
    m = (tr["t"] >= t0) & (tr["t"] <= t1)
    p = tr["enu"][m][:, :2] if horizontal else tr["enu"][m]
    return np.linalg.norm(np.diff(p, axis=0), axis=1).sum() / max(t1 - t0, 1e-6)


@pytest.mark.slow
async def test_link_drop_aborts_others_hold_then_rtl_all_land(planned, tmp_path):
    mp = planned("bridge-alignment")
    f = await fly_sim(mp, tmp_path, faults=("link-drop:2@4+8",), fast=True)
    assert f.result.outcome == "aborted" and f.result.exit_code == 4
    s = f.summary
    assert s["abort_rule"] == "link_lost" and s["abort_vehicles"] == [2]
    assert "sim-2" in s["abort_reason"] and "link lost" in s["abort_reason"]
    abort = f.events_of("abort")[0]
    start = f.events_of("mission_start")[0]["t"]
    assert abort["t"] - (start + 4.0) <= 2.0, "abort more than 2 s after the link dropped"
    # from the sample that broke the rule to every hold sent; scaled as the suite's few wall-time
    # bounds are (tests/load.py): 56 ms alone, 253 ms once on a fresh-clone CI at five workers
    assert s["abort_latency_ms"] < 200 * slowdown(), s["abort_latency_ms"]
    # the other two part from the lost one vertically as they brake (level or above: up, below:
    # down, by the pair limit + 0.3 m, as the return proof flies it), hold (GUIDED, nearly still),
    # climb straight up to their RTL heights, and only then go home (RTL); then everyone lands
    part = f.events_of("part_from_lost")
    assert len(part) == 1 and part[0]["lost"] == 2 and set(part[0]["dz_m"]) == {"1", "3"}, part
    heights = s["return_proof"]["rtl_heights_m"]
    for n in (0, 2):
        tr = f.truth[n]
        rtl = tr["t"][tr["mode"] == "RTL"]
        assert rtl.size and rtl[0] >= abort["t"] + 1.5, f"UAV{n + 1} went home without holding first"
        dz = part[0]["dz_m"][str(n + 1)]
        assert abs(dz) >= 1.4, dz
        z = lambda t: float(np.interp(t, tr["t"], tr["enu"][:, 2]))  # noqa: E731
        assert abs(z(abort["t"] + 2.0) - z(abort["t"]) - dz) < 0.4, (
            f"UAV{n + 1} moved {z(abort['t'] + 2.0) - z(abort['t']):+.2f} m vertically, not {dz:+.2f} m")
        assert _speed(tr, abort["t"] + 1.3, abort["t"] + 2.0, horizontal=True) < 0.5, f"UAV{n + 1} did not hold"
        assert _speed(tr, abort["t"] + 2.5, rtl[0], horizontal=True) < 0.5, f"UAV{n + 1} did not climb straight up"
        up = tr["enu"][tr["t"] >= rtl[0]][0, 2]
        assert up >= heights[n] - 0.7, f"UAV{n + 1} set off home at {up:.1f} m, below its RTL height {heights[n]} m"
    for n, tr in enumerate(f.truth):
        assert tr["landed"][-1] == 1 and tr["armed"][-1] == 0, f"UAV{n + 1} not down"
    # the dropped vehicle went home on its own GCS failsafe
    assert "RTL" in set(f.truth[1]["mode"])
    _, pos = common_grid(f.truth)
    assert min_separation(pos) >= 1.0


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["LOITER", "BRAKE"])
async def test_pilot_mode_change_aborts_and_leaves_that_vehicle_to_its_pilot(planned, tmp_path, mode):
    """A pilot takes vehicle 3: to LOITER, or to BRAKE (a Solo controller's Pause button)."""
    mp = planned("bridge-alignment")
    f = await fly_sim(mp, tmp_path, faults=(f"mode-change:3@3,mode={mode}",), abort_action="land", fast=True)
    assert f.result.outcome == "aborted"
    s = f.summary
    assert s["abort_rule"] == "mode" and s["abort_vehicles"] == [3]
    assert "left GUIDED" in s["abort_reason"]
    assert "pilot" in s["vehicles"]["3"]
    for n in (0, 1):
        assert f.truth[n]["landed"][-1] == 1 and "LAND" in set(f.truth[n]["mode"])
    # while the GCS ran (a vehicle still in the air when it leaves flies on under its own
    # failsafes: on simulated time the truth goes on until it has come down)
    tr, end = f.truth[2], f.events[-1]["t"]
    assert "LAND" not in set(tr["mode"][tr["t"] <= end]), "the GCS must not take the vehicle back from its pilot"


@pytest.mark.slow
async def test_gust_toward_each_other_aborts_before_separation_is_lost(planned, tmp_path):
    mp = planned("bridge-alignment")
    # the formation flies east: UAV2 is on the north side, UAV3 on the south side
    f = await fly_sim(mp, tmp_path, faults=("gust:2@6+3,mps=7,dir=180", "gust:3@6+3,mps=7,dir=0"),
                      abort_action="land", fast=True)
    s = f.summary
    assert s["outcome"] == "aborted"
    # the gusts close the pair at several m/s: the 1 s prediction sees it before the measured
    # separation goes, and before either is 3 m off its setpoint (three runs out of three)
    assert s["abort_rule"] == "predicted_separation" and s["abort_vehicles"] == [2, 3], s["abort_reason"]
    _, pos = common_grid(f.truth)
    assert min_separation(pos) >= 2 * mp.mission.constraints.r_q, "the gust brought two UAVs within 2 r_Q"


@pytest.mark.slow
async def test_pause_resume_keeps_the_formation_together(planned, tmp_path):
    mp = planned("bridge-alignment")
    record = {}

    async def operator(ex):
        while (ex.mission_time or 0.0) < 5.0:
            await asyncio.sleep(0.05)
        assert ex.pause()
        record["pause"] = (asyncio.get_running_loop().time(), ex.clock)
        record["pause_wall"] = flight_time.epoch()  # the flight's Unix time (simulated on a fast flight)
        await asyncio.sleep(6.0)
        record["resume_wall"] = flight_time.epoch()
        record["clock_at_resume"] = ex.clock
        assert ex.resume()
        while ex.clock < record["clock_at_resume"] + 5.0:
            await asyncio.sleep(0.05)
        record["factor_after"] = ex.mclock.factor
        await ex.land()

    f = await fly_sim(mp, tmp_path, operator=operator, fast=True)
    assert f.summary["abort_rule"] == "operator"
    clock_pause = record["pause"][1]
    # the clock stopped within the rate-limited slow-down, then went on after the resume
    assert record["clock_at_resume"] - clock_pause < 2.5
    assert record["factor_after"] > 0.99
    grid, pos = common_grid(f.truth)
    held = (grid > record["pause_wall"] + 3.0) & (grid < record["resume_wall"])
    assert held.sum() > 20
    vel = np.linalg.norm(np.diff(pos[:, held], axis=1), axis=-1) / 0.05
    assert np.median(vel) < 0.3, "the formation did not hold still while paused"
    # the shape held: pair distances during the pause match the nominal triangle's
    off = mp.mission.offsets
    for a, b in ((0, 1), (0, 2), (1, 2)):
        d = np.linalg.norm(pos[a, held] - pos[b, held], axis=1)
        assert np.abs(d - np.linalg.norm(off[a] - off[b])).max() < 0.6
    assert f.events_of("pause") and f.events_of("resume")


@pytest.mark.slow
async def test_formation_that_cannot_keep_up_slows_the_clock_then_aborts(planned, tmp_path):
    """Vehicles whose tilt limit (ANGLE_MAX 3 deg) cannot give the plan's acceleration fall behind:
    the mission clock slows so they stay near their setpoints, and once it has lost lag_timeout
    seconds against the wall the mission aborts."""
    mp = planned("bridge-alignment")
    from .gcs_helpers import SIM_FAST
    f = await fly_sim(mp, tmp_path, params=SIM_FAST + ["ANGLE_MAX=300"], lag_timeout=2.0, abort_action="land",
                      end_action="land", fast=True)
    s = f.summary
    assert s["abort_rule"] == "lag", s["abort_reason"]
    assert "behind the plan" in s["abort_reason"]
    abort = f.events_of("abort")[0]
    start = f.events_of("mission_start")[0]["t"]
    elapsed = abort["t"] - start
    # the clock ran slower than the wall (the climb's lag counts too, so at most lag_timeout behind here)
    assert 0.5 <= elapsed - s["mission_clock_s"] <= 2.5
    assert s["behind_plan_s"] == pytest.approx(2.0, abs=0.1)
    assert s["max_tracking_error_m"] < mp.mission.execution.tracking_abort


@pytest.mark.slow
async def test_motor_failure_is_reported_as_a_crash_with_the_firmware_messages(planned, tmp_path):
    mp = planned("bridge-alignment")
    # the others land where they hold (abort_action land): the report, not the way home, is judged here
    f = await fly_sim(mp, tmp_path, faults=("motor-failure:2@6",), abort_action="land", fast=True)
    assert f.result.outcome == "aborted" and f.result.exit_code == 4
    crash = f.summary["crashed"]["2"]
    assert set(f.summary["crashed"]) == {"2"}, "only UAV2 crashed"
    assert crash["impact_mps"] > 5.0 and crash["mission_t"] == pytest.approx(6.0, abs=4.0)
    # where it hit the ground: the ground truth's last position of UAV2
    true_end = f.truth[1]["enu"][-1]
    assert np.hypot(*(np.array(crash["enu"][:2]) - true_end[:2])) < 3.0
    assert "CRASHED" in f.summary["vehicles"]["2"]
    for n in ("1", "3"):
        assert f.summary["vehicles"][n] == "landed, disarmed"
    texts = [(e["sysid"], e["severity"], e["text"]) for e in f.events_of("statustext")]
    assert (2, "alert", "Motor 1 failure") in texts
    assert any(s == 2 and t.startswith("Crash") for s, _, t in texts), texts
    assert f.events_of("crash") and f.events_of("crash")[0]["sysid"] == 2
    # the others' landings were landings, not crashes
    assert {e["sysid"] for e in f.events_of("touchdown")} >= {1, 3}
