"""The predicted-separation rule's closest predicted pair over a stretch of a flown mission,
reconstructed offline from the flight's telemetry CSVs and the plan.

    python benchmarks/predicted_pair.py LOG MISSION T_FROM T_TO

``LOG``: a flight's log folder (``telemetry-N.csv``: ENU m positions, velocities and the
setpoint each was compared with); ``MISSION``: the shipped mission's name (planned afresh,
deterministically); ``T_FROM``/``T_TO``: mission clock s.  Each UAV is predicted as the monitor
predicts it, with the monitor's own :func:`gcs.flight.safety.predict_positions`: its planned positions ``prediction_horizon``
/4, /2, 3/4 and 1 ahead, plus its present error and error rate run on linearly.  The clock's rate
is taken as 1 (the monitor scales the setpoint's velocity by it), so where the clock slowed this
is an estimate.  Printed: the closest predicted pair, when, and both UAVs' error (m) and error
rate (m/s) then, so flights of the simulated vehicle and of ArduCopter SITL compare term by term.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from gcs.plan.mission_plan import plan_mission  # noqa: E402
from gcs.flight.safety import Setpoint, predict_positions, prediction_taus  # noqa: E402
from gcs.link.vehicle_state import VehicleState  # noqa: E402
from planning.mission_files import load_mission  # noqa: E402

COLUMNS = ("t", "mission_t", "east", "north", "up", "v_east", "v_north", "v_up", "sp_east", "sp_north", "sp_up")


def _telemetry(path: Path) -> np.ndarray:
    """(rows, 11) floats of COLUMNS, the rows inside the mission clock with a position."""
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["mission_t"] and r["east"] and r["sp_east"]]
    return np.array([[float(r[c]) for c in COLUMNS] for r in rows])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", type=Path)
    ap.add_argument("mission")
    ap.add_argument("t_from", type=float)
    ap.add_argument("t_to", type=float)
    a = ap.parse_args()
    mp = plan_mission(load_mission(ROOT / "missions" / f"{a.mission}.yaml"))
    traj, n_uav = mp.trajectories, mp.trajectories.n_uavs
    taus = prediction_taus(mp.mission.execution.prediction_horizon).tolist()
    tel = [_telemetry(a.log / f"telemetry-{n}.csv") for n in range(1, n_uav + 1)]
    grid = np.arange(max(x[0, 0] for x in tel), min(x[-1, 0] for x in tel), 0.05)  # epoch s
    cols = [np.stack([np.interp(grid, x[:, 0], x[:, k]) for k in range(len(COLUMNS))], axis=1) for x in tel]
    clock = cols[0][:, 1]
    best = None
    for g in np.nonzero((clock >= a.t_from) & (clock <= a.t_to))[0]:
        c = float(clock[g])
        _, vel = traj.sample_at(c)
        ahead = [traj.sample_at(c + tau)[0] for tau in taus]
        err = [cols[n][g, 2:5] - cols[n][g, 8:11] for n in range(n_uav)]
        rate = [cols[n][g, 5:8] - vel[n] for n in range(n_uav)]
        pred = []
        for n in range(n_uav):
            state = VehicleState(n + 1, f"UAV{n + 1}", n, vel_enu=cols[n][g, 5:8])
            sp = Setpoint(cols[n][g, 8:11], vel[n], [(t, a[n]) for t, a in zip(taus, ahead)])
            pred.append(np.array(predict_positions(state, cols[n][g, 2:5].tolist(), sp, taus)))
        for i, j in itertools.combinations(range(n_uav), 2):
            d = float(np.linalg.norm(pred[i] - pred[j], axis=1).min())
            if best is None or d < best[0]:
                best = (d, c, i, j, err[i], rate[i], err[j], rate[j])
    if best is None:
        print(f"no telemetry between mission t {a.t_from:g} and {a.t_to:g} s", file=sys.stderr)
        return 2
    d, c, i, j, ei, ri, ej, rj = best
    print(f"{a.log}: closest predicted pair {d:.2f} m at mission t {c:.2f} s, UAV{i + 1} & UAV{j + 1}")
    for n, e, r in ((i, ei, ri), (j, ej, rj)):
        print(f"  UAV{n + 1}: error {np.round(e, 2).tolist()} m, error rate {np.round(r, 2).tolist()} m/s (ENU)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
