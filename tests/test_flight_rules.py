"""Every flight rule of the safety monitor fired once, on its own, in a real flight of the
simulated fleet (issue 26, item 2), and the abort judged on ground truth.

Each case flies the alignment mission with one fault that breaks exactly one rule and, where
another rule would otherwise see the same fault first, execution settings that take that other
rule out of the way (stated per case).  The fault is mostly ``rogue-setpoint`` (``sitl/faults.py``):
another client on the vehicle's link streams a velocity setpoint that the vehicle follows in
GUIDED instead of the GCS's, on a course computed here from the plan.  Each test requires that
rule and those vehicles, the abort's latency, its detection soon after the truth crossed the
limit, the others holding, the return (LAND: ``abort_action=land``), every vehicle landed and
disarmed, and true separation >= 2 r_Q throughout, from the truth CSVs.

Where each rule is flown:

===========================  ====================================================================
rule                         test
===========================  ====================================================================
separation                   ``test_rule_fires_alone[separation]`` (here)
predicted_separation         ``test_rule_fires_alone[predicted_separation]`` (here)
comm_range                   ``test_rule_fires_alone[comm_range]`` (here)
tracking                     ``test_rule_fires_alone[tracking]`` (here)
altitude                     ``test_rule_fires_alone[altitude]`` (here)
battery                      ``test_rule_fires_alone[battery]`` (here)
geofence                     ``test_rule_fires_alone[geofence]`` (here)
link_lost                    ``test_gcs_faults.py::test_link_drop_aborts_others_hold_then_rtl_all_land``
mode                         ``test_gcs_faults.py::test_pilot_mode_change_aborts_and_leaves_that_vehicle_to_its_pilot``
lag (clock behind the wall)  ``test_gcs_faults.py::test_formation_that_cannot_keep_up_slows_the_clock_then_aborts``
operator                     ``test_gcs_faults.py::test_pause_resume_keeps_the_formation_together``
positioning                  ``test_rtk.py`` (corrections lost, fix lost)
overhead failsafe            ``test_overheads.py``
===========================  ====================================================================
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np
import pytest

from planning.return_proof import ReturnParams, stop_distance

from .gcs_helpers import fly_sim
from .load import slowdown
from .truth import common_grid, min_separation

MISSION = "bridge-alignment"


def course(mp, a: int, b: int, t: float, dur: float, closing: float) -> str:
    """``dir=..,mps=..`` of a rogue setpoint for UAV ``a`` (1-based) from mission time t (s) for
    dur s: its planned mean horizontal velocity over that window plus ``closing`` m/s toward UAV
    ``b`` (toward b's planned position at t).  Compass degrees, m/s."""
    tj = mp.trajectories
    p0, _ = tj.sample_at(t)
    p1, _ = tj.sample_at(t + dur)
    v = (p1[a - 1, :2] - p0[a - 1, :2]) / dur  # ENU (east, north) m/s
    u = p0[b - 1, :2] - p0[a - 1, :2]
    v = v + closing * u / np.linalg.norm(u)
    return f"dir={math.degrees(math.atan2(v[0], v[1])) % 360:.1f},mps={np.linalg.norm(v):.2f}"


@dataclasses.dataclass(frozen=True)
class Case:
    rule: str
    vehicles: list[int]
    fault: Callable  # mp -> fault spec
    execution: dict
    constraints: dict = dataclasses.field(default_factory=dict)
    fence: bool = True  # the vehicles' own fence (off where it would end the fault first: mode rule)
    within_s: float = 1.0  # detection at most this long after the truth crossed the rule's limit
    rogue: tuple[int, ...] = ()  # vehicles following the rogue setpoint (not expected to hold at once)


# The plan at mission time 6: UAV1 leads at (25.9, 73.4), UAV2 behind it to the north-west,
# UAV3 behind it to the south-west, all flying east at about 3 m/s.
CASES = [
    Case("tracking", [1], lambda mp: "rogue-setpoint:1@6+3,up=2", {}, rogue=(1,)),
    # a climb at 3 m/s out of the 15 m band (+1 m tolerance) before it is 20 m off its setpoint
    Case("altitude", [1], lambda mp: "rogue-setpoint:1@6+4,up=3", {"tracking_abort": 20.0}, rogue=(1,)),
    Case("battery", [2], lambda mp: "low-battery:2@6,pct=15", {}),
    # UAV2 runs west (away from the others) past a d_com made 8 m for this flight
    Case("comm_range", [1, 2], lambda mp: "rogue-setpoint:2@6+3,dir=270,mps=3", {"tracking_abort": 20.0},
         constraints={"d_com": 8.0}, rogue=(2,)),
    # UAV2 runs west out of the workspace from its start (x ~ 0 m); its own fence (the workspace
    # shrunk by 2 m) would switch it out of GUIDED first, so that fence is off
    Case("geofence", [2], lambda mp: "rogue-setpoint:2@1+5,dir=270,mps=4", {"tracking_abort": 40.0},
         fence=False, rogue=(2,)),
    # UAV2 closes on UAV3 at 3 m/s for 1 s: the prediction (1 s ahead) sees the pair's limit go
    Case("predicted_separation", [2, 3], lambda mp: "rogue-setpoint:2@6+1," + course(mp, 2, 3, 6.0, 1.0, 3.0), {},
         rogue=(2,)),
    # UAV2 closes on UAV3 slowly with prediction off; the tracking rules are widened (and the clock
    # kept running) so nothing but the measured separation can see it
    Case("separation", [2, 3], lambda mp: "rogue-setpoint:2@6+5," + course(mp, 2, 3, 6.0, 5.0, 0.55),
         {"prediction_horizon": 0.0, "tracking_abort": 20.0, "tracking_tolerance": 19.0}, rogue=(2,)),
]


def _prepare(mp, case: Case):
    """The plan with the case's constraint overrides (nothing re-planned) and its execution settings."""
    m = mp.mission
    if case.constraints:
        m = m.model_copy(update={"constraints": m.constraints.model_copy(update=case.constraints)})
        mp = dataclasses.replace(mp, mission=m)
    execution = dict(case.execution, abort_action="land")
    if not case.fence:
        execution["fence"] = m.execution.fence.model_copy(update={"enabled": False})
    return mp, execution


def _truth_crossing(case: Case, mp, grid, pos, limit: float) -> float | None:
    """Epoch s at which the truth first broke the rule's limit (None where truth cannot say);
    ``limit`` is the one the monitor reported (for separation: 2 r_Q + margin widened by the
    vehicles' reported accuracy)."""
    m = mp.mission
    c, x = m.constraints, m.execution
    if case.rule == "altitude":
        bad = np.any(pos[:, :, 2] > c.z_max + x.altitude_tolerance, axis=0)
    elif case.rule == "comm_range":
        a, b = (v - 1 for v in case.vehicles)
        bad = np.linalg.norm(pos[a] - pos[b], axis=1) > c.d_com
    elif case.rule == "geofence":
        e0, e1, n0, n1 = m.workspace.bounds_enu()
        g = x.geofence_margin
        e, n = pos[:, :, 0], pos[:, :, 1]
        bad = np.any((e < e0 - g) | (e > e1 + g) | (n < n0 - g) | (n > n1 + g), axis=0)
    elif case.rule == "separation":
        a, b = (v - 1 for v in case.vehicles)
        bad = np.linalg.norm(pos[a] - pos[b], axis=1) < limit
    else:
        return None
    return float(grid[np.argmax(bad)]) if bad.any() else None


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c.rule for c in CASES])
async def test_rule_fires_alone(planned, tmp_path, case: Case):
    mp, execution = _prepare(planned(MISSION), case)
    fault = case.fault(mp)
    f = await fly_sim(mp, tmp_path, faults=(fault,), **execution, fast=True)
    s = f.summary
    assert f.result.outcome == "aborted" and f.result.exit_code == 4, s["abort_reason"]
    assert s["abort_rule"] == case.rule, f"{fault}: {s['abort_rule']} fired ({s['abort_reason']}), not {case.rule}"
    assert s["abort_vehicles"] == case.vehicles, s["abort_reason"]
    # from the sample that broke the rule to every hold sent; scaled as the suite's few wall-time
    # bounds are (tests/load.py): 56 ms alone, 253 ms once on a fresh-clone CI at five workers
    assert s["abort_latency_ms"] < 200 * slowdown(), s["abort_latency_ms"]
    [safety] = f.events_of("safety")
    assert safety["rule"] == case.rule
    abort = f.events_of("abort")[0]
    assert abort["held"] == [1, 2, 3], "not every vehicle was sent its hold"
    start = f.events_of("mission_start")[0]["t"]
    fault_t = float(fault.split("@")[1].split("+")[0].split(",")[0])
    assert abort["t"] > start + fault_t, "aborted before the fault"
    grid, pos = common_grid(f.truth, airborne_only=False)
    crossed = _truth_crossing(case, mp, grid, pos, safety["limit"])
    if crossed is not None:
        # the truth broke the limit, and the GCS aborted within the telemetry's delay of it
        assert crossed - 0.3 <= abort["t"] <= crossed + case.within_s, (
            f"abort {abort['t'] - crossed:+.2f} s from the truth crossing")
    else:
        assert abort["t"] - (start + fault_t) <= 3.5, "abort more than 3.5 s after the fault began"
    # the vehicles the GCS still controls hold at once (the rogue follows its stream until it
    # ends); after a separation abort the pair is split apart instead (abort_split)
    split = case.vehicles if "separation" in case.rule else []
    for n in range(3):
        tr = f.truth[n]
        land_t = tr["t"][(tr["t"] > abort["t"]) & (tr["mode"] == "LAND")]
        assert land_t.size, f"UAV{n + 1} never landed by the GCS's command"
        hold_s = mp.mission.execution.abort_hold_s
        assert land_t[0] >= abort["t"] + hold_s - 0.2, f"UAV{n + 1} landed without holding"
        if n + 1 not in case.rogue and n + 1 not in split:
            # it stopped near where it was: the hold lies where the fastest UAV's braking along
            # the plan ends, so no vehicle goes on farther than that braking from the plan's
            # speed (the return proof's stop_distance: 2.85 m from 3 m/s, where ArduCopter 4.7
            # SITL brakes in 2.8 m) and its tracking error at the abort (0.5 m).  Flying on at
            # 3 m/s it would have gone 6 m.  (A fixed 2.5 m asked the simulated vehicle to brake
            # harder than the firmware does.)
            here = lambda t: tr["enu"][np.searchsorted(tr["t"], t), :2]  # noqa: E731
            moved = float(np.linalg.norm(here(land_t[0]) - here(abort["t"])))
            v_plan = float(np.linalg.norm(mp.trajectories.sample_at(abort["clock"])[1][:, :2], axis=-1).max())
            reach = stop_distance(v_plan, ReturnParams.from_mission(mp.mission)) + 0.5
            assert moved < reach, (f"UAV{n + 1} went on {moved:.1f} m after the abort instead of holding "
                                   f"(braking from the plan's {v_plan:.1f} m/s: {reach:.2f} m)")
    if split:
        a, b = (v - 1 for v in split)
        d = np.linalg.norm(pos[a] - pos[b], axis=1)
        at = lambda t: float(np.interp(t, grid, d))  # noqa: E731
        assert at(abort["t"] + 2.5) > at(abort["t"]) + 0.5, "the pair was not split apart"
    # every vehicle lands (the abort action) and ends down and disarmed
    for n, tr in enumerate(f.truth):
        assert tr["landed"][-1] == 1 and tr["armed"][-1] == 0, f"UAV{n + 1} did not end landed and disarmed"
    _, air = common_grid(f.truth)
    assert min_separation(air) >= 2 * mp.mission.constraints.r_q, "two UAVs came within 2 r_Q"


