"""θ-PSO settings sweep: the shipped settings are chosen by evidence (issue 11, point 5).

For every combination of the inertia w (start and end of its linear decrease), the acceleration
coefficients c1, c2, the step bound dtheta_max (|Δθ|; the paper's is π/2) of the paper's Eq. 1
update and the growing neighbourhood of its social term (None: the paper's global best), plans
every mission of benchmarks/planner.py on
``--seeds`` seeds at the paper's budget (100 particles x 150 iterations) and prints the median
cost per mission and the mean, over missions, of the median relative to the best median any
setting reached on that mission (1.000 = best everywhere).  Best first.

    python benchmarks/theta_sweep.py [--seeds 20]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import itertools  # noqa: E402

import numpy as np  # noqa: E402

from planning.mission_files import load_mission  # noqa: E402
from planning.planner import build_problem  # noqa: E402
from planning.pso import theta_pso  # noqa: E402
from planner import MISSIONS  # noqa: E402  (benchmarks/planner.py: the same missions)

# the last sweep: the growing neighbourhood about the earlier sweep's shipped setting (w 0.6 -> 0.4,
# c1 1.5, c2 2.0, dtheta_max 0.3; that sweep's grid, w (0.6, 0.73) x w_end (0.3, 0.4) x c1 (1.5, 2.0)
# x dtheta_max (0.3, 0.5) with the global best, is in docs/method.md)
GRID = {"w": (0.6, 0.7), "w_end": (0.4,), "c1": (1.5,), "c2": (2.0,), "dtheta_max": (0.3,),
        "neighbourhood_growth": (None, 0.7, 0.85, 1.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    problems = {p.stem: build_problem(load_mission(p)) for p in MISSIONS}
    rows = []
    for combo in itertools.product(*GRID.values()):
        kw = dict(zip(GRID, combo))
        med = {}
        for name, pr in problems.items():
            pp = pr.mission.planner
            costs = [theta_pso(pr.swarm_cost(), pr.lower, pr.upper, particles=pp.particles, iterations=pp.iterations,
                               rng=np.random.default_rng(s), bounded=True, **kw).cost for s in range(args.seeds)]
            med[name] = float(np.median(costs))
        rows.append((kw, med))
        print(kw, {k: round(v, 3) for k, v in med.items()}, flush=True)
    best = {name: min(r[1][name] for r in rows) for name in problems}
    score = lambda r: float(np.mean([r[1][n] / best[n] for n in problems]))  # noqa: E731
    print("\nranked (mean of median / best median over missions):")
    for kw, med in sorted(rows, key=score):
        print(f"{score((kw, med)):.4f}  {kw}  " + "  ".join(f"{n.removeprefix('bridge-')} {v:.3f}" for n, v in med.items()))


if __name__ == "__main__":
    main()
