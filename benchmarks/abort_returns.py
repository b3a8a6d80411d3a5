"""Is every return safe?  Aborts at each mission time, judged on the simulators' ground truth.

Two ways a flight ends early, at mission times T = 18 … 30 s (1 s steps, by default):

* ``ctrl-c``: ``formation-gcs run --sim`` gets SIGINT at T: the GCS brakes the formation along
  the plan, holds, climbs everyone to the RTL heights and sends them home;
* ``killed``: vehicles started by ``formation-gcs sitl``, flown by ``formation-gcs run --fleet``,
  and the GCS gets SIGKILL at T: each vehicle runs on its last setpoint for GUID_TIMEOUT, waits
  out its own FS_GCS_TIMEOUT and returns on its own RTL; inside the return proof's brake windows
  (under the bridge deck) it brakes and hovers instead (FS_GCS_ENABLE 7), which is what is expected
  there ("hover": nobody climbs more than 1 m, nobody lands).

For each flight, from T until all are down: the smallest true distance between two airborne
vehicles (against 2 r_Q), the smallest true clearance to an obstacle surface (against r_Q), and
whether every vehicle landed and disarmed near its home.

    python benchmarks/abort_returns.py [--mission missions/bridge-alignment.yaml] [--times 18:30]
                                       [--modes ctrl-c,killed] [--parallel 3] [--fast]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.plan.mission_plan import plan_mission  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402
from tests.return_flights import ctrl_c, killed  # noqa: E402

EDGE_S = 0.5  # s: a kill this close to a brake window's edge may end either way

def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default=str(ROOT / "missions" / "bridge-alignment.yaml"))
    ap.add_argument("--times", default="18:30", help="FIRST:LAST mission times, s (1 s steps), or a comma list")
    ap.add_argument("--modes", default="ctrl-c,killed")
    ap.add_argument("--parallel", type=int, default=3)
    ap.add_argument("--fast", action="store_true", help="faster simulated climbs/descents (shorter runs)")
    args = ap.parse_args()
    if ":" in args.times:
        a, b = (float(x) for x in args.times.split(":"))
        times = list(np.arange(a, b + 1e-9, 1.0))
    else:
        times = [float(x) for x in args.times.split(",")]
    m = load_mission(args.mission)
    limit = 2 * m.constraints.r_q
    out = Path(tempfile.mkdtemp(prefix="abort-returns-"))
    jobs = [(mode, t) for mode in args.modes.split(",") for t in times]
    fn = {"ctrl-c": ctrl_c, "killed": killed}
    windows = plan_mission(m).return_proof.brake_windows

    def expect(mode: str, t: float) -> set[str]:
        if mode != "killed":
            return {"home"}
        inside = {any(a + d <= t <= b - d for a, b in windows) for d in (-EDGE_S, EDGE_S)}
        return {"hover" if x else "home" for x in inside}

    if windows:
        print("brake windows (plan s): " + ", ".join(f"{a:.1f}-{b:.1f}" for a, b in windows))
    print(f"{m.name}: {len(jobs)} flights ({args.modes}) at T = {times[0]:g}..{times[-1]:g} s, "
          f"{args.parallel} at a time; bars: pairs >= 2 r_Q = {limit:.2f} m, obstacles >= r_Q = {m.constraints.r_q} m")
    print(f"{'mode':>7} {'T s':>5} {'min sep m':>10} {'min clear m':>12} {'ends':>6} {'home m':>7} {'exit':>5}")
    bad = 0
    with ThreadPoolExecutor(args.parallel) as pool:
        futures = [pool.submit(fn[mode], args.mission, t, out, args.fast,
                               **({"wait_s": 35.0} if expect(mode, t) == {"hover"} else {})) for mode, t in jobs]
        for (mode, t), fut in zip(jobs, futures):
            r = fut.result()
            if "error" in r:
                bad += 1
                print(f"{mode:>7} {t:>5.0f}  {r['error']}", flush=True)
                continue
            ends = "home" if r["all_down"] else "hover" if r["max_rise_m"] < 1.0 else "NO"
            ok = r["min_separation_m"] >= limit and r["min_clearance_m"] >= m.constraints.r_q and ends in expect(mode, t)
            bad += not ok
            print(f"{mode:>7} {t:>5.0f} {r['min_separation_m']:>10.2f} {r['min_clearance_m']:>12.2f} "
                  f"{ends:>6} {r['worst_home_m']:>7.2f} {r.get('exit', ''):>5}"
                  f"{'' if ok else '   <-- NOT SAFE'}", flush=True)
    print(f"{len(jobs) - bad}/{len(jobs)} safe on ground truth (logs and truth CSVs in {out})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
