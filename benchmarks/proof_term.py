"""The return proof in the search, two ways, on issue 29's set of missions (benchmarks/provable.py):
the repair loop the planner ships (θ-PSO on J, then slower where the return binds:
planning/repair.py) against the proof as a cost term of θ-PSO (J + 100 J_P, J_P the proof's
shortfall in metres: planning/proof_term.py).

Part 1, on every case: what one J_P costs and whether it agrees with the full proof (every abort
point 1 s apart, every assignment of the RTL heights) on the planner's own path, for three
cost terms -- coarse (abort points 4 s apart, default heights), fine (1 s, default heights) and
faithful (the full proof itself) -- and how many J_P one θ-PSO run would need (the particles
that beat their personal best, counted on a run of the mission's own swarm), hence its time.
Part 2 (``--fly``), on the cases the planner's path is refused: the repair, and θ-PSO with the
fine cost term for real, stopped at ``--budget`` seconds; both judged by the full proof.  Run:

    python benchmarks/proof_term.py [--fly] [--budget 300] [--only NAME]
"""
from __future__ import annotations

import argparse
import statistics
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.plan.mission_plan import plan_mission  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402
from planning.planner import build_problem, finish_plan, optimiser_settings, plan_path  # noqa: E402
from planning.proof_term import ProofTermCost, shortfall_of, trajectories_of  # noqa: E402
from planning.pso import theta_pso  # noqa: E402
from planning.return_proof import choose_return, prove_return  # noqa: E402
from planning.trajectory_build import build_trajectories  # noqa: E402
from provable import CASES, case_mission  # noqa: E402


def with_proof_term(m, budget_s: float):
    """θ-PSO on J + WEIGHT * J_P (fine: 1 s, default heights) with the mission's settings and
    seed, stopped at ``budget_s``: (the full proof of its plan, seconds, the cost term, stopped early)."""
    t0 = time.monotonic()
    problem = build_problem(m)
    p = m.planner
    cost = ProofTermCost(problem, problem.swarm_cost(), step_s=1.0)
    res = theta_pso(cost, problem.lower, problem.upper, particles=p.particles, iterations=p.iterations,
                    rng=np.random.default_rng(p.seed), bounded=True,
                    callback=lambda s: time.monotonic() - t0 > budget_s, **optimiser_settings(p, "theta"))
    plan = finish_plan(problem, res.x, res, time.monotonic() - t0, "theta")
    proof = choose_return(build_trajectories(plan), m)
    return proof, time.monotonic() - t0, cost, res.stopped_by_callback


def improvements(m) -> int:
    """How many particles beat their personal best in one θ-PSO run of the mission (the first
    swarm included): the J_P a cost term under the bounded protocol has to fly."""
    problem = build_problem(m)
    base, count = problem.swarm_cost(), [0]

    def cost(x, bound=None):
        j = base(x) if bound is None else base(x, bound)
        count[0] += len(j) if bound is None else int(np.count_nonzero(j < bound))
        return j

    p = m.planner
    theta_pso(cost, problem.lower, problem.upper, particles=p.particles, iterations=p.iterations,
              rng=np.random.default_rng(p.seed), bounded=True, **optimiser_settings(p, "theta"))
    return count[0]


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def fidelity(cases, folder: Path) -> None:
    """Part 1: each cost term's time, verdict and projected θ-PSO time against the full proof."""
    wrong = {"coarse": 0, "fine": 0}
    times = {"coarse": [], "fine": [], "faithful": []}
    runs = []
    print("case                              full proof   coarse (4 s)      fine (1 s)        faithful     J_P a run")
    for name, shipped, a, d, v, goal in cases:
        m = load_mission(case_mission(folder, shipped, a, d, v, goal))
        plan = plan_path(m)
        traj = trajectories_of(plan.problem, plan.x)
        full, t_full = timed(lambda: choose_return(traj, m))
        coarse, t_coarse = timed(lambda: shortfall_of(prove_return(traj, m, step_s=4.0)))
        fine, t_fine = timed(lambda: shortfall_of(prove_return(traj, m, step_s=1.0)))
        _, t_build = timed(lambda: trajectories_of(plan.problem, plan.x))
        n = improvements(m)
        runs.append(n)
        cells = []
        for key, short, t in (("coarse", coarse, t_coarse), ("fine", fine, t_fine)):
            agrees = (short == 0.0) == full.feasible
            wrong[key] += not agrees
            times[key].append(t + t_build)
            cells.append(f"{'pass' if short == 0.0 else 'FAIL'}{'' if agrees else '(!)'} {t + t_build:5.2f} s")
        times["faithful"].append(t_full + t_build)
        print(f"{name:32s}  {'pass' if full.feasible else 'FAIL'}        {cells[0]:17s} {cells[1]:17s} "
              f"{t_full + t_build:6.2f} s     {n}", flush=True)
    med_n = statistics.median(runs)
    print(f"\n(!) = the cost term's verdict differs from the full proof's: coarse {wrong['coarse']}, fine "
          f"{wrong['fine']} of {len(cases)}")
    for key in ("coarse", "fine", "faithful"):
        t = statistics.median(times[key])
        print(f"{key:9s} J_P {t:5.2f} s median; one θ-PSO run ({med_n:.0f} J_P, the median) about {t * med_n / 60:6.0f} min")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fly", action="store_true", help="also run the cost-term search on the refused cases")
    ap.add_argument("--budget", type=float, default=300.0, help="seconds the cost-term search may take a case")
    ap.add_argument("--only", default=None, help="run the cases whose name contains this")
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="proof-term-"))
    shutil.copy(ROOT / "missions" / "light-rail-bridge.site.yaml", folder)
    cases = [c for c in CASES if args.only is None or args.only in c[0]]
    fidelity(cases, folder)
    if args.fly:
        flown(cases, folder, args.budget)
    shutil.rmtree(folder, ignore_errors=True)
    return 0


def flown(cases, folder: Path, budget_s: float) -> None:
    """Part 2: the repair and the fine cost term, for real, on the cases refused as planned."""
    tally = {"repair": [0, 0.0], "term": [0, 0.0]}
    n = 0
    print()
    for name, shipped, a, d, v, goal in cases:
        m = load_mission(case_mission(folder, shipped, a, d, v, goal))
        t0 = time.monotonic()
        mp = plan_mission(m)
        repair_s = time.monotonic() - t0
        if not mp.repair.rounds:
            continue
        n += 1
        proof, term_s, cost, stopped = with_proof_term(m, budget_s)
        for key, ok, s in (("repair", mp.return_proof.feasible, repair_s), ("term", proof.feasible, term_s)):
            tally[key][0] += ok
            tally[key][1] += s
        print(f"{name:32s} repair {'pass' if mp.return_proof.feasible else 'FAIL'} {repair_s:6.1f} s   "
              f"cost term {'pass' if proof.feasible else 'FAIL'} {term_s:6.1f} s "
              f"({cost.proofs} J_P, {cost.proof_s / max(term_s, 1e-9):.0%} of its time"
              f"{', stopped at the budget' if stopped else ''}; worst pair {proof.worst_pair_m:.2f} m, "
              f"clearance {proof.worst_clearance_m:.2f} m)", flush=True)
    if n:
        print(f"\nrefused as planned: {n}; made provable by the repair {tally['repair'][0]} in "
              f"{tally['repair'][1]:.0f} s, by the cost term {tally['term'][0]} in {tally['term'][1]:.0f} s")


if __name__ == "__main__":
    raise SystemExit(main())
