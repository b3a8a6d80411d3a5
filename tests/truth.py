"""Ground truth of simulated flights, in the mission's ENU frame, for judging what really flew."""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import numpy as np


def load_truth(path: Path, frame) -> dict[str, np.ndarray]:
    """One vehicle's truth CSV -> arrays: t (epoch s), enu (T, 3) mission ENU m, mode, armed, landed,
    yaw_deg (its true compass heading; NaN where the simulator does not say), images (pictures its
    camera had taken; a row is written at each) and gimbal_pitch_deg, stalled_s (the wall
    seconds its physics loop had lost so far to a starved process; 0 where it does not say)."""
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    lat = np.array([float(r["lat"]) for r in rows])
    lon = np.array([float(r["lon"]) for r in rows])
    up = -np.array([float(r["down"]) for r in rows])
    e, n, _ = frame.to_enu(lat, lon, np.full_like(lat, frame.alt0))
    return {"t": t, "enu": np.stack([e, n, up], axis=1), "mode": np.array([r["mode"] for r in rows]),
            "armed": np.array([float(r["armed"]) for r in rows]), "landed": np.array([float(r["landed"]) for r in rows]),
            "yaw_deg": np.array([float(r.get("yaw_deg") or "nan") for r in rows]),
            "images": np.array([int(r.get("images") or 0) for r in rows]),
            "gimbal_pitch_deg": np.array([float(r.get("gimbal_pitch_deg") or "nan") for r in rows]),
            "stalled_s": np.array([float(r.get("stalled_s") or 0.0) for r in rows])}


def sim_stalled_s(truths: list[dict], t_from: float, t_to: float) -> float:
    """The most wall seconds any vehicle's physics lost between epoch times ``t_from`` and
    ``t_to`` (s): a vehicle starved that long flew that much less, and fell behind its setpoints."""
    return max(float(np.interp(t_to, tr["t"], tr["stalled_s"]) - np.interp(t_from, tr["t"], tr["stalled_s"]))
               for tr in truths)


def heading_at(truth: dict, t: float) -> float:
    """The vehicle's true compass heading (deg) at epoch ``t``, interpolated the short way round."""
    yaw = np.degrees(np.unwrap(np.radians(truth["yaw_deg"])))
    return float(np.interp(t, truth["t"], yaw)) % 360.0


def common_grid(truths: list[dict], dt: float = 0.05, airborne_only: bool = True):
    """Resample every vehicle's ENU truth on one time grid (where all were logging)."""
    t0 = max(tr["t"][0] for tr in truths)
    t1 = min(tr["t"][-1] for tr in truths)
    grid = np.arange(t0, t1, dt)
    pos = np.stack([np.stack([np.interp(grid, tr["t"], tr["enu"][:, k]) for k in range(3)], axis=1)
                    for tr in truths])  # (N, T, 3)
    if airborne_only:
        flying = np.all(pos[:, :, 2] > 0.3, axis=0)
        return grid[flying], pos[:, flying]
    return grid, pos


def min_separation(pos: np.ndarray) -> float:
    """Smallest 3-D distance between any two vehicles over the grid (m)."""
    return float(min(np.linalg.norm(pos[a] - pos[b], axis=1).min()
                     for a, b in itertools.combinations(range(pos.shape[0]), 2)))


def obstacle_intrusions(pos: np.ndarray, site, clearance: float = 0.0) -> list[tuple[int, str, float]]:
    """(uav, obstacle label, closest distance m) for every UAV that came closer than ``clearance``
    to an obstacle's true surface (cylinders, prisms and slabs: :class:`planning.site.SiteGeometry`)."""
    out = []
    if not len(site):
        return out
    d = site.surface_distance(pos)  # (N, T, K)
    for n in range(pos.shape[0]):
        for k, label in enumerate(site.labels):
            if d[n, :, k].min() < clearance:
                out.append((n, label, float(d[n, :, k].min())))
    return out
