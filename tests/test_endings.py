"""Every flight ends on the ground, disarmed, and says so (issue 31, item 1).

A vehicle that touched down and stays armed gets an ordinary disarm; one that refuses it is
named in the report, summary.json, the TUI and the exit code (7), judged on ground truth."""

from __future__ import annotations

import asyncio
import io

import numpy as np
import pytest

from gcs.cli.run import _print_result
from gcs.flight.disarm_watch import RETRY_S, SETTLE_S, TRIES, DisarmWatch
from gcs.exit_codes import EXIT_LEFT_ARMED
from gcs.tui import make_app, plan_view
from gcs.tui.view import build_view
from gcs.tui.widgets import SafetyPanel

from .gcs_helpers import fly_sim

STILL = np.zeros(3)


def test_disarm_watch_waits_for_stillness_retries_then_gives_up():
    w = DisarmWatch()
    w.sample(1, now=0.0, landed=True, armed=True, vel_enu=np.array([0.0, 0.0, -0.5]))  # still settling
    assert w.due(0.0) == []
    w.sample(1, now=1.0, landed=True, armed=True, vel_enu=STILL)
    assert w.due(1.0 + SETTLE_S - 0.1) == []
    assert w.due(1.0 + SETTLE_S) == [1]
    t = 1.0 + SETTLE_S
    for k in range(TRIES):
        assert w.due(t) == [1], k
        w.attempted(1, t, False, "COMMAND_DENIED")
        assert w.due(t + RETRY_S - 0.1) == []
        t += RETRY_S
    assert w.due(t + 100) == [] and w.given_up() == [1]
    assert "refused 3 time(s) (COMMAND_DENIED)" in w.describe(1) and "pilot's controller" in w.describe(1)
    # not landed (or moving) is never due; a landing judged a crash is not "landed"
    w.sample(2, now=0.0, landed=False, armed=True, vel_enu=STILL)
    w.sample(3, now=0.0, landed=True, armed=True, vel_enu=np.array([0.5, 0.0, 0.0]))
    assert w.due(60.0) == []  # 1 was given up on; 2 is not landed, 3 is moving


@pytest.mark.slow
async def test_a_vehicle_that_stays_armed_is_disarmed_and_one_that_refuses_is_named(planned, tmp_path):
    mp = planned("bridge-alignment")

    async def operator(ex):  # a short flight: abort (land where they are) once the mission is under way
        while ex.phase != "mission" or ex.clock < 2.0:
            await asyncio.sleep(0.1)
        await ex.abort("operator abort (test)")

    # UAV2 lands but never disarms by itself (accepts a GCS disarm); UAV3's land detector never
    # confirms the landing, so it refuses every GCS disarm, as ArduCopter does
    f = await fly_sim(mp, tmp_path, faults=("no-auto-disarm:2@0", "land-unsettled:3@0"), operator=operator,
                      abort_action="land", fast=True)
    s = f.summary
    assert f.result.outcome == "aborted" and f.result.exit_code == EXIT_LEFT_ARMED == 7
    # ground truth: 1 disarmed itself, 2 was disarmed by the GCS, 3 is still armed on the ground
    assert [int(tr["armed"][-1]) for tr in f.truth] == [0, 0, 1]
    assert all(tr["landed"][-1] == 1 for tr in f.truth)
    disarms = f.events_of("disarm")
    assert not [e for e in disarms if e["sysid"] == 1]
    assert [e["ok"] for e in disarms if e["sysid"] == 2] == [True]
    refused = [e for e in disarms if e["sysid"] == 3]
    assert [e["ok"] for e in refused] == [False] * TRIES and all(e["error"] for e in refused)
    # the disarm came SETTLE_S after the touchdown, not at once (the firmware's own disarm goes first)
    td = {e["sysid"]: e["t"] for e in f.events_of("touchdown")}
    first = next(e for e in disarms if e["sysid"] == 2)
    assert SETTLE_S - 0.5 <= first["t"] - td[2] <= SETTLE_S + 3.0, first["t"] - td[2]
    # the run did not sit out landed_timeout (240 s) for the vehicle that refuses
    down = f.events_of("down")[0]
    assert down["t"] - td[3] <= SETTLE_S + (TRIES - 1) * RETRY_S + 10.0, down["t"] - td[3]
    assert "disarmed by the GCS" in s["vehicles"]["2"] and s["vehicles"]["1"].startswith("landed, disarmed")
    assert list(s["left_armed"]) == ["3"] and s["left_armed_with_pilot"] == {}
    assert "ARMED ON THE GROUND" in s["left_armed"]["3"] and "disarm refused 3 time(s)" in s["left_armed"]["3"]
    # the printed report names it first
    out = io.StringIO()
    _print_result(f.result, mp, None, out=out)
    lines = out.getvalue().splitlines()
    assert lines[0] == "mission bridge-alignment: ABORTED"
    assert lines[1].startswith("  STILL ARMED: vehicle 3: ARMED ON THE GROUND"), lines[:3]
    # the TUI's view of the same executor carries the banner's line
    vm = build_view(mp.mission.name, mp, f.executor.link, f.executor)
    assert len(vm.left_armed) == 1 and "ARMED ON THE GROUND" in vm.left_armed[0]


async def test_the_tui_shows_a_vehicle_left_armed_in_red_and_not_completed(planned):
    mp = planned("bridge-alignment")
    vm = plan_view(mp.mission.name, mp, None)
    vm.outcome, vm.phase = "completed", "landed"
    vm.left_armed = ["sim-3 (sysid 3): ARMED ON THE GROUND (LAND, armed True, 0.0 m): disarm refused 3 time(s)"]
    app = make_app(plan=mp, sim=True, frozen_view=vm)
    async with app.run_test(size=(160, 50)) as pilot:
        await pilot.pause(0.5)
        text = app.query_one(SafetyPanel).render()
        plain = text.plain
        assert "STILL ARMED - sim-3 (sysid 3): ARMED ON THE GROUND" in plain
        assert "MISSION COMPLETED" not in plain
        start = plain.index("STILL ARMED")
        assert any(sp.start <= start < sp.end and "red" in str(sp.style) for sp in text.spans)
        assert "STILL ARMED" in app.title
