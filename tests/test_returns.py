"""A proven return, flown (issue: faults end well): Ctrl-C and a killed GCS mid-transition,
judged on the simulators' ground truth.  benchmarks/abort_returns.py flies every T from 18 to 30 s."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from planning.mission_files import load_mission

from .return_flights import ROOT, ctrl_c, killed

MISSION = str(ROOT / "missions" / "bridge-alignment.yaml")


def _events_of(run: Path) -> list[dict]:
    return [json.loads(x) for x in (run / "log" / "events.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_ctrl_c_in_the_transition_holds_together_and_returns_in_turn(tmp_path, bundle):
    m = load_mission(MISSION)
    r = ctrl_c(MISSION, 25.0, tmp_path, fast=True, plan=bundle("bridge-alignment"), simulated=True)
    assert "error" not in r, r
    assert r["exit"] == 4
    assert r["min_separation_m"] >= 2 * m.constraints.r_q, r
    assert r["min_clearance_m"] >= m.constraints.r_q, r
    assert r["all_down"] and r["worst_home_m"] < 2.0, r
    events = [json.loads(x) for x in (tmp_path / "ctrl-c-25" / "log" / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    # hold, then the climb to the RTL heights, then home: in that order
    assert kinds.index("abort") < kinds.index("return_climb") < kinds.index("return_start")
    summary = json.loads((tmp_path / "ctrl-c-25" / "log" / "summary.json").read_text())
    assert summary["return_min_separation_m"] >= 2 * m.constraints.r_q
    assert summary["return_proof"]["feasible"]
    # pier 5's pictures had begun (UAV1's first at 24.3 s): those taken are kept and confirmed,
    # none is taken after the abort
    # (the abort event's clock is rounded to 0.01 s, photos.csv's to 0.001 s: a picture triggered in
    # the tick before the abort, at clock 25.051, was logged beside an abort "at 25.05")
    abort = next(e for e in events if e["kind"] == "abort")
    with open(tmp_path / "ctrl-c-25" / "log" / "photos.csv", newline="") as fh:
        photos = list(csv.DictReader(fh))
    ph = summary["photos"]
    assert ph["stopped"] and 0 < len(photos) == ph["triggered"] < ph["planned"], ph
    assert all(float(p["triggered_t"]) <= abort["t"] and float(p["clock_s"]) <= abort["clock"] + 0.005
               and p["confirmed"] == "1" for p in photos), (abort["t"], abort["clock"], photos)


@pytest.mark.slow
def test_a_vehicle_blown_off_its_track_under_the_deck_moves_out_with_the_formation_before_it_climbs(tmp_path, bundle):
    """A gust (9 m/s toward the south, 23.5-26 s) blows UAV 2 some 3 m off its track, toward pier 5,
    while the line passes under the deck; Ctrl-C at 26 s.  Braking where it is would leave UAV 2
    under the deck, and the climb to its RTL height would take it into the deck (as it did before
    this was mended: -0.74 m, and 0.52 m from UAV 3).  The formation instead moves out from under
    together along the plan, UAV 2 first back to its slot, and climbs in the clear."""
    m = load_mission(MISSION)
    # on simulated time, where the flight is the same however loaded the machine: the gust takes
    # UAV 2 2.6 m off its track by 25.0 s and past the 3 m tracking limit at 25.1 s.  (In real
    # time, Ctrl-C at 26 s, a loaded machine decided which came first: docs/method.md "Simulated time")
    r = ctrl_c(MISSION, 25.0, tmp_path, True, ("--inject", "gust:2@23.5+2.5,mps=9,dir=180"),
               plan=bundle("bridge-alignment"), simulated=True)
    assert "error" not in r, r
    assert r["exit"] == 4
    [abort] = [e for e in _events_of(tmp_path / "ctrl-c-25") if e["kind"] == "abort"]
    assert abort["rule"] == "operator", abort  # the Ctrl-C, before the tracking limit
    assert r["min_clearance_m"] >= m.constraints.r_q + m.execution.return_margin, r  # the deck included
    assert r["min_separation_m"] >= 2 * m.constraints.r_q, r
    assert r["all_down"] and r["worst_home_m"] < 2.0, r
    events = _events_of(tmp_path / "ctrl-c-25")
    out = [e for e in events if e["kind"] == "hold_out_from_under"]
    assert [(e["sysid"], e["ok"]) for e in out] == [(2, True)], out
    assert out[0]["tracking_error_m"] > 2 * m.execution.tracking_tolerance
    assert not [e for e in events if e["kind"] == "climb_blocked"]
    assert "out from under the overhead: sim-2 (sysid 2) is off its setpoint" in r["output"]  # the operator sees it
    kinds = [e["kind"] for e in events]
    assert kinds.index("abort") < kinds.index("hold_reached") < kinds.index("return_climb")
    steps = [e for e in events if e["kind"] == "command" and e["command"] == "route_setpoint"]
    assert {e["sysid"] for e in steps} == {1, 2, 3}  # all three went out together, step by step


@pytest.mark.slow
def test_an_abort_in_a_gust_under_the_deck_moves_out_along_the_plan(tmp_path, bundle):
    """The same gust, Ctrl-C at 24.5 s while it blows UAV 2 toward pier 5 and UAV 2 is still
    near its setpoint: the hold lies ahead along the plan, out from under the deck, and the
    formation goes there through the plan's own waypoints, in lockstep.  Sent there as one far
    setpoint, each vehicle would fly a straight line at WPNAV_SPEED, and the gust would have UAV
    2's straight line to itself (with a vehicle as slow to turn as the firmware: into pier 5)."""
    m = load_mission(MISSION)
    r = ctrl_c(MISSION, 24.5, tmp_path, True, ("--inject", "gust:2@23.5+2.5,mps=9,dir=180"),
               plan=bundle("bridge-alignment"), simulated=True)
    assert "error" not in r, r
    assert r["min_clearance_m"] >= m.constraints.r_q + m.execution.return_margin, r
    assert r["min_separation_m"] >= 2 * m.constraints.r_q, r
    assert r["all_down"] and r["worst_home_m"] < 2.0, r
    events = [json.loads(x) for x in (tmp_path / "ctrl-c-24.5" / "log" / "events.jsonl").read_text().splitlines()]
    [abort] = [e for e in events if e["kind"] == "abort"]
    assert abort["routed"] == [1, 2, 3], abort
    steps = [e for e in events if e["kind"] == "command" and e["command"] == "route_setpoint"]
    assert {e["sysid"] for e in steps} == {1, 2, 3}


@pytest.mark.slow
def test_gcs_killed_just_out_from_under_the_deck_they_return_home_one_by_one(tmp_path, bundle):
    """The GCS killed at 31 s (out from under the deck, its brake window 22-30 s closed, the line
    still restoring): the vehicles hold FS_GCS_ENABLE 1 again and return home one by one on their
    own RTL, apart and clear of the deck.  A kill inside the window (they brake and hover for
    their pilots, nobody climbs into the deck) is ``tests/test_brake_hover.py``'s flight."""
    m = load_mission(MISSION)
    # on simulated time: the GCS cut off as a killed one is (the vehicles' failsafes, which this is
    # about, fly unchanged; a GCS that leaves a real-time flight to them: tests/test_gcs_shutdown.py)
    q = killed(MISSION, 31.0, tmp_path, True, plan=bundle("bridge-alignment"), simulated=True)
    assert "error" not in q, q
    assert q["exit"] == 137 and "the GCS died (--gcs-dies-at)" in q["output"], q
    assert q["min_separation_m"] >= 2 * m.constraints.r_q, q
    assert q["min_clearance_m"] >= m.constraints.r_q, q
    assert q["all_down"] and q["worst_home_m"] < 2.0, q
