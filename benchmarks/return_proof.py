"""The return proof on the shipped missions: how safe each way home is, for several GUID_TIMEOUTs,
and how long the proof takes.

For each mission and GUID_TIMEOUT: the chosen RTL heights, the worst pair distance and obstacle
clearance of the GCS-commanded and lost-GCS returns (which refuse a plan), the same for a single
lost link (warned), and the time the proof takes (one assignment, and choosing among all).

    python benchmarks/return_proof.py [--guid 0.5,1,2,3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.plan.mission_plan import plan_mission  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402
from planning.return_proof import ReturnParams, choose_return, prove_return  # noqa: E402

MISSIONS = ("bridge-alignment", "bridge-rotation", "bridge-shrink", "bridge-two-gaps", "bridge-three-gaps")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--guid", default="0.5,1,2,3", help="GUID_TIMEOUT values, s")
    args = ap.parse_args()
    guids = [float(g) for g in args.guid.split(",")]
    print(f"{'mission':>17} {'GUID s':>6} {'heights m':>12} {'pair m':>7} {'clear m':>8} {'1-link pair':>11} "
          f"{'1-link clear':>12} {'refused':>7} {'warned':>6} {'prove s':>7} {'choose s':>8}")
    for name in MISSIONS:
        m = load_mission(ROOT / "missions" / f"{name}.yaml")
        mp = plan_mission(m)
        for g in guids:
            rp = ReturnParams.from_mission(m, guid_timeout=g)
            t0 = time.perf_counter()
            prove_return(mp.trajectories, m, params=rp)
            t1 = time.perf_counter()
            c = choose_return(mp.trajectories, m, rp)
            t2 = time.perf_counter()
            print(f"{name:>17} {g:>6g} {','.join(f'{h:g}' for h in c.heights):>12} {c.worst_pair_m:>7.2f} "
                  f"{c.worst_clearance_m:>8.2f} {c.single_link_worst_pair_m:>11.2f} "
                  f"{c.single_link_worst_clearance_m:>12.2f} {len(c.violations):>7} {len(c.warnings):>6} "
                  f"{t1 - t0:>7.2f} {t2 - t1:>8.2f}", flush=True)
        print(f"{'':>17} bars: pairs >= {c.pair_limit_m:.2f} m, obstacles >= {c.obstacle_limit_m:.2f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
