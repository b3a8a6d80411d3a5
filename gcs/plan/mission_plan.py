"""Plan a whole mission: centroid path, per-UAV trajectories and their check, in one value.

This is the single entry point the CLI, the headless runner and the TUI share, so all three fly
exactly what ``formation-gcs plan`` writes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planning.capture import CapturePlan, capture_plan
from planning.constraints import CheckReport, check_trajectories
from planning.mission import Mission
from planning.planner import CentroidPlan, plan_path
from planning.positioning import PositioningNeed, positioning_need
from planning.repair import Repair, repair_return
from planning.return_proof import ReturnParams, ReturnProof, choose_return
from planning.trajectory import Trajectories
from planning.trajectory_build import build_trajectories


@dataclass
class MissionPlan:
    """A mission planned and checked: what preflight and the executor consume."""

    mission: Mission
    plan: CentroidPlan
    trajectories: Trajectories
    check: CheckReport
    return_proof: ReturnProof  # the return from every point of the plan, with the mission's assumptions
    capture: CapturePlan       # every UAV's pictures and what they cover of each inspected surface
    repair: Repair = field(default_factory=Repair)  # where it is flown slower so that its return is provable
    provenance: Any = None  # gcs.plan.plan_bundle.Provenance: where the plan came from and its inputs' digest
    # the trajectories' (t, pos, vel) that ``return_proof`` proved, as they were: preflight asks the
    # plan's own question again when the fleet's speeds and batteries are the mission's assumptions,
    # and the answer is this proof only while the flown arrays are these, bit for bit
    proven_arrays: tuple | None = None

    def plan_proof_answers(self, params: ReturnParams, battery: dict[int, float]) -> bool:
        """Whether :func:`planning.return_proof.choose_return` of the flown trajectories with
        ``params`` and ``battery`` (slot -> %) is ``return_proof``, without running it: the same
        pure function of the same inputs.  True when ``params`` are the mission's own
        (:meth:`ReturnParams.from_mission`), every battery reads the same (a battery term equal
        for every slot orders no assignment differently) and the trajectories are the proven ones."""
        if self.proven_arrays is None or params != ReturnParams.from_mission(self.mission):
            return False
        if len(set(battery.values())) > 1:
            return False
        tr = self.trajectories
        return all(_same_bits(a, b) for a, b in zip((tr.t, tr.pos, tr.vel), self.proven_arrays))

    @property
    def positioning(self) -> PositioningNeed:
        """The positioning every vehicle needs to fly this plan (stated or derived)."""
        m = self.mission
        p = m.execution.positioning
        return positioning_need(self.check.min_separation_m,
                                2 * m.constraints.r_q + m.execution.separation_abort_margin, p.sigma,
                                required_fix=p.required_fix, max_h_acc=p.max_h_acc)

    @property
    def feasible(self) -> bool:
        return self.plan.feasible and self.check.feasible and self.return_proof.feasible and self.capture.feasible

    @property
    def reasons(self) -> list[str]:
        return (list(self.plan.reasons) + [v.message for v in self.check.violations]
                + list(self.return_proof.violations) + self.capture.violations)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """The same array bit for bit (shape, dtype, every byte: -0.0 is not 0.0, NaN is itself)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def plan_mission(mission: Mission, *, seed: int | None = None, callback=None) -> MissionPlan:
    """Plan (θ-PSO), build trajectories, prove their return (flying slower where it binds, when
    that makes it provable: :mod:`planning.repair`), check them and plan the pictures.
    Raises MissionError on bad input."""
    plan = plan_path(mission, seed=seed, callback=callback)
    traj = build_trajectories(plan)
    proof, repair = choose_return(traj, mission), Repair()
    if mission.planner.repair_return:
        traj, proof, repair = repair_return(plan, mission, traj, proof)
    check = check_trajectories(traj, mission)
    return MissionPlan(mission=mission, plan=plan, trajectories=traj, check=check, return_proof=proof,
                       capture=capture_plan(traj, mission), repair=repair,
                       proven_arrays=(traj.t.copy(), traj.pos.copy(), traj.vel.copy()))
