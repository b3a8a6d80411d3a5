"""The checker catches a hand-made violation of each rule, naming UAV, time, position, rule."""

import copy

import numpy as np
import pytest

from planning.constraints import check_trajectories
from planning.trajectory import HOLDING


def _copy(tr):
    t2 = copy.copy(tr)
    t2.pos, t2.vel, t2.acc = tr.pos.copy(), tr.vel.copy(), tr.acc.copy()
    return t2


def _at(tr, t):
    return int(np.argmin(np.abs(tr.t - t)))


def test_shipped_plans_pass(planned):
    for name in ("bridge-alignment", "bridge-rotation", "bridge-shrink"):
        mp = planned(name)
        assert mp.check.feasible, [str(v) for v in mp.check.violations]
        assert mp.check.min_separation_m >= 2 * mp.mission.constraints.r_q
        assert mp.check.max_pair_distance_m <= mp.mission.constraints.d_com


@pytest.mark.parametrize("rule", ["separation", "comm_range", "obstacle_clearance", "altitude", "geofence",
                                  "speed", "acceleration", "standoff"])
def test_each_rule_is_caught(planned, rule):
    mp = planned("bridge-alignment")
    m, tr = mp.mission, _copy(mp.trajectories)
    k = _at(tr, 10.0)
    sl = slice(k, k + 3)
    if rule == "separation":
        tr.pos[1, sl] = tr.pos[0, sl] + [0.3, 0, 0]
    elif rule == "comm_range":
        tr.pos[2, sl] = tr.pos[0, sl] + [m.constraints.d_com + 5, 0, 0]
    elif rule == "obstacle_clearance":
        o = m.obstacle_array()[m.obstacle_index("7")]
        tr.pos[1, sl] = [o[0] + o[2] + 0.1, o[1], 5.0]
    elif rule == "altitude":
        tr.pos[0, sl, 2] = m.constraints.z_max + 1.0
    elif rule == "geofence":
        tr.pos[0, sl, 0] = -3.0
    elif rule == "speed":
        tr.vel[2, sl] = [m.constraints.max_speed + 1, 0, 0]
    elif rule == "acceleration":
        tr.acc[2, sl] = [0, m.constraints.max_accel * 2, 0]
    elif rule == "standoff":
        (x,) = tr.transitions
        held = np.flatnonzero(tr.phase == HOLDING)
        k = int(held[len(held) // 2])
        o = m.obstacle_array()[x.inspect[0]]
        tr.pos[1, k] = [o[0] + o[2] + 0.7, o[1], tr.pos[1, k, 2]]  # 0.7 m < d_min = 1 m, > r_Q
    rep = check_trajectories(tr, m)
    got = [v for v in rep.violations if v.rule == rule]
    assert got, [str(v) for v in rep.violations]
    v = got[0]
    assert v.uavs and all(1 <= u <= 3 for u in v.uavs)
    assert "UAV" in v.message and "t = " in v.message and "ENU" in v.message
    assert not rep.feasible
    assert abs(v.t - tr.t[k]) < 0.2
