"""The same flight, fast or slow (issue 30, item 2), for the faults: a link drop, a GPS loss and a
Ctrl-C, each flown on bridge-alignment (seed 3) in real time and again on simulated time, held to
the agreement of ``tests/agreement.py`` (the calm case is the main job's, the gusts the real-time
rehearsal's)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from .agreement import assert_agree, fast_twin, fly, flown
from .gcs_helpers import SIM_FAST
from .load import slowdown

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "bridge-alignment.yaml"

# the suite's quicker climbs, descents and landings (tests/gcs_helpers.SIM_FAST), on both sides:
# 35-45 s less of each real-time flight, and the return's end is not what these cases are about
QUICK = [a for p in SIM_FAST for a in ("--sim-param", p)]
CASES = {
    # at the vehicles' own speeds: with the quicker climbs UAV 2's own failsafe return passes
    # UAV 1 at 3.0 m, and the two sides parted by 0.033 m there on an unloaded machine
    "link-drop": ["--inject", "link-drop:2@4+8"],
    "gps-loss": ["--inject", "gps-loss:3@1.5+5", "--wind", "3@200", *QUICK],
    "ctrl-c": ["--interrupt-at", "1.0", *QUICK],
}
EXPECTED = {"link-drop": ("aborted", "link_lost"), "gps-loss": ("aborted", "positioning"),
            "ctrl-c": ("aborted", "operator")}
# The GPS loss comes 1.5 s into the mission, while the formation is still slow: at 10.3 s the
# loss fell between the two paths' 2 Hz GPS report beats (0.115 s apart) and they aborted 0.39 s
# apart, and at 10.6 s the real path's own skew (holds reaching the vehicles some 15 ms apart,
# at 3 m/s) still closed pair 1-2 by 4-5 cm while braking (docs/method.md, "Simulated time").
# Chosen away from a knife edge.  A Ctrl-C while the formation flies at 3 m/s brakes each vehicle
# from where its tick left it: at 12 s a loaded CI's real-time run came 0.08 m closer than its
# fast twin (3.48 against 3.56 m), so the case stops the formation a second into the mission,
# still slow.  Where the abort falls inside the alignment's 1.8 m column under
# the deck (Ctrl-C at 24 s, GPS loss at 23 s), which vehicle's setpoint of the tick went out before
# the hold, or whether the GPS report or the mode change is heard first, turns on a few ms; there
# two real-time runs of one seed differed by 0.15 m in true minimum separation (1.124 and
# 1.274 m), and the fast run (1.259 m) fell between them (docs/method.md, "Simulated time").


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_a_fast_run_flies_as_the_real_time_run(case, tmp_path):
    args = ["run", str(MISSION), "--sim", "--sim-seed", "3", *CASES[case]]
    real = flown(fly(args, tmp_path / "real", fast=False), tmp_path / "real", MISSION, 420)
    fast = fast_twin(args, tmp_path / "fast", MISSION)
    assert_agree(case, real, fast, EXPECTED[case])
    assert len(real["times"]) == 1
    if case == "link-drop":
        # what only real time shows: from the sample that broke the rule to every hold sent,
        # through MAVSDK and UDP (a fast run's is 0 ms); scaled as the suite's few wall-time
        # bounds are (tests/load.py): 56 ms alone, 253 ms once on a fresh-clone CI at five workers
        latency = json.loads((tmp_path / "real" / "log" / "summary.json").read_text())["abort_latency_ms"]
        assert latency < 200 * slowdown(), latency
