"""The same flight, fast or slow (issue 30, item 2): for the same seed, wind, GNSS class and faults,
``run --sim --fast`` (the GCS on simulated time, the fleet in its process, pymavlink) and
``run --sim`` (real time, vehicle processes, UDP, MAVSDK) end the same way (outcome and abort
rule), cross t1-t4 within 0.1 s of each other on the mission clock, and keep the same true
minimum separation within 0.05 m (ground truth: the simulators' truth CSVs).

Each case is a real-time flight the suite needs anyway (the behaviour only the real path shows:
MAVSDK, UDP, the vehicle processes), flown once more on simulated time beside it.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.records.ground_truth import read_truth, truth_figures
from planning.mission_files import load_mission

from .gcs_helpers import SIM_FAST
from .load import cpu_slot, slowdown

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "bridge-alignment.yaml"
T_TOL_S = 0.1       # s: t1-t4, fast against real time
SEP_TOL_M = 0.05    # m: the true minimum separation

# the suite's quicker climbs, descents and landings (tests/gcs_helpers.SIM_FAST), on both sides:
# 35-45 s less of each real-time flight, and the return's end is not what these cases are about
QUICK = [a for p in SIM_FAST for a in ("--sim-param", p)]
CASES = {
    "calm": QUICK,
    "gusts": ["--wind", "5@270,gust=8", *QUICK],
    # at the vehicles' own speeds: with the quicker climbs UAV 2's own failsafe return passes
    # UAV 1 at 3.0 m, and the two sides parted by 0.033 m there on an unloaded machine
    "link-drop": ["--inject", "link-drop:2@4+8"],
    "gps-loss": ["--inject", "gps-loss:3@1.5+5", "--wind", "3@200", *QUICK],
    "ctrl-c": ["--interrupt-at", "1.0", *QUICK],
}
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


def _fly(out: Path, extra: list[str], fast: bool) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "gcs.cli", "run", str(MISSION), "--sim", "--sim-seed", "3", "--quiet",
           "--log", str(out / "log"), "--truth-dir", str(out / "truth"), *extra] + (["--fast"] if fast else [])
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


def _flown(p: subprocess.Popen, out: Path, timeout: float) -> dict:
    """The flight's summary and its figures on ground truth."""
    text, _ = p.communicate(timeout=timeout)
    summary_path = out / "log" / "summary.json"
    assert summary_path.is_file(), f"exit {p.returncode}, no summary:\n{text[-3000:]}"
    s = json.loads(summary_path.read_text())
    mission = load_mission(MISSION)
    truths = [read_truth(f, int(f.stem.split("-")[1]), mission) for f in sorted((out / "truth").glob("truth-*.csv"))]
    figures = truth_figures(truths, mission)
    return {"exit": p.returncode, "outcome": s["outcome"], "rule": s.get("abort_rule"),
            "times": [tr["actual"] for tr in s["transitions"]], "min_sep": figures.min_separation_m,
            "armed_at_end": [t.sysid for t in truths if t.armed_at_end], "text": text,
            "where": _where(out, figures)}


def _where(out: Path, figures) -> str:
    """Where the true minimum separation fell (s after the first arming, the pair, the phase the GCS
    was in) and how starved each vehicle's physics loop was (its truth CSV's ``stalled_s``): what a
    disagreement needs to be read."""
    rows = {int(f.stem.split("-")[1]): list(csv.DictReader(f.open())) for f in sorted((out / "truth").glob("truth-*.csv"))}
    armed = [float(r["t"]) for rs in rows.values() for r in rs if r["armed"] == "1"]
    t_arm = min(armed) if armed else float("nan")
    phase = "?"
    for line in (out / "log" / "events.jsonl").read_text().splitlines():
        e = json.loads(line)
        if e.get("kind") == "phase" and e["t"] <= (figures.min_separation_t or 0.0):
            phase = e["phase"]
    stalls = {s: float(rs[-1].get("stalled_s") or 0.0) for s, rs in rows.items()}
    s = json.loads((out / "log" / "summary.json").read_text())
    return (f"min separation {figures.min_separation_m:.3f} m of {figures.min_separation_pair} at "
            f"{(figures.min_separation_t or t_arm) - t_arm:.2f} s after arming, in {phase}; "
            f"physics stalled {stalls} s; GCS: setpoint jitter p99 {s.get('setpoint_jitter_p99_ms')} ms, "
            f"{s.get('setpoint_ticks_skipped')} ticks skipped, stalled {s.get('stalled_s')} s, abort latency "
            f"{s.get('abort_latency_ms')} ms, return guard {len(s.get('return_guard_actions') or [])} action(s)")


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_a_fast_run_flies_as_the_real_time_run(case, tmp_path):
    real = _fly(tmp_path / "real", CASES[case], fast=False)
    r = _flown(real, tmp_path / "real", 420)  # alone first: the fast run would take a core from it
    with cpu_slot():
        f = _flown(_fly(tmp_path / "fast", CASES[case], fast=True), tmp_path / "fast", 300)
    said = f"real: {r['text'][-1500:]}\nfast: {f['text'][-1500:]}"
    print(f"{case}: real {r['outcome']} {r['rule']} {r['times']} true min separation {r['min_sep']:.3f} m; "
          f"fast {f['outcome']} {f['rule']} {f['times']} {f['min_sep']:.3f} m\n real: {r['where']}\n fast: {f['where']}")
    assert (f["outcome"], f["rule"], f["exit"]) == (r["outcome"], r["rule"], r["exit"]), said
    assert r["armed_at_end"] == f["armed_at_end"] == [], said
    assert len(f["times"]) == len(r["times"]) == 1
    assert set(f["times"][0]) == set(r["times"][0]), said
    for k, t in r["times"][0].items():
        assert abs(f["times"][0][k] - t) <= T_TOL_S, f"{k}: real {t:.3f} s, fast {f['times'][0][k]:.3f} s"
    assert abs(f["min_sep"] - r["min_sep"]) <= SEP_TOL_M, f"real: {r['where']}\nfast: {f['where']}"
    expected = {"calm": ("completed", None), "gusts": ("completed", None), "link-drop": ("aborted", "link_lost"),
                "gps-loss": ("aborted", "positioning"), "ctrl-c": ("aborted", "operator")}
    assert (r["outcome"], r["rule"]) == expected[case], said  # the case flew what it is about
    if case == "link-drop":
        # what only real time shows: from the sample that broke the rule to every hold sent,
        # through MAVSDK and UDP (a fast run's is 0 ms); scaled as the suite's few wall-time
        # bounds are (tests/load.py): 56 ms alone, 253 ms once on a fresh-clone CI at five workers
        latency = json.loads((tmp_path / "real" / "log" / "summary.json").read_text())["abort_latency_ms"]
        assert latency < 200 * slowdown(), latency
