"""Flying under the bridge deck (issue 11, point 4): a vehicle that does not take the brake
failsafe aborts the mission as the brake window opens, and the GCS's own return flies out from
under the deck before it climbs; judged on ground truth."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from planning.mission_files import load_mission

from .gcs_helpers import SIM_FAST
from .load import cpu_slot
from .truth import common_grid, load_truth, min_separation, obstacle_intrusions

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "bridge-rotation.yaml"


@pytest.mark.slow
def test_a_vehicle_that_refuses_the_brake_failsafe_aborts_before_the_deck(tmp_path, bundle):
    log, truth_dir = tmp_path / "log", tmp_path / "truth"
    cmd = [sys.executable, "-m", "gcs.cli", "run", "--plan", str(bundle("bridge-rotation")), "--sim", "--log", str(log), "--truth-dir",
           str(truth_dir), "--ready-delay", "1", "--quiet", "--sim-refuse-param", "2:FS_GCS_ENABLE=7"]
    for prm in SIM_FAST:
        cmd += ["--sim-param", prm]
    with cpu_slot():  # on simulated time: the subject is the GCS's rule, not the link
        p = subprocess.run([*cmd, "--fast"], cwd=ROOT, capture_output=True, text=True, timeout=400)
    assert p.returncode == 4, p.stdout + p.stderr
    summary = json.loads((log / "summary.json").read_text())
    assert summary["abort_rule"] == "overhead_failsafe", summary["abort_reason"]
    assert "sim-2 (sysid 2) (holds 1): FS_GCS_ENABLE is not 7" in summary["abort_reason"]
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    window = summary["overhead_failsafe"]["windows_s"][0]
    abort = next(e for e in events if e["kind"] == "abort")
    assert window[0] - 0.2 <= abort["clock"] <= window[0] + 0.5, (abort, window)   # as the window opens
    asked = [e for e in events if e["kind"] == "gcs_failsafe" and e["want"] == 7]
    assert {e["sysid"]: e["held"] for e in asked} == {1: 7, 2: 1, 3: 7}
    # the others get their RTL failsafe back before the return climbs: nobody is left braking
    assert summary["overhead_failsafe"]["held"] == {"1": 1, "2": 1, "3": 1}
    m = load_mission(MISSION)
    truth = [load_truth(truth_dir / f"truth-{n}.csv", m.frame) for n in (1, 2, 3)]
    _, pos = common_grid(truth)
    assert min_separation(pos) >= 2 * m.constraints.r_q
    assert obstacle_intrusions(pos, m.site(), m.constraints.r_q) == []
    for tr in truth:
        assert tr["landed"][-1] == 1 and tr["armed"][-1] == 0
