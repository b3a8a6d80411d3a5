"""The headless runner (``formation-gcs run``) against the simulated fleet (real mavsdk over
127.0.0.1), judged on the simulators' ground truth (issue: GCS core).  Every shipped mission is
flown to completion in ``test_solo_links.py`` (on Solo-shaped vehicles), the main job in
``test_flight_report.py``, and each in the README's wind in ``test_rehearsal.py`` (the shrink
here)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from .gcs_helpers import SIM_FAST
from .load import cpu_slot
from .truth import common_grid, load_truth, min_separation, obstacle_intrusions


@pytest.mark.slow
def test_run_cli_shrink_mission_with_rtl(tmp_path, mission_path):
    """``formation-gcs run --sim --fast`` end to end in the README's wind (west 5 m/s gusting 8:
    this is the shrink mission's proof that it is safe in it, as ``test_rehearsal.py`` gives the
    others'): exit 0, summary/events/telemetry files, true separation and clearance kept, RTL
    home.  On simulated time: its subject is the GCS's flight and the vehicles' return, which a
    fast run flies unchanged (tests/agreement.py holds it to real time); the setpoint
    stream's timing over MAVSDK is the main job's to show (tests/test_flight_report.py)."""
    log = tmp_path / "log"
    cmd = [sys.executable, "-m", "gcs.cli", "run", str(mission_path("bridge-shrink")), "--sim", "--log", str(log),
           "--truth-dir", str(tmp_path / "truth"), "--ready-delay", "1", "--wind", "5@270,gust=8",
           "--fast"] + [a for p in SIM_FAST for a in ("--sim-param", p)]
    with cpu_slot():
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "COMPLETED" in p.stdout and "transition shrink" in p.stdout
    # it says what it is doing while it flies, in order, before the final report
    said = [ln.split("] ", 1)[1] for ln in p.stdout.splitlines() if ln.startswith("[") and "] " in ln]
    order = ["preflight GO", "phase takeoff", "phase mission", "t1 of the shrink", "t4 of the shrink",
             "phase returning", "phase landed"]
    at = [next(i for i, x in enumerate(said) if x.startswith(o)) for o in order]
    assert at == sorted(at), said
    assert any(x.startswith("clock ") and "min separation" in x for x in said), said
    s = json.loads((log / "summary.json").read_text())
    for key in ("outcome", "abort_reason", "min_separation_m", "max_pair_distance_m", "max_tracking_error_m",
                "transitions", "setpoint_rate_hz", "setpoint_jitter_p99_ms"):
        assert key in s
    assert s["outcome"] == "completed" and s["abort_reason"] is None
    # the stream keeps its schedule on simulated time too: 20 Hz, no tick skipped
    assert abs(s["setpoint_rate_hz"] - 20.0) < 0.4 and s["setpoint_ticks_skipped"] == 0, s
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    assert [e["point"] for e in events if e["kind"] == "transition"] == ["t1", "t2", "t3", "t4"]
    assert any(e["kind"] == "command" and e["command"] == "rtl" for e in events)
    for sysid in (1, 2, 3):
        rows = (log / f"telemetry-{sysid}.csv").read_text().splitlines()
        assert rows[0].startswith("t,mission_t,east,north,up") and len(rows) > 300
    from planning.mission_files import load_mission
    m = load_mission(mission_path("bridge-shrink"))
    truth = [load_truth(tmp_path / "truth" / f"truth-{n}.csv", m.frame) for n in (1, 2, 3)]
    _, pos = common_grid(truth)
    assert min_separation(pos) >= 2 * m.constraints.r_q
    assert obstacle_intrusions(pos, m.site(), m.constraints.r_q) == []
    for n, tr in enumerate(truth):
        # RTL: came back to its own home (the ground below its start slot) and landed there
        assert tr["landed"][-1] == 1 and tr["armed"][-1] == 0
        assert "RTL" in set(tr["mode"])
        assert np.hypot(*(tr["enu"][-1, :2] - tr["enu"][0, :2])) < 1.5, f"UAV{n + 1} did not land at home"


def test_killed_run_leaves_readable_logs(tmp_path, bundle):
    """SIGKILL mid-flight: every logged line is whole, and at most about a second is lost."""
    log = tmp_path / "log"
    cmd = [sys.executable, "-m", "gcs.cli", "run", "--plan", str(bundle("bridge-alignment")), "--sim", "--log", str(log),
           "--ready-delay", "1"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            ev = log / "events.jsonl"
            if ev.exists() and '"phase": "climb"' in ev.read_text():
                break
            time.sleep(0.2)
        else:
            pytest.fail("the run never reached the climb")
        time.sleep(3.0)
        killed_at = time.time()
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]  # every line parses
    assert events[0]["kind"] == "session"
    rows = (log / "telemetry-1.csv").read_text().splitlines()
    last_t = float(rows[-1].split(",")[0])
    assert killed_at - last_t < 1.5, f"lost {killed_at - last_t:.1f} s of telemetry"
    assert all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)
