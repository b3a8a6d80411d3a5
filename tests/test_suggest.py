"""When the return proof refuses a plan, `formation-gcs plan` says what change would give a
provable one (planning/suggest.py) -- computed, not guessed: applied, it plans and proves."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys

import pytest
import yaml

from planning.mission_files import load_mission
from planning.problems import MissionError
from planning.suggest import Change, candidates, suggest_change, with_change

from .conftest import MISSIONS


def _refused_three_gaps(folder, repair: bool = True):
    """The issue's mission: the shipped three gaps with approach and departure 10 m everywhere and
    the goal at (13, 10): it plans with every trajectory constraint met, and the proof refuses it
    as planned (``repair`` False: planner.repair_return off, so that stays the answer)."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(MISSIONS / "light-rail-bridge.site.yaml", folder)
    data = yaml.safe_load((MISSIONS / "bridge-three-gaps.yaml").read_text())
    data["goal"] = {"east": 13.0, "north": 10.0, "up": 11.0}
    rc = data["reconfiguration"]
    rc["approach_distance"] = rc["departure_distance"] = 10.0
    for g in rc["gaps"]:
        g.pop("approach_distance", None)
        g.pop("departure_distance", None)
    if not repair:
        data.setdefault("planner", {})["repair_return"] = False
    path = folder / ("three-gaps-10.yaml" if repair else "three-gaps-10-as-planned.yaml")
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _apply(path, field: str, value: float):
    """The mission file with one field set (the suggestion's YAML path), beside the original."""
    data = yaml.safe_load(path.read_text())
    node, keys = data, field.replace("]", "").replace("[", ".").split(".")
    for k in keys[:-1]:
        node = node[int(k)] if k.isdigit() else node.setdefault(k, {})
    node[keys[-1]] = value
    out = path.with_name(path.stem + "-changed.yaml")
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def test_the_changes_tried_go_smallest_first_and_keep_the_missions_rules(tmp_path):
    m = load_mission(_refused_three_gaps(tmp_path / "M"))
    cands = candidates(m)
    sizes = [round(c.relative, 6) for c in cands]
    assert sizes == sorted(sizes)
    fields = {c.field for c in cands}
    assert {"constraints.ground_speed", "execution.guid_timeout", "reconfiguration.gaps[2].departure_distance"} <= fields
    assert all(c.new <= 25.0 for c in cands if c.field.endswith("_distance"))
    changed = with_change(m, Change("reconfiguration.gaps[1].approach_distance", 10.0, 14.0, "m"))
    assert changed.reconfiguration.gaps[1].approach_distance == 14.0 and m.reconfiguration.gaps[1].approach_distance is None
    with pytest.raises(MissionError, match="max_speed"):  # a change is held to the mission's rules
        with_change(m, Change("constraints.ground_speed", 3.0, 6.0, "m/s"))
    # the search stops at the first that passes, and says what it tried before
    found = suggest_change(m, lambda v: [] if v.reconfiguration.gaps[0].approach_distance else ["no"],
                           budget_s=60)
    assert found.change == Change("reconfiguration.gaps[0].approach_distance", 10.0, 12.0, "m")
    assert [c.field for c, _ in found.tried] == ["constraints.ground_speed"] * 2
    ticks = iter(range(1000))
    none = suggest_change(m, lambda v: ["refused"], budget_s=3, clock=lambda: next(ticks))
    assert none.change is None and not none.exhausted and "time ran out" in none.describe()


def test_a_refused_plan_comes_with_a_change_that_plans_and_proves(tmp_path):
    mission = _refused_three_gaps(tmp_path / "M", repair=False)
    p = subprocess.run([sys.executable, "-m", "gcs.cli", "plan", str(mission), "--out", str(tmp_path / "P"),
                        "--no-plots"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 3, p.stdout + p.stderr
    assert "the GCS is lost and every vehicle returns on its own failsafe" in p.stderr
    found = re.search(r"to make it provable: change ([\w.\[\]]+): ([\d.]+) -> ([\d.]+) (m/s|m|s) \(planned and proven",
                      p.stderr)
    assert found, p.stderr[-2000:]
    field, new = found.group(1), float(found.group(3))
    again = subprocess.run([sys.executable, "-m", "gcs.cli", "plan", str(_apply(mission, field, new)),
                            "--out", str(tmp_path / "Q"), "--no-plots"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "FEASIBLE" in again.stdout and "REFUSED" not in again.stderr
