"""What really flew: a simulated flight's truth CSVs (one per vehicle, written by the vehicle
simulator, not by this GCS) read into the mission's ENU frame, and the figures a flight is judged
by on them: true separation, true obstacle clearance, true tracking error against the setpoints
the GCS sent (its telemetry CSV).  ENU metres; times are Unix epoch seconds.

"Airborne" is more than :data:`AIRBORNE_M` above the ground.  A pair's separation counts while
either of the two is airborne (a vehicle flown over a landed one counts); clearance counts while
the vehicle is airborne.
"""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from planning.mission import Mission

AIRBORNE_M = 0.3
GRID_S = 0.05  # common time grid of the fleet's truth, s


@dataclass
class Truth:
    """One vehicle's truth: t (T,) epoch s, enu (T, 3) m in the mission frame, wind (T, 2) n/e m/s;
    ``armed_at_end``: whether its motors were armed in the last row (the simulator writes one as it
    stops)."""

    sysid: int
    t: np.ndarray
    enu: np.ndarray
    wind: np.ndarray
    armed_at_end: bool = False


def read_truth(path: Path, sysid: int, mission: Mission) -> Truth:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path}: truth CSV has no rows")
    col = {k: np.array([float(r[k]) for r in rows]) for k in ("t", "lat", "lon", "down")}
    e, n, _ = mission.frame.to_enu(col["lat"], col["lon"])
    wind = (np.stack([[float(r.get("wind_n") or 0.0) for r in rows], [float(r.get("wind_e") or 0.0) for r in rows]],
                     axis=1))
    armed = rows[-1].get("armed", "0") not in ("0", "", "False")
    return Truth(sysid, col["t"], np.stack([e, n, -col["down"]], axis=1), wind, armed_at_end=armed)


def _on_grid(truths: list[Truth]) -> tuple[np.ndarray, np.ndarray]:
    t0 = max(tr.t[0] for tr in truths)
    t1 = min(tr.t[-1] for tr in truths)
    grid = np.arange(t0, t1, GRID_S)
    pos = np.stack([np.stack([np.interp(grid, tr.t, tr.enu[:, k]) for k in range(3)], axis=1) for tr in truths])
    return grid, pos  # (T,), (N, T, 3)


@dataclass
class TruthFigures:
    min_separation_m: float | None        # smallest true distance between two vehicles
    min_separation_pair: list[int] | None
    min_separation_t: float | None        # epoch s
    min_clearance_m: float | None         # smallest true distance from a vehicle's centre to an obstacle surface
    min_clearance_uav: int | None
    min_clearance_obstacle: str | None
    max_tracking_error_m: float | None    # largest |true position - setpoint sent| during the mission
    max_wind_mps: float | None            # strongest wind any vehicle flew in
    duration_s: float

    def to_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) and math.isfinite(v) else v) for k, v in asdict(self).items()}


def tracking_errors(truth: Truth, telemetry_csv: Path, window: tuple[float, float] | None = None) -> np.ndarray:
    """|true position - setpoint| (m) at every telemetry row with a setpoint and a mission clock,
    within ``window`` (epoch s: the mission, from its start to its completion or abort; after that
    the vehicles fly the return, not the setpoints)."""
    lo, hi = window if window is not None else (-math.inf, math.inf)
    out = []
    with open(telemetry_csv, newline="") as fh:
        for r in csv.DictReader(fh):
            if not r.get("mission_t") or not r.get("sp_east"):
                continue
            t = float(r["t"])
            if t < max(truth.t[0], lo) or t > min(truth.t[-1], hi):
                continue
            p = np.array([np.interp(t, truth.t, truth.enu[:, k]) for k in range(3)])
            sp = np.array([float(r["sp_east"]), float(r["sp_north"]), float(r["sp_up"])])
            out.append(float(np.linalg.norm(p - sp)))
    return np.array(out)


