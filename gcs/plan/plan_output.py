"""Files of a planned mission: plan.json, report.json, capture.json (every planned picture and the
coverage of each inspected surface), trajectories/uav-N.csv and PNG plots."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from planning.trajectory import PHASES

from .mission_plan import MissionPlan


def _r(x, nd=3):
    return np.round(np.asarray(x, dtype=float), nd).tolist()


def report_dict(mp: MissionPlan) -> dict:
    """The machine-readable verdict of a plan (report.json)."""
    plan, chk, traj, m = mp.plan, mp.check, mp.trajectories, mp.mission
    pr = plan.problem
    return {
        "mission": m.name,
        "feasible": mp.feasible,
        "reasons": mp.reasons,
        "optimiser": plan.optimiser,
        "seed": m.planner.seed,
        "cost": {"total": plan.cost, **plan.terms},
        "planning_time_s": plan.planning_time_s,
        "iwps": [{"between": list(g.labels), "east": float(g.iwp[0]), "north": float(g.iwp[1]),
                  "gap_width_m": g.width, "shape": g.shape.kind, "shape_reason": g.shape.reason}
                 for g in pr.layout.gaps],
        "candidate_iwps": [{"between": [m.labels[g.p], m.labels[g.q]],
                            "east": float(g.iwp[0]), "north": float(g.iwp[1]), "gap_width_m": g.width}
                           for g in pr.candidate_gaps],
        "notes": pr.notes,
        "min_separation_m": chk.min_separation_m,
        "max_pair_distance_m": chk.max_pair_distance_m,
        "min_obstacle_clearance_m": chk.min_obstacle_clearance_m,
        "altitude_range_m": list(chk.altitude_range_m),
        "max_speed_mps": chk.max_speed_mps,
        "max_accel_mps2": chk.max_accel_mps2,
        "violations": [v.to_dict() for v in chk.violations],
        "return_proof": mp.return_proof.to_dict(),
        "return_repair": {"stretches_m": [[round(a, 2), round(b, 2), f] for a, b, f in mp.repair.stretches],
                          "rounds": [{"factor": f, "violations": n} for f, n in mp.repair.rounds],
                          "passed": mp.repair.passed},
        "capture": {"pictures": len(mp.capture.shots), "target_coverage": mp.capture.target,
                    "required_coverage": mp.capture.required, "warnings": mp.capture.warnings,
                    "surfaces": [c.to_dict() for c in mp.capture.surfaces]},
        "transitions": [{"between": list(tr.labels), "shape": tr.shape.kind, **tr.times,
                         "delta_d_in_m": _r(tr.delta_d_in), "delta_d_out_m": _r(tr.delta_d_out),
                         "delta_v_in_mps": _r(tr.delta_v_in), "delta_v_out_mps": _r(tr.delta_v_out)}
                        for tr in traj.transitions],
        "duration_s": traj.duration_s,
        "path_end_s": traj.path_end_s,
        "rate_hz": traj.rate_hz,
    }


def plan_dict(mp: MissionPlan) -> dict:
    """The centroid path (plan.json): waypoints and the sampled path, ENU and geodetic."""
    plan, m = mp.plan, mp.mission
    f = m.frame
    return {
        "mission": m.name,
        "frame": {"type": "ENU", "origin": {"lat": f.lat0, "lon": f.lon0, "alt": f.alt0}, "units": "m"},
        "waypoints_enu": _r(plan.nodes),
        "waypoints_geodetic": _r(f.enu_to_geodetic_array(plan.nodes), 8),
        "path_enu": _r(plan.samples),
        "path_geodetic": _r(f.enu_to_geodetic_array(plan.samples), 8),
        "convergence": _r(plan.history, 6),
    }


def write_outputs(mp: MissionPlan, out: Path, *, plots: bool = True) -> list[Path]:
    """Write every output file under ``out`` and return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, data in (("plan.json", plan_dict(mp)), ("report.json", report_dict(mp)),
                       ("capture.json", mp.capture.to_dict())):
        p = out / name
        p.write_text(json.dumps(data, indent=2, allow_nan=name == "report.json"))
        written.append(p)
    written += write_trajectory_csvs(mp, out / "trajectories")
    if plots:
        from .plots import write_plots
        written += write_plots(mp, out)
    return written


def write_trajectory_csvs(mp: MissionPlan, folder: Path) -> list[Path]:
    """One CSV per UAV: t, ENU x,y,z, vx,vy,vz, lat, lon, alt, phase."""
    folder.mkdir(parents=True, exist_ok=True)
    traj = mp.trajectories
    paths = []
    for n in range(traj.n_uavs):
        geo = traj.geodetic(n)
        p = folder / f"uav-{n + 1}.csv"
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t", "x", "y", "z", "vx", "vy", "vz", "lat", "lon", "alt", "phase"])
            for k in range(traj.t.size):
                w.writerow([f"{traj.t[k]:.3f}", *(f"{v:.4f}" for v in traj.pos[n, k]),
                            *(f"{v:.4f}" for v in traj.vel[n, k]),
                            f"{geo[k, 0]:.8f}", f"{geo[k, 1]:.8f}", f"{geo[k, 2]:.3f}", PHASES[traj.phase[k]]])
        paths.append(p)
    return paths
