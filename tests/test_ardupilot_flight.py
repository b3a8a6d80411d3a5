"""The whole flight on real ArduCopter SITL (skips, saying why, without the binary).

``formation-gcs sitl --ardupilot`` starts three real arducopter instances at the start slots and
``formation-gcs run --fleet`` flies the mission on them: preflight sets the proven return
parameters under the firmware's own names, the transition's t1–t4 come within a second of the
plan, the vehicles' own messages and mode names reach the logs, and everyone comes home.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from .return_flights import ROOT
from .sitl_cli import sitl_cli

MISSION = str(ROOT / "missions" / "bridge-alignment.yaml")


@pytest.mark.slow
def test_alignment_mission_flies_on_real_arducopter_sitl(tmp_path):
    from sitl.fleet import find_arducopter

    binary = find_arducopter()
    if binary is None:
        pytest.skip("no ArduPilot SITL: put arducopter on PATH or set ARDUPILOT_SITL to run this test")
    fleet_file = tmp_path / "fleet.yaml"
    with sitl_cli(MISSION, fleet_file, "--ardupilot", binary):
        assert fleet_file.exists(), "the SITL fleet never became ready"
        log = tmp_path / "log"
        run = subprocess.run([sys.executable, "-m", "gcs.cli", "run", MISSION, "--fleet", str(fleet_file),
                              "--log", str(log), "--preflight-wait", "120"], cwd=ROOT, capture_output=True,
                             text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    summary = json.loads((log / "summary.json").read_text())
    assert summary["outcome"] == "completed" and not summary["crashed"]
    for tr in summary["transitions"]:
        for key, planned in tr["planned"].items():
            assert abs(tr["actual"][key] - planned) < 1.0, (key, tr)
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    items = {(e["sysid"], e["name"]): e for e in events if e["kind"] == "preflight_item"}
    proof = summary["return_proof"]
    for sysid in (1, 2, 3):
        slot = sysid - 1
        assert items[(sysid, "param RTL_ALT")]["ok"]
        assert f"is {proof['rtl_heights_m'][slot] * 100:g}" in items[(sysid, "param RTL_ALT")]["reason"]
        assert f"is {proof['fs_gcs_timeouts_s'][slot]:g}" in items[(sysid, "param FS_GCS_TIMEOUT")]["reason"]
    texts = [e["text"] for e in events if e["kind"] == "statustext"]
    assert any("Arming motors" in t or "ArduCopter" in t for t in texts), texts[:20]
    with open(log / "telemetry-1.csv") as fh:
        modes = {row["mode"] for row in csv.DictReader(fh)}
    assert {"GUIDED", "RTL"} <= modes, modes
    assert summary["vehicles"] == {"1": "landed, disarmed", "2": "landed, disarmed", "3": "landed, disarmed"}
