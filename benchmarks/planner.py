"""Planner benchmark: θ-PSO against a Cartesian PSO, the spherical-vector PSO (SPSO, Phung &
Ha 2021) and scipy's differential evolution.

For each shipped mission (one gap each; two and three gaps with turns), the rail-yard benchmark
mission (32 masts and trees, a building and a footbridge, two gaps, turns) and 20 seeds, at the
paper's setting (100 particles, 7 waypoints, 150 iterations) and the same number of cost
evaluations for every optimiser, prints the median and IQR of the final cost J and of the wall
time, the share of θ-PSO plans whose trajectories pass the pre-flight check, and whether
θ-PSO's median is no worse than the best baseline's.  Runs on one core (BLAS threads pinned to 1).
The three PSOs pass their personal bests to the cost, which stops where a particle cannot beat
its own (the same runs, for less time: planning.costs.CostModel.total); scipy's DE is given the
full cost, its API having no such bound, so its times are not comparable with theirs.

    python benchmarks/planner.py [--seeds 20]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import differential_evolution  # noqa: E402

from planning.constraints import check_trajectories  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402
from planning.planner import build_problem, plan_path  # noqa: E402
from planning.spso import SphericalEncoding, spso  # noqa: E402
from planning.trajectory_build import build_trajectories  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# the shipped missions, and the benchmark's own harder ones (many obstacles, several gaps, turns)
MISSIONS = sorted((ROOT / "missions").glob("bridge-*.yaml")) + sorted(
    p for p in (ROOT / "benchmarks" / "missions").glob("*.yaml") if not p.name.endswith(".site.yaml"))


def iqr(a):
    q1, q3 = np.percentile(a, [25, 75])
    return q3 - q1


def run_de(problem, budget, seed):
    d = problem.layout.dimension
    popsize = max(1, round(problem.mission.planner.particles / d))
    maxiter = max(1, budget // (popsize * d) - 1)
    t0 = time.perf_counter()
    res = differential_evolution(lambda x: problem.cost(np.atleast_2d(x.T)), list(zip(problem.lower, problem.upper)),
                                 popsize=popsize, maxiter=maxiter, tol=0, polish=False, vectorized=True,
                                 rng=np.random.default_rng(seed), updating="deferred")
    return float(res.fun), time.perf_counter() - t0, popsize * d * (maxiter + 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    print(f"{'mission':18s} {'optimiser':10s} {'cost median':>12s} {'cost IQR':>9s} {'time median':>12s} "
          f"{'time IQR':>9s} {'evals':>7s} {'feasible':>9s}")
    for path in MISSIONS:
        m = load_mission(path)
        problem = build_problem(m)
        budget = m.planner.particles * (m.planner.iterations + 1)
        rows = {"theta-PSO": [], "cart-PSO": [], "SPSO": [], "scipy-DE": []}
        enc = SphericalEncoding(problem.layout, problem.box, problem.z_band)
        feasible = 0
        for seed in range(args.seeds):
            p = plan_path(m, seed=seed, problem=problem)
            rows["theta-PSO"].append((p.cost, p.planning_time_s, p.result.nfev))
            traj = build_trajectories(p)
            feasible += bool(p.feasible and check_trajectories(traj, m).feasible)
            c = plan_path(m, seed=seed, problem=problem, optimiser="cartesian")
            rows["cart-PSO"].append((c.cost, c.planning_time_s, c.result.nfev))
            t0 = time.perf_counter()
            sres, _ = spso(problem.cost_of_nodes, enc, particles=m.planner.particles, iterations=m.planner.iterations,
                           rng=np.random.default_rng(seed), bounded=True)
            rows["SPSO"].append((sres.cost, time.perf_counter() - t0, sres.nfev))
            rows["scipy-DE"].append(run_de(problem, budget, seed))
        for name, r in rows.items():
            a = np.array(r)
            feas = f"{100 * feasible / args.seeds:.0f} %" if name == "theta-PSO" else ""
            print(f"{m.name:18s} {name:10s} {np.median(a[:, 0]):12.3f} {iqr(a[:, 0]):9.3f} "
                  f"{np.median(a[:, 1]):11.3f}s {iqr(a[:, 1]):8.3f}s {int(np.median(a[:, 2])):7d} {feas:>9s}")
        theta = float(np.median([r[0] for r in rows["theta-PSO"]]))
        best_name, best = min(((k, float(np.median([r[0] for r in v]))) for k, v in rows.items() if k != "theta-PSO"),
                              key=lambda kv: kv[1])
        print(f"{'':18s} theta-PSO median {theta:.4f} vs best baseline {best_name} {best:.4f}: "
              + ("no worse" if theta <= best else f"WORSE by {theta - best:.4f}")
              + ("" if path.parent.name == "missions" else " (benchmark mission, not shipped)"))
        if len(m.reconfiguration.gaps) == 1:
            t = float(np.median([r[1] for r in rows["theta-PSO"]]))
            print(f"{'':18s} one gap: theta-PSO median planning time {t:.3f} s (target <= 0.05 s): "
                  + ("met" if t <= 0.05 else "NOT met"))


if __name__ == "__main__":
    main()
