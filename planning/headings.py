"""Where each UAV faces along the plan: its direction of travel, turned toward its surface for
its pictures, never faster than the inspection's yaw rate.

A Solo's gimbal has pitch only, so a camera is aimed at a surface by yawing the vehicle
(:mod:`planning.capture` plans each picture's heading).  Outside its pictures a UAV faces the
formation's direction of travel (the centroid's, held where it stands still).  For a run of
pictures it turns early enough to face the first one's heading at its time, follows the pictures'
headings between them (the capture plan spaces them by their turn at the yaw rate), holds the
last one's, and turns back to the travel heading afterwards.  A forward rate limit at
``yaw_rate_deg_s`` over the whole schedule keeps every turn, the ones to and from the travel
heading included, within that rate.

Frames: compass bearings in degrees (0 north, clockwise), the mission clock's seconds (the
trajectory's own time grid).
"""

from __future__ import annotations

import numpy as np

from .capture import CapturePlan
from .geometry import compass_deg
from .trajectory import Trajectories


def _wrap(d: np.ndarray | float) -> np.ndarray | float:
    """An angle difference (deg) on (-180, 180]."""
    return -((-np.asarray(d) + 180.0) % 360.0 - 180.0)


def travel_headings(traj: Trajectories) -> np.ndarray:
    """(T,) compass deg: the centroid's direction of travel at every time of the plan, held
    where it moves slower than 0.1 mm a sample (and, before it first moves, its first heading)."""
    v = np.gradient(traj.centroid, axis=0)
    moving = np.hypot(v[:, 0], v[:, 1]) > 1e-4
    yaw = np.zeros(traj.t.size)
    if not moving.any():
        return yaw
    raw = compass_deg(np.degrees(np.arctan2(v[:, 0], v[:, 1])))
    idx = np.where(moving, np.arange(traj.t.size), 0)
    np.maximum.accumulate(idx, out=idx)  # the last moving sample at or before each time
    idx[: int(np.argmax(moving))] = int(np.argmax(moving))
    return raw[idx]


def _rate_limited(t: np.ndarray, want: np.ndarray, rate: float, start: float) -> np.ndarray:
    """Follow ``want`` (deg) from ``start``, turning at most ``rate`` deg/s between samples."""
    out = np.empty_like(want)
    cur = start
    for i in range(t.size):
        step = rate * (t[i] - t[i - 1]) if i else 0.0
        cur = compass_deg(cur + float(np.clip(_wrap(want[i] - cur), -step, step)))
        out[i] = cur
    return out


def uav_headings(traj: Trajectories, capture: CapturePlan | None, yaw_rate_deg_s: float) -> np.ndarray:
    """(N, T) compass deg: each UAV's heading at every time of the plan (see the module).

    A UAV with no pictures faces the travel heading throughout.  Pictures closer together than
    two half-turns (2 x 180 deg at the yaw rate) stay one run: the UAV does not turn back to the
    travel heading between them."""
    if yaw_rate_deg_s <= 0:
        raise ValueError(f"yaw_rate_deg_s must be positive, got {yaw_rate_deg_s}")
    t = np.asarray(traj.t, dtype=float)
    travel = travel_headings(traj)
    lead = 180.0 / yaw_rate_deg_s  # s: the longest turn
    out = np.empty((traj.n_uavs, t.size))
    for n in range(traj.n_uavs):
        want = travel.copy()
        shots = sorted(capture.for_uav(n + 1), key=lambda s: s.t) if capture is not None else []
        runs: list[list] = []
        for s in shots:
            if runs and s.t - runs[-1][-1].t <= 2 * lead:
                runs[-1].append(s)
            else:
                runs.append([s])
        for run in runs:
            ts = np.array([s.t for s in run])
            ys = np.array([s.yaw_deg for s in run])
            ys = ys[0] + np.concatenate([[0.0], np.cumsum(_wrap(np.diff(ys)))])  # unwrapped: the short way round
            before = (t >= ts[0] - lead) & (t < ts[0])
            inside = (t >= ts[0]) & (t <= ts[-1])
            after = (t > ts[-1]) & (t <= ts[-1] + lead)
            want[before] = compass_deg(ys[0])
            want[inside] = compass_deg(np.interp(t[inside], ts, ys))
            want[after] = compass_deg(ys[-1])
        out[n] = _rate_limited(t, want, yaw_rate_deg_s, want[0])
    return out


def max_turn_rate(t: np.ndarray, headings: np.ndarray) -> float:
    """The fastest turn (deg/s) in (..., T) headings on the time grid ``t``."""
    if t.size < 2:
        return 0.0
    return float(np.max(np.abs(_wrap(np.diff(headings, axis=-1))) / np.diff(t)))


__all__ = ["max_turn_rate", "travel_headings", "uav_headings"]
