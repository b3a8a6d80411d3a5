"""The GCS dies under the bridge deck: the vehicles brake and hover for their pilots (issue 31, item 2).

Before take-off preflight says, per vehicle, which plan windows hold it in BRAKE, how long it can
hover there and what its own battery failsafe then does; an RTL battery failsafe (it would climb
into the deck) is refused by name.  Flown: the simulated fleet on simulated time, the GCS cut
off inside the window as a killed one is (``run --fast --gcs-dies-at``), and real SITL with the
GCS SIGKILLed there, judged on ground truth until each vehicle's pilot lands it, or, for one of them, until its
low-battery failsafe does (BATT_FS_LOW_ACT 1, LAND: the end the return proof models)."""

from __future__ import annotations

import math

import pytest

from gcs.flight.brake_hover import hover_end, stacking

from .return_flights import BATTERY_RUNS_LOW, ROOT, killed_under_the_deck_fast, killed_under_the_deck_on_sitl

MISSION = str(ROOT / "missions" / "bridge-alignment.yaml")


def _braked_on_time_and_held(r: dict, late_s: float) -> None:
    """Each vehicle switched to BRAKE between 1 s before and ``late_s`` after its own FS_GCS_TIMEOUT
    (as preflight set it) from the kill, flew nothing but GUIDED and BRAKE until its pilot acted,
    drifted at most 0.5 m while braking, and none rose more than 0.5 m."""
    timeouts = {e["sysid"]: float(e["reason"].split()[1]) for e in r["preflight"]
                if e["name"] == "param FS_GCS_TIMEOUT"}
    for k, after in enumerate(r["braked_after_s"]):
        assert timeouts[k + 1] - 1.0 <= after <= timeouts[k + 1] + late_s, (k + 1, after, timeouts)
        assert set(r["modes_before_pilot"][k]) <= {"GUIDED", "BRAKE"}, r["modes_before_pilot"]
        assert r["hover_drift_m"][k] <= 0.5, r["hover_drift_m"]
    assert r["max_rise_m"] <= 0.5, r["max_rise_m"]


def test_hover_end_figures_and_the_battery_failsafe_that_would_climb_into_the_deck():
    # 99 % at take-off, the last window ends at plan 29.6 s (plan starts at -8 s, one minute of
    # take-off allowed): 99 - 5 * (37.6 + 60) / 60 = 90.9 % left, 14.2 min down to 20 %
    e = hover_end(1, "solo-1", [(21.6, 29.6)], -8.0, 99.0, 5.0, 20.0, 0, 0)
    assert math.isclose(e.battery_at_window_pct, 99.0 - 5.0 * 97.6 / 60.0)
    assert math.isclose(e.minutes, (e.battery_at_window_pct - 20.0) / 5.0)
    assert not e.climbs and "hovers on until the battery is flat, and falls" in e.describe()
    for climbing in (2, 3, 6):
        bad = hover_end(1, "solo-1", [(21.6, 29.6)], -8.0, 99.0, 5.0, 20.0, 1, climbing)
        assert bad.climbs and "climbs into the overhead" in bad.describe() and "(1 LAND, 0 none)" in bad.describe()
    assert not hover_end(1, "solo-1", [(21.6, 29.6)], -8.0, 99.0, 5.0, 20.0, 1, 1).climbs
    terminate = hover_end(1, "solo-1", [(21.6, 29.6)], -8.0, 99.0, 5.0, 20.0, 1, 5)
    assert terminate.refused and not terminate.climbs and "TERMINATE: motors off, it falls" in terminate.describe()
    assert not hover_end(1, "solo-1", [(21.6, 29.6)], -8.0, 99.0, 5.0, 20.0, 1, 1).refused


def test_stacked_vehicles_are_named_with_who_goes_out_first():
    # the return proof's (upper, lower) slot pairs: slot 1 hovers over slot 2
    labels = {0: "solo-1", 1: "solo-2", 2: "solo-3"}.__getitem__
    assert stacking(((1, 2),), 1, labels) == ((), ("solo-3",))
    assert stacking(((1, 2),), 2, labels) == (("solo-2",), ())
    assert stacking(((1, 2),), 0, labels) == ((), ())
    upper = hover_end(2, "solo-2", [(21.6, 29.6)], -8.0, 99.0, 5.0, 20.0, 1, 1, below=("solo-3",))
    lower = hover_end(3, "solo-3", [(21.6, 29.6)], -8.0, 99.0, 5.0, 20.0, 1, 1, above=("solo-2",))
    assert "it hovers over solo-3: its LAND would come down through or onto it" in upper.describe()
    assert "solo-2 hovers over it: its pilot takes it out sideways first" in lower.describe()


