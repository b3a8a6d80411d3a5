"""The return proof as a cost term (planning/proof_term.py, measured against the repair in
benchmarks/proof_term.py): its shortfall is the proof's metres below its bars, zero on a
provable path, and the swarm cost proves only the particles that improved."""

from __future__ import annotations

import numpy as np
import pytest

from planning.mission_files import load_mission
from planning.planner import build_problem, plan_path
from planning.proof_term import ProofTermCost, proof_shortfall, shortfall_of, trajectories_of
from planning.return_proof import choose_return, prove_return

from .test_suggest import _refused_three_gaps


@pytest.fixture(scope="module")
def refused(tmp_path_factory):
    """The issue's three-gap mission and the planner's own path for it (refused as planned)."""
    m = load_mission(_refused_three_gaps(tmp_path_factory.mktemp("M") / "M"))
    return m, plan_path(m)


def test_the_shortfall_is_the_proofs_metres_below_its_bars(refused):
    m, plan = refused
    traj = trajectories_of(plan.problem, plan.x)
    full = choose_return(traj, m)
    assert not full.feasible
    want = (max(0.0, full.pair_limit_m - full.worst_pair_m)
            + max(0.0, full.obstacle_limit_m - full.worst_clearance_m))
    assert want > 0.1 and shortfall_of(full) == pytest.approx(want)
    assert proof_shortfall(plan.problem, plan.x, step_s=1.0, heights="chosen") == pytest.approx(want)
    assert proof_shortfall(plan.problem, plan.x, step_s=1.0) == pytest.approx(shortfall_of(prove_return(traj, m)))
    # the coarse grid misses this refusal: why the benchmark measures the cost terms' verdicts
    assert proof_shortfall(plan.problem, plan.x, step_s=4.0) < want
    with pytest.raises(ValueError, match="heights must be"):
        proof_shortfall(plan.problem, plan.x, heights="best")


def test_a_provable_path_costs_nothing_more(planned):
    mp = planned("bridge-rotation")
    assert mp.return_proof.feasible
    assert proof_shortfall(mp.plan.problem, mp.plan.x, step_s=1.0, heights="chosen") == 0.0


def test_only_particles_that_beat_their_bound_are_proven(refused):
    m, plan = refused
    problem = build_problem(m)
    base = problem.swarm_cost()
    x = np.stack([plan.x, plan.x])
    cost = ProofTermCost(problem, base, step_s=1.0)
    j = base(x)
    # particle 0's bound above its J (it improved): proven and charged; particle 1's below: not
    out = cost(x, np.array([j[0] + 1.0, j[1] - 1.0]))
    assert cost.proofs == 1 and cost.shortfalls[0] > 0.1
    assert out[0] == pytest.approx(j[0] + 100.0 * cost.shortfalls[0])
    assert out[1] >= j[1] - 1.0
    # the first swarm (no bound): every particle proven
    cost(x)
    assert cost.proofs == 3