def truth_figures(truths: list[Truth], mission: Mission, telemetry: dict[int, Path] | None = None,
                  mission_window: tuple[float, float] | None = None) -> TruthFigures:
    """The figures of one flight on ground truth (``telemetry``: sysid -> the GCS's telemetry CSV;
    ``mission_window``: epoch s of the mission's start and end, for the tracking error)."""
    grid, pos = _on_grid(truths)
    airborne = pos[:, :, 2] > AIRBORNE_M
    best = (math.inf, None, None)
    for a, b in itertools.combinations(range(len(truths)), 2):
        mask = airborne[a] | airborne[b]
        if not mask.any():
            continue
        d = np.linalg.norm(pos[a] - pos[b], axis=1)
        d = np.where(mask, d, np.inf)
        k = int(np.argmin(d))
        if d[k] < best[0]:
            best = (float(d[k]), [truths[a].sysid, truths[b].sysid], float(grid[k]))
    site = mission.site()
    clear = (math.inf, None, None)
    if len(site):
        for n, tr in enumerate(truths):
            if not airborne[n].any():
                continue
            dist = site.surface_distance(pos[n][airborne[n]])  # (T', K), to the true surfaces
            k = np.unravel_index(int(np.argmin(dist)), dist.shape)
            if dist[k] < clear[0]:
                clear = (float(dist[k]), tr.sysid, site.solids[int(k[1])].label)
    track = []
    for tr in truths:
        path = (telemetry or {}).get(tr.sysid)
        if path is not None and Path(path).is_file():
            errs = tracking_errors(tr, Path(path), mission_window)
            if errs.size:
                track.append(float(errs.max()))
    winds = [float(np.hypot(tr.wind[:, 0], tr.wind[:, 1]).max()) for tr in truths if tr.wind.size]
    fin = (lambda v: v if math.isfinite(v) else None)
    return TruthFigures(
        min_separation_m=fin(best[0]), min_separation_pair=best[1], min_separation_t=best[2],
        min_clearance_m=fin(clear[0]), min_clearance_uav=clear[1], min_clearance_obstacle=clear[2],
        max_tracking_error_m=max(track) if track else None, max_wind_mps=max(winds) if winds else None,
        duration_s=float(grid[-1] - grid[0]) if grid.size else 0.0)


@dataclass
class ShapeTimes:
    """When the formation held one transition's shape (:func:`shape_times`); times in seconds
    from the mission's start (t = 0), planned on the plan's own positions, true on the truth."""

    shape: str
    tol_m: float
    planned_reached_s: float | None
    planned_left_s: float | None
    true_reached_s: float | None
    true_left_s: float | None
    true_best_m: float     # the smallest true shape error over the transition (m)

    def to_dict(self) -> dict:
        return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _run_around(ok: np.ndarray, k: int) -> tuple[int, int] | None:
    """First and last index of the run of True in ``ok`` that contains index k (None if ok[k] is False)."""
    if not ok[k]:
        return None
    lo, hi = k, k
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < ok.size - 1 and ok[hi + 1]:
        hi += 1
    return lo, hi


def shape_error(pos: np.ndarray, held: np.ndarray) -> np.ndarray:
    """Largest distance (m) of a vehicle's offset from the fleet centroid to its offset in the held
    shape ``held`` (N, 3), at every sample of ``pos`` (N, T, 3; ENU m): 0 when the formation has
    the shape exactly, wherever its centroid is."""
    off = pos - pos.mean(axis=0, keepdims=True)
    return np.linalg.norm(off - held[:, None, :], axis=-1).max(axis=0)


def shape_times(truths: list[Truth], traj, transition, start_epoch: float, tol_m: float = 0.5,
                slack_s: float = 10.0) -> ShapeTimes:
    """When the formation reached and left ``transition``'s shape, on the plan and on the truth.

    The held shape is the plan's formation (offsets from its centroid) halfway between t2 and t3.
    The formation "has" it while :func:`shape_error` is below ``tol_m``; reached and left are the
    ends of the run below it that holds the plan's midpoint (planned), or the truth's smallest
    error within [t1, t4 + ``slack_s``] on the mission clock (true: ``start_epoch`` is the epoch of
    mission t = 0; truths in slot order)."""
    mid = 0.5 * (transition.t2 + transition.t3)
    k = int(np.clip(np.searchsorted(traj.t, mid), 0, traj.t.size - 1))
    held = traj.pos[:, k] - traj.pos[:, k].mean(axis=0)
    plan_run = _run_around(shape_error(traj.pos, held) < tol_m, k)
    p_reached, p_left = (float(traj.t[plan_run[0]]), float(traj.t[plan_run[1]])) if plan_run else (None, None)
    grid, pos = _on_grid(truths)
    since = grid - start_epoch
    inside = (since >= transition.t1) & (since <= transition.t4 + slack_s)
    if not inside.any():
        return ShapeTimes(transition.shape.kind, tol_m, p_reached, p_left, None, None, math.inf)
    err = np.where(inside, shape_error(pos, held), np.inf)
    best = int(np.argmin(err))
    run = _run_around(err < tol_m, best)
    reached, left = (float(since[run[0]]), float(since[run[1]])) if run else (None, None)
    return ShapeTimes(transition.shape.kind, tol_m, p_reached, p_left, reached, left, float(err[best]))


def centroid_at(truths: list[Truth], t: float) -> tuple[float, float, float]:
    """The fleet's true centroid (ENU m) at epoch ``t``."""
    p = np.mean([[np.interp(t, tr.t, tr.enu[:, k]) for k in range(3)] for tr in truths], axis=0)
    return float(p[0]), float(p[1]), float(p[2])
