"""When the return proof refuses a plan: slow the formation where it binds, and prove again.

The proof (:mod:`planning.return_proof`) flies every return on paper from every abort point; a
refusal names the abort times at which a pair or a clearance is at its worst.  What binds there
is usually speed: a vehicle on its own failsafe runs on its last setpoint for GUID_TIMEOUT and
brakes past it, farther the faster it went, and the formation's reshaping moves the vehicles
against each other.  So the repair keeps the planned path and its shapes and flies slower
around those times: over the reshaping that holds the abort time (from two seconds before its
t1 to two after its t4), or the six seconds about it elsewhere, at most ``factor`` of the speed
the time law gives there (:func:`planning.trajectory_build.build_trajectories`'s
``slow_stretches``), with factors 0.85, 0.7, 0.55 and 0.4 in turn; a stretch where a slowed plan
binds anew is added.  The first slowed plan the proof accepts is the plan; if none is, the plan
stays the refused one.  The repair never accepts what the proof refuses: the proof is run whole
on every candidate.

Arc lengths in metres along the centroid's path, plan times in seconds of the mission clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .mission import Mission
from .planner import CentroidPlan
from .return_proof import ReturnProof, choose_return
from .trajectory import Trajectories
from .trajectory_build import build_trajectories

FACTORS = (0.85, 0.7, 0.55, 0.4)  # speed factors in the binding stretches, tried in turn
AROUND_TRANSITION_S = 2.0  # s before t1 and after t4 slowed with a reshaping that binds
AROUND_ABORT_S = 3.0       # s either side of a binding abort outside any reshaping


@dataclass
class Repair:
    """What the repair did: the stretches flown slower ((from m, to m, factor)), the rounds tried
    (factor, violations left), and whether a slowed plan passed."""

    stretches: tuple[tuple[float, float, float], ...] = ()
    rounds: list[tuple[float, int]] = field(default_factory=list)
    passed: bool = False

    def describe(self) -> str:
        if not self.rounds:
            return "no repair needed"
        if not self.passed:
            return (f"flying slower where the return binds did not make it provable (down to "
                    f"{self.rounds[-1][0]:.0%} of the speed)")
        f = self.stretches[0][2]
        where = ", ".join(f"{a:.0f}-{b:.0f} m" for a, b, _ in self.stretches)
        return f"flown at {f:.0%} of its speed over {where} of the path, where the return binds"


def arc_length_at(traj: Trajectories, t: np.ndarray) -> np.ndarray:
    """The centroid's distance along its path (m) at plan times ``t`` (s; before 0: 0)."""
    on = traj.t >= 0.0
    c = traj.centroid[on]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    return np.interp(np.asarray(t, dtype=float), traj.t[on], s)


def binding_stretches(traj: Trajectories, times: tuple[float, ...]) -> list[tuple[float, float]]:
    """The stretches of path (m) to fly slower for aborts binding at plan ``times`` (s), merged."""
    spans = []
    for t in times:
        tr = next((tr for tr in traj.transitions
                   if tr.t1 - AROUND_TRANSITION_S <= t <= tr.t4 + AROUND_TRANSITION_S), None)
        a, b = (tr.t1 - AROUND_TRANSITION_S, tr.t4 + AROUND_TRANSITION_S) if tr else (t - AROUND_ABORT_S,
                                                                                       t + AROUND_ABORT_S)
        spans.append(tuple(float(x) for x in arc_length_at(traj, np.array([a, b]))))
    merged: list[list[float]] = []
    for a, b in sorted(spans):
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged if b > a]


def repair_return(plan: CentroidPlan, m: Mission, traj: Trajectories, proof: ReturnProof,
                  ) -> tuple[Trajectories, ReturnProof, Repair]:
    """The trajectories and proof to fly: ``traj``/``proof`` when the proof accepts them or the
    plan itself is infeasible; else the first slowed plan the proof accepts, or the original."""
    if proof.feasible or not plan.feasible or not proof.violation_times:
        return traj, proof, Repair()
    rep = Repair()
    stretches = binding_stretches(traj, proof.violation_times)
    for factor in FACTORS:
        slowed = tuple((a, b, factor) for a, b in stretches)
        t2 = build_trajectories(plan, slow_stretches=slowed)
        p2 = choose_return(t2, m)
        rep.rounds.append((factor, len(p2.violations)))
        if p2.feasible:
            rep.stretches, rep.passed = slowed, True
            return t2, p2, rep
        # where the slowed plan binds anew, it is slowed too (mapped back onto the unslowed path)
        stretches = binding_stretches(traj, tuple(sorted(set(proof.violation_times) | set(
            float(t) for t in _same_place(t2, traj, p2.violation_times)))))
    return traj, proof, rep


def _same_place(slowed: Trajectories, base: Trajectories, times: tuple[float, ...]) -> np.ndarray:
    """Plan times on ``base`` at which its centroid is as far along the path as on ``slowed`` at ``times``."""
    s = arc_length_at(slowed, np.array(times))
    on = base.t >= 0.0
    s_base = arc_length_at(base, base.t[on])
    return np.interp(s, s_base, base.t[on])
