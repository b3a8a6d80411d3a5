"""Preflight refusals the README promises, through the CLI (issue 26, item 3): exit 5, one line per
vehicle and item that names the value and what the mission needs, nothing armed (judged on the
simulated vehicles' ground truth, not on what the GCS believed)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from .sitl_cli import ROOT

CASES = {
    # every vehicle 30 % at take-off: the alignment mission needs its reserve plus the flight
    "battery below the mission's need": (["--battery", "30"], [
        "preflight NO: sim-1 (sysid 1): battery - 29 %, mission needs 40 %",
        "preflight NO: sim-2 (sysid 2): battery - 29 %, mission needs 40 %",
        "preflight NO: sim-3 (sysid 3): battery - 29 %, mission needs 40 %"]),
    # the staggered RTL heights are the return proof's: a vehicle that will not take its own is refused
    "RTL_ALT write refused": (["--sim-refuse-param", "2:RTL_ALT"], [
        "preflight NO: sim-2 (sysid 2): param RTL_ALT - is 1500, mission needs 2300 (the write was not taken"]),
    # ... and so is one that will not take its place in the failsafe departure order
    "FS_GCS_TIMEOUT write refused": (["--sim-refuse-param", "1:FS_GCS_TIMEOUT"], [
        "preflight NO: sim-1 (sysid 1): param FS_GCS_TIMEOUT - is 5, mission needs 21 (the write was not taken"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_preflight_refusal_is_exit_5_one_line_each_and_nothing_armed(case, tmp_path):
    extra, lines = CASES[case]
    log, truth = tmp_path / "log", tmp_path / "truth"
    p = subprocess.run([sys.executable, "-m", "gcs.cli", "run", "missions/bridge-alignment.yaml", "--sim", "--log",
                        str(log), "--truth-dir", str(truth), "--ready-delay", "1", "--quiet", "--preflight-wait", "10",
                        *extra], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert p.returncode == 5, p.stdout + p.stderr
    for line in lines:
        assert line in p.stdout, p.stdout
    assert p.stdout.count("preflight NO") == len(lines), p.stdout
    assert "Traceback" not in p.stdout + p.stderr
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    assert not any(e["kind"] == "command" and e["command"] in ("arm", "takeoff") for e in events)
    for k in (1, 2, 3):  # what really happened: no vehicle's motors ever armed
        with open(truth / f"truth-{k}.csv") as fh:
            rows = list(csv.DictReader(fh))
        assert rows and all(r["armed"] in ("0", "0.0", "False") for r in rows), (k, {r["armed"] for r in rows})
