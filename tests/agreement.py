"""The same flight, fast or slow (issue 30, item 2): for the same seed, wind, GNSS class and faults,
a real-time run (``run --sim``: vehicle processes, UDP, MAVSDK) and its twin on simulated time
(``run --sim --fast``: the GCS on simulated time, the fleet in its process, pymavlink) end the
same way (outcome, abort rule and exit code), cross t1-t4 within 0.1 s of each other on the
mission clock, and keep the same true minimum separation within 0.05 m (ground truth: the
simulators' truth CSVs).

Each case is a real-time flight the suite flies anyway for what only the real path shows, flown
once more on simulated time right after it:

- calm: the main job, bridge-rotation (``tests/test_flight_report.py``);
- gusts, 5@270 gusting 8: the real-time rehearsal's two runs, bridge-alignment
  (``tests/test_rehearsal.py``);
- link drop, GPS loss and Ctrl-C: bridge-alignment, seed 3 (``tests/test_fast_agreement.py``).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

from gcs.records.ground_truth import read_truth, truth_figures
from planning.mission_files import load_mission

from .load import cpu_slot

ROOT = Path(__file__).resolve().parents[1]
T_TOL_S = 0.1       # s: t1-t4, fast against real time
SEP_TOL_M = 0.05    # m: the true minimum separation


def figures(log: Path, truth: Path, mission: Path, exit_code: int, text: str) -> dict:
    """A flight's summary (in its log folder ``log``) and its figures on ground truth (the truth
    CSVs in ``truth``)."""
    summary_path = log / "summary.json"
    assert summary_path.is_file(), f"exit {exit_code}, no summary:\n{text[-3000:]}"
    s = json.loads(summary_path.read_text())
    m = load_mission(mission)
    truths = [read_truth(f, int(f.stem.split("-")[1]), m) for f in sorted(truth.glob("truth-*.csv"))]
    fig = truth_figures(truths, m)
    return {"exit": exit_code, "outcome": s["outcome"], "rule": s.get("abort_rule"),
            "times": [tr["actual"] for tr in s["transitions"]], "min_sep": fig.min_separation_m,
            "armed_at_end": [t.sysid for t in truths if t.armed_at_end], "text": text, "where": where(log, truth, fig)}


def where(log: Path, truth: Path, fig) -> str:
    """Where the true minimum separation fell (s after the first arming, the pair, the phase the GCS
    was in) and how starved each vehicle's physics loop was (its truth CSV's ``stalled_s``): what a
    disagreement needs to be read."""
    rows = {int(f.stem.split("-")[1]): list(csv.DictReader(f.open())) for f in sorted(truth.glob("truth-*.csv"))}
    armed = [float(r["t"]) for rs in rows.values() for r in rs if r["armed"] == "1"]
    t_arm = min(armed) if armed else float("nan")
    phase = "?"
    for line in (log / "events.jsonl").read_text().splitlines():
        e = json.loads(line)
        if e.get("kind") == "phase" and e["t"] <= (fig.min_separation_t or 0.0):
            phase = e["phase"]
    stalls = {s: float(rs[-1].get("stalled_s") or 0.0) for s, rs in rows.items()}
    s = json.loads((log / "summary.json").read_text())
    return (f"min separation {fig.min_separation_m:.3f} m of {fig.min_separation_pair} at "
            f"{(fig.min_separation_t or t_arm) - t_arm:.2f} s after arming, in {phase}; "
            f"physics stalled {stalls} s; GCS: setpoint jitter p99 {s.get('setpoint_jitter_p99_ms')} ms, "
            f"{s.get('setpoint_ticks_skipped')} ticks skipped, stalled {s.get('stalled_s')} s, abort latency "
            f"{s.get('abort_latency_ms')} ms, return guard {len(s.get('return_guard_actions') or [])} action(s)")


def fly(args: list[str], out: Path, fast: bool) -> subprocess.Popen:
    """``formation-gcs ARGS`` (a ``run --sim``) with its log and truth in ``out``, on simulated time
    if ``fast`` (later ``--log``/``--truth-dir`` win over any in ``args``)."""
    cmd = [sys.executable, "-m", "gcs.cli", *args, "--quiet", "--log", str(out / "log"), "--truth-dir",
           str(out / "truth")] + (["--fast"] if fast else [])
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


def flown(p: subprocess.Popen, out: Path, mission: Path, timeout: float) -> dict:
    """The figures of the flight ``p`` (from :func:`fly`), once it has exited."""
    text, _ = p.communicate(timeout=timeout)
    return figures(out / "log", out / "truth", mission, p.returncode, text)


def fast_twin(args: list[str], out: Path, mission: Path, timeout: float = 300.0) -> dict:
    """The same flight on simulated time, in one of the suite's CPU slots (:func:`tests.load.cpu_slot`),
    after the real-time run (a fast run beside it would take a core from it)."""
    with cpu_slot():
        return flown(fly(args, out, fast=True), out, mission, timeout)


def assert_agree(case: str, real: dict, fast: dict, expected: tuple[str, str | None]) -> None:
    """The two runs agree as the issue asks, and flew what the case is about (``expected``: the
    outcome and abort rule)."""
    said = f"{case}: real: {real['text'][-1500:]}\nfast: {fast['text'][-1500:]}"
    print(f"{case}: real {real['outcome']} {real['rule']} {real['times']} true min separation {real['min_sep']:.3f} m; "
          f"fast {fast['outcome']} {fast['rule']} {fast['times']} {fast['min_sep']:.3f} m\n real: {real['where']}\n"
          f" fast: {fast['where']}")
    assert (fast["outcome"], fast["rule"], fast["exit"]) == (real["outcome"], real["rule"], real["exit"]), said
    assert real["armed_at_end"] == fast["armed_at_end"] == [], said
    assert len(fast["times"]) == len(real["times"]) >= 1, said
    for rt, ft in zip(real["times"], fast["times"]):
        assert set(ft) == set(rt), said
        for k, t in rt.items():
            assert abs(ft[k] - t) <= T_TOL_S, f"{case}: {k}: real {t:.3f} s, fast {ft[k]:.3f} s"
    assert abs(fast["min_sep"] - real["min_sep"]) <= SEP_TOL_M, f"{case}: real: {real['where']}\nfast: {fast['where']}"
    assert (real["outcome"], real["rule"]) == expected, said  # the case flew what it is about
