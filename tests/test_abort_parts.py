"""The abort's parts stepped without a flight: where each vehicle holds (gcs/flight/abort_holds.py)
and how each vehicle's flight ended (gcs/flight/endings.py).  Plans are the shipped missions';
vehicle states are built by hand on the plan, ENU metres, monotonic seconds."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from gcs.flight.abort_holds import AbortHolds, StreamNow
from gcs.flight.endings import Endings
from gcs.flight.safety import SafetyLimits
from gcs.link.vehicle_state import VehicleState
from planning.return_proof import hold_time


def _fleet_on_plan(mp, clock: float, now: float):
    """Three vehicles exactly on their planned positions and velocities at plan time ``clock``."""
    pos, vel = mp.trajectories.sample_at(clock)
    out = []
    for slot in range(mp.trajectories.n_uavs):
        st = VehicleState(sysid=slot + 1, name=f"sim-{slot + 1}", slot=slot)
        st.enu, st.vel_enu = np.array(pos[slot]), np.array(vel[slot])
        st.last_heard = st.last_position = now
        st.mode = "GUIDED"
        out.append(SimpleNamespace(sysid=slot + 1, state=st, cfg=SimpleNamespace(slot=slot)))
    return out, {v.sysid: (v.state.enu, v.state.vel_enu) for v in out}


def _holds(mp, vehicles, events):
    m = mp.mission
    log = SimpleNamespace(event=lambda kind, **f: events.append((kind, f)))
    return AbortHolds(mp.trajectories, m.site(), lambda: mp.return_proof, SafetyLimits.from_mission(m, mp.positioning),
                      m.execution, m.constraints.max_accel, {v.sysid: v.cfg.slot for v in vehicles},
                      {v.sysid: v.state for v in vehicles}, log)


def _stream(clock, setpoints):
    return StreamNow(True, clock, lambda t: (clock, 1.0), {s: 0.1 for s in setpoints}, setpoints, 0.2)


def test_in_the_open_the_formation_holds_where_braking_along_the_plan_ends(planned):
    mp = planned("bridge-rotation")
    now = time.monotonic()
    vehicles, sp = _fleet_on_plan(mp, 5.0, now)
    events = []
    ah = _holds(mp, vehicles, events)
    sent = ah.plan(vehicles, "operator", [], now, stream=_stream(5.0, sp))
    t_hold = hold_time(mp.trajectories, 5.0, mp.return_proof.params)
    assert 5.0 < t_hold < 8.0 and not ah.far and ah.routes == {}
    plan_at_hold = mp.trajectories.sample_at(t_hold)[0]
    for v in vehicles:  # each at its own slot of the plan at the hold time: the plan's separations
        assert np.allclose(sent[v.sysid], plan_at_hold[v.cfg.slot]) and np.allclose(ah.holds[v.sysid], sent[v.sysid])
    # a separation abort of 1 and 2 parts them: the higher RTL height rises, the other descends
    parted = ah.plan(vehicles, "separation", [1, 2], now, stream=_stream(5.0, sp))
    split = mp.mission.execution.abort_split
    heights = mp.return_proof.heights
    hi, lo = (1, 2) if heights[0] > heights[1] else (2, 1)
    assert parted[hi][2] == pytest.approx(plan_at_hold[hi - 1][2] + split)
    assert parted[lo][2] == pytest.approx(max(plan_at_hold[lo - 1][2] - split, 2.0))
    before = np.linalg.norm(plan_at_hold[0][:2] - plan_at_hold[1][:2])
    assert np.linalg.norm(parted[1][:2] - parted[2][:2]) == pytest.approx(before + split, abs=1e-6)
    assert np.allclose(parted[3], plan_at_hold[2])  # the third holds on the plan


def test_under_the_deck_the_hold_moves_on_along_the_plan_in_lockstep_waypoints(planned):
    mp = planned("bridge-rotation")
    (lo, hi), = [w for w in [(a, b) for a, b in mp.return_proof.covered] if w[1] - w[0] > 2.0][:1]
    clock = lo + 1.0  # under the deck
    now = time.monotonic()
    vehicles, sp = _fleet_on_plan(mp, clock, now)
    ah = _holds(mp, vehicles, [])
    sent = ah.plan(vehicles, "operator", [], now, stream=_stream(clock, sp))
    assert ah.far and sorted(ah.routes) == [1, 2, 3]
    lengths = {len(r) for r in ah.routes.values()}
    assert len(lengths) == 1 and lengths.pop() >= 2  # the same plan-time waypoints for all
    for v in vehicles:
        assert np.allclose(sent[v.sysid], ah.routes[v.sysid][0])  # the first waypoint is sent now
        assert np.allclose(ah.holds[v.sysid], ah.routes[v.sysid][-1])
        assert not ah.climb_blocked(v.sysid, ah.holds[v.sysid])  # from the hold, the climb is clear
    t_end = hold_time(mp.trajectories, clock, mp.return_proof.params, None, mp.return_proof.covered)
    assert t_end >= hi - 1e-9


def test_each_ending_in_words_and_the_ones_left_armed():
    e = Endings()
    down = VehicleState(sysid=1, name="sim-1", slot=0)
    down.armed, down.mode = False, "LAND"
    up = VehicleState(sysid=2, name="sim-2", slot=1)
    up.armed, up.mode, up.rel_alt = True, "GUIDED", 10.0
    pilot = VehicleState(sysid=3, name="sim-3", slot=2)
    pilot.armed, pilot.mode, pilot.rel_alt = True, "LOITER", 12.0
    states = {1: down, 2: up, 3: pilot}
    assert e.still_armed(states, [1, 2]) == [2]
    e.judge(states, [1, 2], {3: "LOITER"}, lambda s: f" [fence {s}]")
    assert e.results == {1: "landed, disarmed [fence 1]", 2: "NOT confirmed down: GUIDED, armed True, 10.0 m [fence 2]",
                         3: "left to its pilot/failsafe in LOITER; still armed (LOITER, 12.0 m) [fence 3]"}
    assert list(e.armed_at_end) == [2, 3] and "NOT confirmed down" in e.armed_at_end[2]
