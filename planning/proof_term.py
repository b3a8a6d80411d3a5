"""The return proof as a cost term of the search -- the alternative to the repair loop that
issue 29 asked to be measured against it (``benchmarks/proof_term.py``); the planner ships the
repair (:mod:`planning.repair`).

J_P(x) is how far the proof's worst margins fall below their bars for the plan decision vector
``x`` gives: the worst pair distance below 2 r_Q + return_margin plus the worst obstacle
clearance below r_Q + return_margin (metres), over the commanded return and the lost-GCS
failsafe, on abort points every ``step_s`` seconds, with the slots' default RTL heights or the
assignment of them the planner would choose (``heights="chosen"``: every permutation proven, as
:func:`planning.return_proof.choose_return` does).  Each J_P builds the vehicles' trajectories from
the path (:func:`planning.trajectory_build.build_trajectories`) and flies the returns on paper,
so it is costly: it is evaluated only where it can matter -- for a particle whose J has beaten
its personal best (the optimisers' ``bounded`` protocol: elsewhere J alone is returned, and
J + weight * J_P >= J >= the bound).

Pure, synchronous, deterministic for a seed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .planner import PlanningProblem, finish_plan
from .pso import PSOResult
from .return_proof import ReturnProof, choose_return, prove_return
from .trajectory import Trajectories
from .trajectory_build import build_trajectories

WEIGHT = 100.0   # J per metre of shortfall: beyond any J1 difference between candidate paths here
STEP_S = 4.0     # s between the coarse abort points


def shortfall_of(proof: ReturnProof) -> float:
    """A proof's worst pair and clearance below their bars, summed (m; 0 when both are met)."""
    return (max(0.0, proof.pair_limit_m - proof.worst_pair_m)
            + max(0.0, proof.obstacle_limit_m - proof.worst_clearance_m))


def trajectories_of(problem: PlanningProblem, x: np.ndarray) -> Trajectories:
    """The vehicles' trajectories the planner would build from decision vector ``x``."""
    x = np.asarray(x, dtype=float)
    res = PSOResult(x=x, cost=float("nan"), history=np.zeros(1), nit=0, nfev=0)
    return build_trajectories(finish_plan(problem, x, res, 0.0, "theta"))


def proof_shortfall(problem: PlanningProblem, x: np.ndarray, step_s: float = STEP_S,
                    heights: str = "default") -> float:
    """J_P (m) of one decision vector: its proof's shortfall (:func:`shortfall_of`), the proof
    on abort points ``step_s`` apart with the ``heights`` "default" or "chosen"."""
    if heights not in ("default", "chosen"):
        raise ValueError(f"heights must be 'default' or 'chosen', not {heights!r}")
    traj, m = trajectories_of(problem, x), problem.mission
    proof = choose_return(traj, m, step_s=step_s) if heights == "chosen" else prove_return(traj, m, step_s=step_s)
    return shortfall_of(proof)


@dataclass
class ProofTermCost:
    """A swarm cost J + ``weight`` * J_P over ``base`` (a ``bounded`` swarm cost: (n, d) and an
    optional (n,) bound -> (n,)).  Counts the proofs it flew and the seconds they took."""

    problem: PlanningProblem
    base: Callable[..., np.ndarray]
    weight: float = WEIGHT
    step_s: float = STEP_S
    heights: str = "default"
    proofs: int = 0
    proof_s: float = 0.0
    shortfalls: list[float] = field(default_factory=list)

    def __call__(self, x: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
        j = np.array(self.base(x) if bound is None else self.base(x, bound), dtype=float)
        todo = np.arange(len(j)) if bound is None else np.flatnonzero(j < bound)
        for i in todo:
            t0 = time.perf_counter()
            short = proof_shortfall(self.problem, x[i], self.step_s, self.heights)
            self.proof_s += time.perf_counter() - t0
            self.proofs += 1
            self.shortfalls.append(short)
            j[i] += self.weight * short
        return j


__all__ = ["ProofTermCost", "STEP_S", "WEIGHT", "proof_shortfall", "shortfall_of", "trajectories_of"]
