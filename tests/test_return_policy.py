"""The return's order around a lost UAV (planning.return_policy): the rules the return proof
checks and the flight flies are one set of functions."""

import ast
import math
from pathlib import Path

import numpy as np

from planning.return_policy import LOST_MARGIN_S, below_lost, climb_not_before, waits_for_lost

ROOT = Path(__file__).resolve().parents[1]
LOST = np.array([10.0, 0.0, 12.0])  # the lost UAV's hold (ENU m)


def test_a_uav_under_a_lost_one_climbs_after_it_has_climbed_and_gone_or_never():
    clear, speed = 3.0, 2.0
    under, beside, above = np.array([11.0, 1.0, 8.0]), np.array([14.0, 0.0, 8.0]), np.array([10.5, 0.0, 12.5])
    assert below_lost(under, LOST, clear) and not below_lost(beside, LOST, clear) and not below_lost(above, LOST, clear)
    assert climb_not_before(under, LOST, 40.0, clear, speed) == 40.0 + clear / speed
    assert climb_not_before(beside, LOST, 40.0, clear, speed) == -math.inf
    assert climb_not_before(above, LOST, 40.0, clear, speed) == -math.inf
    assert climb_not_before(under, LOST, math.inf, clear, speed) == math.inf  # it hovers: stay, for the pilot
    assert climb_not_before(beside, LOST, math.inf, clear, speed) == -math.inf


def test_the_formation_sets_off_before_a_lost_ones_rtl_only_with_the_margin():
    start, climbed = 30.0, 38.0
    assert not waits_for_lost(start - LOST_MARGIN_S - 0.1, start, climbed)  # up early enough: gone before it moves
    assert waits_for_lost(start - LOST_MARGIN_S + 0.1, start, climbed)
    assert waits_for_lost(climbed - 0.1, start, climbed)
    assert not waits_for_lost(climbed, start, climbed)  # it has climbed above them
    assert not waits_for_lost(start, start, math.inf)  # a hovering lost UAV is never waited for


def _calls(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}


def test_the_proof_and_the_flight_decide_with_the_same_functions():
    """Both sides call the policy's functions, and neither spells the rule out again."""
    for path in (ROOT / "planning" / "return_proof.py", ROOT / "gcs" / "flight" / "return_flight.py"):
        assert {"climb_not_before", "waits_for_lost"} <= _calls(path), path
        text = path.read_text()
        assert "- LOST_MARGIN_S" not in text and "np.linalg.norm(p[:2] - p_lost[:2])" not in text, path.name
