"""Trajectory benchmark: time to generate and check all per-UAV trajectories.

For each shipped mission at 10 Hz sampling (target: under 50 ms), then for the shrink mission
flown by 3, 6 and 12 UAVs in generalised polygon formations, prints the median time over
repeats of build_trajectories + check_trajectories (the plan itself is made once, outside the
timing).

    python benchmarks/trajectory.py [--repeats 20]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from planning.constraints import check_trajectories  # noqa: E402
from planning.formation import polygon_offsets  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402
from planning.planner import plan_path  # noqa: E402
from planning.trajectory_build import build_trajectories  # noqa: E402

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def timed(plan, m, repeats, rate):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        tr = build_trajectories(plan, rate_hz=rate)
        rep = check_trajectories(tr, m)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), tr, rep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    print(f"{'mission':18s} {'UAVs':>4s} {'rate':>6s} {'samples':>8s} {'gen+check':>10s} {'feasible':>9s}")
    for path in sorted(MISSIONS.glob("bridge-*.yaml")):
        m = load_mission(path)
        plan = plan_path(m)
        for rate in (10.0, 20.0):
            t, tr, rep = timed(plan, m, args.repeats, rate)
            print(f"{m.name:18s} {tr.n_uavs:4d} {rate:5.0f}Hz {tr.t.size:8d} {t * 1e3:8.2f}ms {str(rep.feasible):>9s}")
    # scaling: the alignment mission flown by more UAVs, regular-polygon formations with sides
    # of 2.5 m, lining up for the 4-5 passage (the line shape is re-derived for each N)
    base = load_mission(MISSIONS / "bridge-alignment.yaml")
    times = {}
    for n in (3, 6, 12):
        radius = 2.5 / (2 * np.sin(np.pi / n))
        data = base.model_dump(mode="json")
        data["formation"] = {"offsets": polygon_offsets(n, radius).round(6).tolist()}
        data["constraints"]["d_com"] = 60.0
        m = type(base).model_validate(data)
        plan = plan_path(m)
        t, tr, rep = timed(plan, m, args.repeats, 10.0)
        times[n] = t
        print(f"{f'{n}-gon, alignment':18s} {n:4d} {10:5d}Hz {tr.t.size:8d} {t * 1e3:8.2f}ms {str(rep.feasible):>9s}")
    print(f"growth: 6/3 UAVs x{times[6] / times[3]:.2f}, 12/3 UAVs x{times[12] / times[3]:.2f} "
          "(pair checks grow as N^2, the rest as N)")


if __name__ == "__main__":
    main()
