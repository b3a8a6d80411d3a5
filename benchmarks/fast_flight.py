"""One whole flight on simulated time against real time (issue 30).

    python benchmarks/fast_flight.py [--mission bridge-alignment] [--wind 5@270,gust=8] [--runs 3]

Plans the mission once, then flies it ``--runs`` times with the GCS on simulated time and the
simulated fleet in this process (:func:`gcs.runs.fast_flight.fly_fast`: what ``run --sim
--fast`` flies): preflight, take-off, the mission, the return, every vehicle landed and
disarmed.  Printed per run: the simulated seconds flown, the wall and CPU seconds they took, the
speed-up over real time (issue 30's target: 30x on one core) and the CPU per simulated second;
then the medians.  One process, one core: the figures are this core's.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.plan.mission_plan import plan_mission  # noqa: E402
from gcs.runs.fast_flight import fly_fast  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402
from sitl.conditions import Conditions  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default="bridge-alignment", help="a shipped mission's name")
    ap.add_argument("--wind", default="5@270,gust=8")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args(argv)
    mp = plan_mission(load_mission(ROOT / "missions" / f"{args.mission}.yaml"))
    cond = Conditions.parse(args.wind)
    rows = []
    print(f"{args.mission} in wind {args.wind}, {args.runs} flight(s) on simulated time:")
    for k in range(args.runs):
        with tempfile.TemporaryDirectory() as d:
            f = fly_fast(mp, log_dir=Path(d) / "log", truth_dir=Path(d) / "truth", conditions=cond, seed=k)
        s = f.result.summary
        cpu_ms = 1000.0 * f.cpu_s / f.sim_s
        rows.append((f.sim_s, f.wall_s, f.cpu_s, f.speedup, cpu_ms))
        print(f"  seed {k}: {f.result.outcome}, {f.sim_s:.1f} simulated s in {f.wall_s:.2f} s wall, {f.cpu_s:.2f} s CPU: "
              f"{f.speedup:.1f}x real time, {cpu_ms:.1f} ms CPU a simulated second "
              f"(min separation {s.get('min_separation_m') or float('nan'):.2f} m)")
    med = [statistics.median(c) for c in zip(*rows)]
    print(f"median: {med[0]:.1f} simulated s in {med[1]:.2f} s wall: {med[3]:.1f}x real time "
          f"(target 30x), {med[4]:.1f} ms CPU a simulated second")
    return 0


if __name__ == "__main__":
    sys.exit(main())
