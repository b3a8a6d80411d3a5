"""A proven return, flown (issue: faults end well): Ctrl-C and a killed GCS mid-transition,
judged on the simulators' ground truth.  benchmarks/abort_returns.py flies every T from 18 to 30 s."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import pytest

from planning.mission import load_mission

from .return_flights import ROOT, ctrl_c, killed

MISSION = str(ROOT / "missions" / "bridge-alignment.yaml")


@pytest.mark.slow
def test_ctrl_c_in_the_transition_holds_together_and_returns_in_turn(tmp_path):
    m = load_mission(MISSION)
    r = ctrl_c(MISSION, 25.0, tmp_path, fast=True)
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


@pytest.mark.slow
def test_gcs_killed_under_the_deck_vehicles_hover_and_after_it_they_return_one_by_one(tmp_path):
    """Two fleets flown at once (real time, mostly waiting), the GCS of each killed:

    - at 25 s the formation is under the bridge deck (brake window 22-30 s): each vehicle holds
      FS_GCS_ENABLE 7, so its failsafe brakes and hovers where its run-on stopped it, for the
      pilot, rather than climbing into the deck on its RTL;
    - at 31 s (out from under the deck, the window closed, the line still restoring) they hold
      FS_GCS_ENABLE 1 again and return home one by one on their own RTL."""
    m = load_mission(MISSION)
    with ThreadPoolExecutor(2) as pool:
        # wait_s: every FS_GCS_TIMEOUT (5, 13, 21 s) has passed and the vehicles have braked
        under = pool.submit(killed, MISSION, 25.0, tmp_path, True, 26.0)
        after = pool.submit(killed, MISSION, 31.0, tmp_path, True)
        r, q = under.result(), after.result()
    assert "error" not in r, r
    assert r["min_clearance_m"] >= m.constraints.r_q, r   # the deck included: nobody climbed into it
    assert r["min_separation_m"] >= 2 * m.constraints.r_q, r
    assert r["max_rise_m"] < 1.0 and r["max_drift_m"] < 8.0, r   # braked and hovering, not returning
    assert not r["all_down"], r
    assert "error" not in q, q
    assert q["min_separation_m"] >= 2 * m.constraints.r_q, q
    assert q["min_clearance_m"] >= m.constraints.r_q, q
    assert q["all_down"] and q["worst_home_m"] < 2.0, q
