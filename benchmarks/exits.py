"""Does the GCS always exit by itself?  N link-drop flights on the simulated fleet, K at a time.

For each flight: the exit code and the seconds from the last vehicle disarming (ground truth,
the simulators' truth CSVs) to the process ending.  The issue's bar: exit 4 within 30 s, every time.

    python benchmarks/exits.py [--runs 10] [--parallel 3] [--inject link-drop:2@15+60]
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def last_disarm(truth_dir: Path) -> float | None:
    """Epoch s of the last armed -> disarmed change over every vehicle's truth CSV."""
    last = None
    for f in sorted(truth_dir.glob("truth-*.csv")):
        prev = None
        with open(f) as fh:
            for row in csv.DictReader(fh):
                armed = row["armed"] == "1"
                if prev and not armed:
                    last = max(last or 0.0, float(row["t"]))
                prev = armed
    return last


def one(seed: int, inject: str, mission: str, out: Path) -> tuple[int, int, float | None, float]:
    d = out / f"seed-{seed}"
    cmd = [sys.executable, "-m", "gcs.cli", "run", mission, "--sim", "--inject", inject, "--sim-seed", str(seed),
           "--log", str(d / "log"), "--truth-dir", str(d / "truth"), "--ready-delay", "1"]
    t0 = time.time()
    try:
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
        code = p.returncode
    except subprocess.TimeoutExpired:
        code = -1
    ended = time.time()
    down = last_disarm(d / "truth")
    return seed, code, (ended - down) if down else None, ended - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--parallel", type=int, default=3)
    ap.add_argument("--inject", default="link-drop:2@15+60")
    ap.add_argument("--mission", default=str(ROOT / "missions" / "bridge-alignment.yaml"))
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="exits-"))
    print(f"{args.runs} flights of {Path(args.mission).name} with --inject {args.inject}, {args.parallel} at a time")
    print(f"{'seed':>4} {'exit':>5} {'s after last disarm':>20} {'wall s':>7}")
    bad = 0
    with ThreadPoolExecutor(args.parallel) as pool:
        for seed, code, after, wall in pool.map(lambda s: one(s, args.inject, args.mission, out), range(args.runs)):
            ok = code == 4 and after is not None and after <= 30.0
            bad += not ok
            print(f"{seed:>4} {code:>5} {after if after is not None else float('nan'):>20.1f} {wall:>7.0f}"
                  f"{'' if ok else '   <-- NOT OK'}", flush=True)
    print(f"{args.runs - bad}/{args.runs} exited 4 within 30 s of the last disarm (logs in {out})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
