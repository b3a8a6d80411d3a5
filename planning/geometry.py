"""Geometric primitives in the mission ENU frame (metres).

Obstacles are vertical cylinders standing on the ground, given as an array of rows
``[east, north, radius, height]``.
"""

from __future__ import annotations

import numpy as np


def smoothstep5(x: np.ndarray | float) -> np.ndarray:
    """Quintic (minimum-jerk) smoothstep on [0, 1]: 0 -> 1 with zero slope and curvature at both
    ends; clamps outside.  Used for every offset and speed blend, so nothing gets a velocity or
    acceleration step."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of a 1-D boolean mask (stop exclusive)."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def cylinder_distance(px, py, pz, ox, oy, radius, height):
    """Elementwise core of :func:`centre_distance` (all arguments broadcast together)."""
    dx = px - ox
    dy = py - oy
    h = np.sqrt(dx * dx + dy * dy)
    above = pz - height
    over = np.maximum(above, 0.0)
    rim = radius + np.sqrt(np.maximum(h - radius, 0.0) ** 2 + over**2)
    return np.where(above > 0.0, rim, h)


def centre_distance(points: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Distance d_{l,k} between points and obstacles, measured like the distance to the
    obstacle's axis (Eq. 4's d).

    Beside a cylinder (point at or below its top) it is the horizontal distance to the axis;
    above the top it is ``radius + distance to the cylinder's top rim/face``, so it keeps growing
    as the point climbs clear; it is never less than the horizontal distance.  ``points`` is
    (..., 3), ``obstacles`` (K, 4); returns (..., K).
    """
    p = points[..., None, :]
    return cylinder_distance(p[..., 0], p[..., 1], p[..., 2], obstacles[:, 0], obstacles[:, 1],
                             obstacles[:, 2], obstacles[:, 3])


def surface_distance(points: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Distance from points (..., 3) to the surface of each solid cylinder (K, 4), metres;
    negative inside (depth below the side surface).  Returns (..., K)."""
    return centre_distance(points, obstacles) - obstacles[:, 2]


def heading_frame(tangent_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit forward and right vectors (ENU, horizontal) from horizontal tangents (..., 2).

    The formation frame has y_F forward (direction of travel), x_F to the right, z_F up: with
    forward = north, right = east.  A zero tangent gives forward = north.
    """
    t = np.asarray(tangent_xy, dtype=float)
    norm = np.linalg.norm(t, axis=-1, keepdims=True)
    fwd = np.where(norm > 1e-9, t / np.where(norm > 1e-9, norm, 1.0), np.array([0.0, 1.0]))
    right = np.stack([fwd[..., 1], -fwd[..., 0]], axis=-1)
    return fwd, right


def formation_to_enu(offsets_f: np.ndarray, fwd: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Rotate formation-frame offsets (..., N, 3) [x right, y forward, z up] into ENU using the
    per-sample heading (fwd, right: (..., 2)).  This is R_IF for a level formation: the frame
    yaws with the path, it neither pitches with climbs nor banks in turns."""
    x = offsets_f[..., 0]
    y = offsets_f[..., 1]
    e = x * right[..., None, 0] + y * fwd[..., None, 0]
    n = x * right[..., None, 1] + y * fwd[..., None, 1]
    return np.stack([e, n, offsets_f[..., 2]], axis=-1)


def compass_deg(d):
    """An angle (deg) on [0, 360), array or float: ``d % 360`` alone gives 360.0 for a tiny
    negative d (-1e-15 + 360 rounds to 360), e.g. a path due north whose direction is a rounding
    step west of it."""
    h = np.mod(d, 360.0)
    return np.where(h >= 360.0, 0.0, h) if np.ndim(h) else (0.0 if h >= 360.0 else float(h))
