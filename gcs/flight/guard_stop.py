"""Where the return guard stops a vehicle that closes on another: the candidate that stays
clearest of every other vehicle, so a stop does not undo a split or back into a third UAV.

All positions and velocities are ENU metres and metres per second in the mission frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GuardStop:
    """The chosen stop: ``point`` (ENU m), ``kind`` (``its hold``, ``brake end`` or ``where it
    is``) and ``clear_m``, the least distance from it to where any other vehicle is, would stop
    braking now, or holds."""

    point: np.ndarray
    kind: str
    clear_m: float


def brake_end(p: np.ndarray, v: np.ndarray | None, a_brake: float) -> np.ndarray:
    """ENU m: where a vehicle at ``p`` moving at ``v`` (m/s) comes to rest braking at ``a_brake`` (m/s²)."""
    p = np.asarray(p, dtype=float)
    if v is None:
        return p
    v = np.asarray(v, dtype=float)
    return p + v * float(np.linalg.norm(v)) / (2.0 * a_brake)


def _clearance(point: np.ndarray, others: list[np.ndarray]) -> float:
    """m: the least distance from ``point`` to any of ``others`` ((3,) each; inf without any)."""
    if not others:
        return float("inf")
    return float(np.min(np.linalg.norm(np.stack(others) - point, axis=1)))


def guard_stop(p: np.ndarray, v: np.ndarray | None, a_brake: float, target: np.ndarray | None,
               others: list[tuple[np.ndarray, np.ndarray | None, np.ndarray | None]],
               keep_target_m: float) -> GuardStop:
    """Where to hold a mover at position ``p`` with velocity ``v`` braking at ``a_brake`` (m/s²).

    ``target``: its present hold setpoint, if the GCS gave it one (an abort's hold, perhaps split
    away from its pair); ``others``: (position, velocity or None, hold or None) of every other
    vehicle.  Each candidate is judged where it comes to rest, against where every other vehicle
    is, where it would stop if it braked now, and its hold.  The candidates: keep the target
    (when that clears every other by ``keep_target_m``), stop where braking ends (no coming back),
    or stop where it is (it brakes past that point and comes back to it); without a kept target
    the one with the larger clearance wins (the brake end on a tie)."""
    pts: list[np.ndarray] = []
    for q, qv, hold in others:
        pts += [np.asarray(q, dtype=float), brake_end(q, qv, a_brake)]
        if hold is not None:
            pts.append(np.asarray(hold, dtype=float))
    if target is not None:
        t = np.asarray(target, dtype=float)
        kept = GuardStop(t, "its hold", _clearance(t, pts))
        if kept.clear_m >= keep_target_m:
            return kept
    p = np.asarray(p, dtype=float)
    b = brake_end(p, v, a_brake)
    cands = [GuardStop(b, "brake end", _clearance(b, pts)), GuardStop(p, "where it is", _clearance(p, pts))]
    return max(cands, key=lambda c: (c.clear_m, c.kind == "brake end"))
