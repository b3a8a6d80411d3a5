"""What the capture plan adds to ``formation-gcs plan``: for each shipped mission, the median of
``--repeat`` runs of the rest of the plan (θ-PSO, trajectories, their check, the return proof)
and of the capture plan (pictures and coverage), and their ratio.  The target: the capture plan
adds at most 20 % to the plan's time.  One core (BLAS threads pinned to 1); both halves are timed
in the same run, so the ratio holds on a noisy machine.

    python benchmarks/capture.py [--repeat 5]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from planning.capture import capture_plan  # noqa: E402
from planning.constraints import check_trajectories  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402
from planning.planner import plan_path  # noqa: E402
from planning.return_proof import choose_return  # noqa: E402
from planning.trajectory_build import build_trajectories  # noqa: E402

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
SHIPPED = ["bridge-alignment", "bridge-rotation", "bridge-shrink", "bridge-two-gaps", "bridge-three-gaps", "bridge-deck"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(f"{'mission':<20} {'plan s':>8} {'capture s':>10} {'added':>7}  pictures")
    worst = 0.0
    for name in SHIPPED:
        m = load_mission(MISSIONS / f"{name}.yaml")
        rest, cap = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            traj = build_trajectories(plan_path(m))
            check_trajectories(traj, m)
            choose_return(traj, m)
            t1 = time.perf_counter()
            cp = capture_plan(traj, m)
            t2 = time.perf_counter()
            rest.append(t1 - t0)
            cap.append(t2 - t1)
        a, b = statistics.median(rest), statistics.median(cap)
        worst = max(worst, b / a)
        print(f"{name:<20} {a:8.3f} {b:10.4f} {b / a:7.1%}  {len(cp.shots)}")
    print(f"largest share added: {worst:.1%} (target <= 20 %): {'met' if worst <= 0.20 else 'NOT met'}")


if __name__ == "__main__":
    main()