@pytest.mark.slow
async def test_separation_abort_in_a_line_parts_the_pair_clear_of_the_third(planned, tmp_path):
    """A separation abort between the lead and the middle UAV of a line of three (the alignment
    mission at t 26-28, spaced 2 m along the track): the pair parts (the middle one, whose RTL is
    higher, rises ``abort_split``), and neither comes within the pair limit of the third UAV.

    A gusty rehearsal once saw the middle UAV driven into the third (0.53 m): the return guard
    stopped it where it was as it closed on the lead, so it braked past that point and came back
    onto the third's hold, and the split's climb was undone."""
    mp, execution = _prepare(planned(MISSION), CASES[-1])
    fault = "rogue-setpoint:1@26+4," + course(mp, 1, 2, 26.0, 4.0, 0.55)
    f = await fly_sim(mp, tmp_path, faults=(fault,), **execution, fast=True)
    s = f.summary
    assert s["abort_rule"] == "separation" and s["abort_vehicles"] == [1, 2], s["abort_reason"]
    abort = f.events_of("abort")[0]
    grid, pos = common_grid(f.truth, airborne_only=False)
    d = lambda a, b: np.linalg.norm(pos[a] - pos[b], axis=1)  # noqa: E731
    at = lambda x, t: float(np.interp(t, grid, x))  # noqa: E731
    after = grid >= abort["t"]
    limit = f.executor.return_proof.pair_limit_m
    for a, b in ((0, 2), (1, 2)):
        worst = float(d(a, b)[after].min())
        assert worst >= limit, f"UAV{a + 1} and UAV3 came {worst:.2f} m apart after the abort (limit {limit:.2f} m)"
    assert at(d(0, 1), abort["t"] + 2.5) > at(d(0, 1), abort["t"]) + 0.5, "the pair was not split apart"
    z2 = pos[1, :, 2]
    split = mp.mission.execution.abort_split
    assert at(z2, abort["t"] + 2.0) >= at(z2, abort["t"]) + split - 0.5, "the middle UAV's climb apart was undone"
    for n, tr in enumerate(f.truth):
        assert tr["landed"][-1] == 1 and tr["armed"][-1] == 0, f"UAV{n + 1} did not end landed and disarmed"
    _, air = common_grid(f.truth)
    assert min_separation(air) >= 2 * mp.mission.constraints.r_q
