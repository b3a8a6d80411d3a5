"""The repair (planning/repair.py): a plan the return proof refuses is flown slower where it binds
and proven again -- the issue's three-gap mission becomes provable; a provable plan is untouched."""

from __future__ import annotations

import numpy as np

from gcs.plan.mission_plan import plan_mission
from planning.mission_files import load_mission
from planning.repair import FACTORS, arc_length_at, binding_stretches
from planning.return_proof import choose_return
from planning.trajectory_build import build_trajectories

from .conftest import MISSIONS, SHIPPED
from .test_suggest import _refused_three_gaps


def test_the_issues_three_gaps_is_flown_slower_where_it_binds_and_proven(tmp_path):
    m = load_mission(_refused_three_gaps(tmp_path / "M"))
    mp = plan_mission(m)
    as_planned = build_trajectories(mp.plan)
    refused = choose_return(as_planned, m)
    assert not refused.feasible and refused.violation_times  # the proof refuses the planner's own timing
    assert mp.feasible and mp.repair.passed and mp.return_proof.feasible, mp.reasons
    assert mp.return_proof.worst_pair_m >= mp.return_proof.pair_limit_m
    # proven again from scratch on what is flown (nothing is accepted that the proof refuses)
    assert choose_return(mp.trajectories, m).feasible
    stretches = mp.repair.stretches
    assert stretches and {f for _, _, f in stretches} <= set(FACTORS)
    # each binding abort lies in a slowed stretch, and only those stretches are slower
    s_bind = arc_length_at(as_planned, np.array(refused.violation_times))
    assert all(any(a <= s <= b for a, b, _ in stretches) for s in s_bind)
    tr = mp.trajectories
    on = tr.t >= 0
    speed = np.linalg.norm(np.gradient(tr.centroid[on], tr.t[on], axis=0)[:, :2], axis=1)
    s_now = arc_length_at(tr, tr.t[on])
    inside = np.zeros(s_now.size, bool)
    for a, b, f in stretches:
        inside |= (s_now > a + 1.0) & (s_now < b - 1.0)
    assert speed[inside].max() <= max(f for *_, f in stretches) * m.constraints.ground_speed + 0.05
    assert speed[~inside].max() > 0.95 * m.constraints.ground_speed  # the rest at the mission's speed
    # the same path and shapes, later: every reshaping still happens, t1..t4 in order
    assert [t.labels for t in tr.transitions] == [t.labels for t in as_planned.transitions]
    assert all(b.t4 >= a.t4 for a, b in zip(as_planned.transitions, tr.transitions))
    assert mp.check.feasible


def test_a_provable_plan_is_not_repaired(planned):
    for name in SHIPPED:  # every shipped mission is provable as planned: flown at its own speed
        mp = planned(name)
        assert mp.return_proof.feasible and mp.repair.rounds == [] and mp.repair.stretches == (), name
    mp = planned("bridge-rotation")
    again = build_trajectories(mp.plan)
    assert np.array_equal(again.pos, mp.trajectories.pos) and np.array_equal(again.t, mp.trajectories.t)


def test_binding_stretches_cover_the_reshaping_or_the_seconds_about_the_abort():
    m = load_mission(MISSIONS / "bridge-two-gaps.yaml")
    mp = plan_mission(m)
    tr = mp.trajectories
    first = tr.transitions[0]
    (a, b), = binding_stretches(tr, (first.t2,))
    assert arc_length_at(tr, np.array([first.t1 - 2.0]))[0] == a and arc_length_at(tr, np.array([first.t4 + 2.0]))[0] == b
    t_free = first.t1 - 8.0  # before the first reshaping, clear of its two seconds
    assert t_free >= 3.0, first.t1
    (c, d), = binding_stretches(tr, (t_free,))
    assert (c, d) == tuple(arc_length_at(tr, np.array([t_free - 3.0, t_free + 3.0])))
