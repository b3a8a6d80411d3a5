"""Which plans the return proof accepts, on a set of missions of the shipped site: as the planner
gives them, and with the repair (planning/repair.py: slower where the return binds); for each one
still refused, the change `formation-gcs plan` suggests (planning/suggest.py) -- issue 29's set.

Each case is a shipped mission (one to three gaps) with every gap's approach and departure
distance and the ground speed set; it is planned whole (θ-PSO, checks, return proof, pictures)
with the mission's seed.  Printed per case: planned, the proof before and after the repair, the
planning time (repair included), the worst pair, what the repair did, and the suggested change
with the time its search took.  Run:

    python benchmarks/provable.py [--budget 120] [--only NAME]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.plan.mission_plan import plan_mission  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402
from planning.return_proof import choose_return  # noqa: E402
from planning.suggest import suggest_change  # noqa: E402
from planning.trajectory_build import build_trajectories  # noqa: E402

# (name, shipped mission, approach m, departure m, ground speed m/s, goal or None)
CASES = [
    ("alignment 8/8 @3", "bridge-alignment", 8, 8, 3.0, None),
    ("alignment 25/25 @2", "bridge-alignment", 25, 25, 2.0, None),
    ("rotation 8/8 @4", "bridge-rotation", 8, 8, 4.0, None),
    ("rotation 15/15 @3", "bridge-rotation", 15, 15, 3.0, None),
    ("shrink 10/10 @3", "bridge-shrink", 10, 10, 3.0, None),
    ("shrink 20/20 @4", "bridge-shrink", 20, 20, 4.0, None),
    ("two gaps 8/8 @3", "bridge-two-gaps", 8, 8, 3.0, None),
    ("two gaps 12/12 @2", "bridge-two-gaps", 12, 12, 2.0, None),
    ("three gaps 10/10 @3 (issue 29)", "bridge-three-gaps", 10, 10, 3.0, {"east": 13.0, "north": 10.0, "up": 11.0}),
    ("three gaps 14/12 @4", "bridge-three-gaps", 14, 12, 4.0, None),
    ("three gaps 18/18 @2", "bridge-three-gaps", 18, 18, 2.0, None),
    ("deck 12/12 @3", "bridge-deck", 12, 12, 3.0, None),
]


def case_mission(folder: Path, shipped: str, approach: float, departure: float, speed: float, goal) -> Path:
    data = yaml.safe_load((ROOT / "missions" / f"{shipped}.yaml").read_text())
    rc = data.setdefault("reconfiguration", {})
    rc["approach_distance"], rc["departure_distance"] = float(approach), float(departure)
    for g in rc.get("gaps", []):
        g.pop("approach_distance", None)
        g.pop("departure_distance", None)
    data.setdefault("constraints", {})["ground_speed"] = float(speed)
    if goal is not None:
        data["goal"] = goal
    path = folder / f"{shipped}-{approach}-{departure}-{speed}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=120.0, help="seconds each suggestion search may take")
    ap.add_argument("--only", default=None, help="run the cases whose name contains this")
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="provable-"))
    shutil.copy(ROOT / "missions" / "light-rail-bridge.site.yaml", folder)
    rows = []
    cases = [c for c in CASES if args.only is None or args.only in c[0]]
    for name, shipped, a, d, v, goal in cases:
        m = load_mission(case_mission(folder, shipped, a, d, v, goal))
        t0 = time.monotonic()
        mp = plan_mission(m)
        took = time.monotonic() - t0
        planned = mp.plan.feasible and mp.check.feasible
        # without the repair: the plan's own trajectories, proven as they are (what the planner gave before it)
        before = choose_return(build_trajectories(mp.plan), m).feasible if mp.repair.rounds else mp.return_proof.feasible
        change = ""
        if planned and not mp.return_proof.feasible:
            found = suggest_change(m, lambda x: [] if (p := plan_mission(x)).feasible else p.reasons or ["infeasible"],
                                   budget_s=args.budget)
            change = (f"suggested {found.change} ({found.elapsed_s:.0f} s, {len(found.tried) + 1} tried)"
                      if found.change else found.describe())
        elif not planned:
            change = "(the planner or the trajectory checks refuse it: " + (mp.reasons[0][:70] if mp.reasons else "?") + ")"
        elif mp.repair.rounds:
            change = f"repaired: {mp.repair.describe()}"
        rows.append((name, planned, before, mp.feasible, change))
        print(f"{name:32s} planned {'yes' if planned else 'NO ':3s}  proof before {'pass' if before else 'FAIL'}"
              f"  now {'pass' if mp.return_proof.feasible else 'FAIL'}  all {'yes' if mp.feasible else 'NO '}"
              f"  {took:5.1f} s  worst pair {mp.return_proof.worst_pair_m:4.2f} m  {change}", flush=True)
    refused = [r for r in rows if r[1] and not r[3]]
    print(f"\nprovable plans: {sum(r[2] and r[1] for r in rows)} of {len(rows)} as the planner gave them, "
          f"{sum(r[3] for r in rows)} of {len(rows)} with the repair (planned with every trajectory constraint met: "
          f"{sum(r[1] for r in rows)}); still refused with a change found: "
          f"{sum(1 for r in refused if r[4].startswith('suggested'))} of {len(refused)}")
    shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