@pytest.mark.slow
def test_gcs_killed_under_the_deck_leaves_them_braking_until_their_pilots_land_them(tmp_path, bundle, planned):
    """On simulated time (``run --fast --gcs-dies-at``: the vehicles' failsafes, which this is
    about, fly unchanged; the real firmware's below), 2 s into the plan's first brake window; the
    pilots act 10 s after the last vehicle's FS_GCS_TIMEOUT (staggered: the return order)."""
    # vehicles 1 and 2: their pilots switch them to LAND; vehicle 3: nobody acts, and its battery
    # runs low (BATT_FS_LOW_ACT 1 on every vehicle)
    proof = planned("bridge-alignment").return_proof
    kill = proof.brake_windows[0][0] + 2.0
    r = killed_under_the_deck_fast(MISSION, tmp_path, kill_at_s=kill, pilot_at_s=kill + max(proof.fs_gcs_timeouts) + 10.0,
                                   ends={3: BATTERY_RUNS_LOW}, sim_params=("BATT_FS_LOW_ACT=1",),
                                   plan=bundle("bridge-alignment"))
    assert "error" not in r, r.get("error", "") + r.get("output", "")
    assert r["exit"] == 137, r["output"][-3000:]
    # killed inside the window preflight named (with the vehicles' own climbs: not the plan's to
    # the cent), and every vehicle hovered at least 8 s before its pilot acted
    assert r["window_s"][0] < r["killed_at_clock_s"] < r["window_s"][1], (r["window_s"], r["killed_at_clock_s"])
    assert min(r["hover_s"]) >= 8.0, r["hover_s"]
    # said before take-off, for every vehicle: the window, the hover, the battery failsafe
    said = {e["sysid"]: e for e in r["preflight"] if e["name"] == "GCS lost under the deck"}
    assert sorted(said) == [1, 2, 3] and all(e["ok"] for e in said.values())
    assert all("min of hover" in e["reason"] and "BATT_FS_LOW_ACT 1: LAND" in e["reason"] for e in said.values())
    assert all(not h["above"] and not h["below"] for h in r["said"])  # alignment: nobody hovers over another
    assert all(h["minutes"] > 5.0 for h in r["said"])
    # every vehicle braked on its own failsafe, after its own (staggered) FS_GCS_TIMEOUT, and did
    # nothing else until its pilot acted: no RTL, no climb toward the deck
    _braked_on_time_and_held(r, late_s=3.0)
    # ground truth from the kill until all were down: apart, clear of the deck and the piers,
    # landed and disarmed where their pilots put them down
    assert r["min_separation_m"] >= 2 * 0.5 and r["min_clearance_m"] >= 0.5, r
    assert r["all_down"] and r["final_armed"] == [0, 0, 0] and r["final_landed"] == [1, 1, 1], r
    assert r["max_drift_m"] <= 5.0  # landed under where they hovered (it flew on 0.5 s, then braked)
    # the hover's end as the return proof models it: each came straight down from its hover, the
    # third on its own battery failsafe
    assert "LAND" in r["modes_after_pilot"][2] and set(r["modes_after_pilot"][2]) <= {"BRAKE", "LAND"}, r
    assert all(d <= 0.5 for d in r["landing_drift_m"]), r["landing_drift_m"]


def test_gcs_killed_under_the_deck_on_real_sitl_they_brake_until_their_pilots_land_them(tmp_path):
    """The same rehearsal on three real ArduCopter 4.7 SITL instances (FS_GCS_ENABLE 7 as the
    firmware flies it), judged on the simulator's own truth (SIM_STATE) heard on the dead GCS's
    ports; vehicle 3's hover ended by the firmware's own low-voltage failsafe (BATT_FS_LOW_ACT 1)."""
    from sitl.fleet import find_arducopter

    binary = find_arducopter()
    if binary is None:
        pytest.skip("no ArduPilot SITL: put arducopter on PATH or set ARDUPILOT_SITL to run this test")
    r = killed_under_the_deck_on_sitl(MISSION, tmp_path, binary, into_window_s=2.0, hover_s=10.0, battery_sysid=3)
    assert "error" not in r, r.get("error", "") + r.get("output", "")
    said = {e["sysid"]: e for e in r["preflight"] if e["name"] == "GCS lost under the deck"}
    assert sorted(said) == [1, 2, 3] and all(e["ok"] and "min of hover" in e["reason"] for e in said.values())
    assert min(r["truth_rows"]) > 100, r["truth_rows"]  # the simulator's truth at 10 Hz, heard throughout
    assert all(h is not None and h[1] == "GUIDED" for h in r["first_heard"]), r["first_heard"]  # heard before any braked
    print({k: r[k] for k in ("braked_after_s", "hover_drift_m", "max_rise_m", "min_separation_m",
                             "min_separation_after_s", "min_separation_pair", "min_clearance_m", "landing_drift_m")})
    _braked_on_time_and_held(r, late_s=4.0)
    assert r["min_separation_m"] >= 2 * 0.5 and r["min_clearance_m"] >= 0.5, r
    assert "LAND" in r["modes_after_pilot"][2] and set(r["modes_after_pilot"][2]) <= {"BRAKE", "LAND"}, r
    assert all(d <= 0.5 for d in r["landing_drift_m"]), r["landing_drift_m"]
    assert r["all_down"] and r["final_armed"] == [0, 0, 0] and r["final_landed"] == [1, 1, 1], r
