"""The return guard on a real link (gcs/flight/return_guard.py): two simulated ArduCopters in
LAND, closer than the guard's pair limit, through the real MAVSDK client over UDP loopback.  The
guard stops one of them (MAVSDK's hold: the vehicle leaves LAND for its hold mode) and holds it
while the other lands, then sends it on down; judged on the simulators' ground truth."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from gcs.flight.return_guard import ReturnGuard
from gcs.flight.safety import SafetyLimits
from gcs.link.fleet_file import parse_fleet
from gcs.link.fleet_link import FleetLink
from gcs.records.mission_log import MissionLog
from planning.frames import LocalFrame
from planning.mission_files import load_mission

from .conftest import MISSIONS
from .sim_helpers import HOME, make_fleet, read_truth

ALT = 6.0  # m: both take off to this


async def until(cond, timeout: float):
    """Poll ``cond()`` every 0.1 s until it is true or ``timeout`` s have passed; its last value."""
    deadline = asyncio.get_running_loop().time() + timeout
    while not (v := cond()) and asyncio.get_running_loop().time() < deadline:
        await asyncio.sleep(0.1)
    return v


@pytest.mark.slow
async def test_the_guard_stops_one_of_two_landing_vehicles_that_are_too_close(tmp_path):
    m = load_mission(MISSIONS / "bridge-alignment.yaml")
    fleet = make_fleet(2, tmp_path)  # homes 5 m apart, north-south
    fleet.start()
    events: list[tuple[str, dict]] = []
    try:
        assert await asyncio.to_thread(fleet.wait_ready, 20) == []
        link = FleetLink(parse_fleet(fleet.fleet_dict()), LocalFrame(HOME[0], HOME[1], 0.0))
        async with link:
            assert await link.wait_discovered(15) == [] and await link.wait_telemetry(15) == []
            for name, call in (("arm", lambda v: v.action.arm()),
                               ("alt", lambda v: v.action.set_takeoff_altitude(ALT)),
                               ("takeoff", lambda v: v.action.takeoff())):
                assert all(r.ok for r in (await link.for_all(name, call)).values()), name
            assert await until(lambda: all(s.rel_alt > ALT - 0.4 for s in link.states.values()), 30)
            # 5 m apart is "too close" for this guard: its pair limit is set above it
            limits = dataclasses.replace(SafetyLimits.from_mission(m, None), min_separation=8.0)
            log = MissionLog(None, list(link.states))
            log.event = lambda kind, **f: events.append((kind, f))
            guard = ReturnGuard(link, limits, log, max_accel=m.constraints.max_accel,
                                send_hold=None, hold_sent={}, left_alone={}, pair_limit=lambda: 8.0,
                                holding=lambda: False)
            assert all(r.ok for r in (await link.for_all("land", lambda v: v.action.land())).values())
            assert await until(lambda: all(s.mode == "LAND" for s in link.states.values()), 5)
            task = asyncio.create_task(guard.run("land"))
            assert await until(lambda: guard.actions, 10), "the guard did nothing"
            (stop,) = guard.actions
            mover = stop["sysid"]
            other = ({1, 2} - {mover}).pop()
            assert stop["ok"] and stop["pair"] == [1, 2] and stop["guard"] == "stop", stop
            assert await until(lambda: link.states[mover].mode in ("BRAKE", "LOITER"), 5), link.states[mover].mode
            assert await until(lambda: link.states[other].landed == "ON_GROUND", 40)
            # the other is down (no longer a pair): the guard sends the mover on down its way
            assert await until(lambda: link.states[mover].landed == "ON_GROUND", 40), link.states[mover].mode
            task.cancel()
    finally:
        fleet.stop()
    assert [(f["guard"], f["sysid"]) for k, f in events if k == "return_guard"] == [("stop", mover), ("resume", mover)]
    truth = {s: read_truth(tmp_path / f"truth-{s}.csv") for s in (1, 2)}
    down_at = next(r["t"] for r in truth[other] if r["t"] > truth[other][0]["t"] + 5 and -r["down"] < 0.3
                   and r["landed"] != 0)
    held = [-r["down"] for r in truth[mover] if r["t"] <= down_at]
    assert held[-1] > ALT - 2.5, held[-1]  # stopped on its way down while the other landed
    assert -truth[mover][-1]["down"] < 0.3 and -truth[other][-1]["down"] < 0.3  # both down in the end
