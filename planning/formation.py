"""Formation shapes (paper, Section III-A): the nominal triangle and its reconfigurations.

All offsets are in the formation frame, metres: x_F to the right of the direction of travel,
y_F along it (forward), z_F up; centroid at the origin.  With the paper's offsets
Delta T1 = [0, 2, 0], Delta T2 = [-2, -1, 0], Delta T3 = [2, -1, 0], UAV1 is the apex leading
the formation and UAV2/UAV3 are the rear left/right corners.  Nothing here assumes three UAVs.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Shape:
    """A target shape for one gap.

    ``kind`` is nominal/alignment/rotation/shrink; ``offsets`` (N, 3) the target offsets;
    ``angle`` the rotation angle about the forward axis y_F (rad, rotation only); ``scale`` the
    shrink factor (shrink only).  Offsets during a transition are given by :meth:`blend`.
    """

    kind: str
    nominal: np.ndarray
    offsets: np.ndarray
    angle: float = 0.0
    scale: float = 1.0
    reason: str = ""

    def blend(self, sigma: np.ndarray) -> np.ndarray:
        """Offsets (T, N, 3) at blend factors sigma (T,) in [0, 1]: 0 nominal, 1 the shape.

        Rotation turns the triangle as a rigid body through sigma * angle (pair distances stay
        constant throughout); alignment and shrinkage interpolate each offset linearly."""
        sigma = np.asarray(sigma, dtype=float)[:, None, None]
        if self.kind == "rotation":
            return rotate_about_forward(self.nominal, sigma[:, 0, 0] * self.angle)
        return self.nominal[None] + sigma * (self.offsets - self.nominal)[None]

    @property
    def lateral_half_width(self) -> float:
        return lateral_half_width(self.offsets)

    @property
    def vertical_half_extent(self) -> float:
        return float(np.max(np.abs(self.offsets[:, 2])))

    @property
    def displacement(self) -> float:
        """Total distance the UAVs move to take up this shape (m): how big a change it is."""
        return float(np.linalg.norm(self.offsets - self.nominal, axis=1).sum())


def lateral_half_width(offsets: np.ndarray) -> float:
    """Largest sideways (|x_F|) offset of any UAV, metres."""
    return float(np.max(np.abs(offsets[:, 0])))


def min_pair_distance(offsets: np.ndarray) -> float:
    """Smallest distance between two UAVs of a shape (m)."""
    return float(min(np.linalg.norm(a - b) for a, b in itertools.combinations(offsets, 2)))


def rotate_about_forward(offsets: np.ndarray, angle) -> np.ndarray:
    """Rotate offsets (N, 3) about the forward axis y_F by ``angle`` rad (scalar or (T,)).

    Positive angles lift the left side: x' = x cos a + z sin a, z' = -x sin a + z cos a, so with
    the paper's triangle UAV2 (left) climbs, UAV3 (right) descends and UAV1, on the axis, keeps
    its path.  Returns (N, 3) for a scalar angle, (T, N, 3) for an array.
    """
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a)[..., None], np.sin(a)[..., None]
    x, y, z = offsets[:, 0], offsets[:, 1], offsets[:, 2]
    out = np.stack([x * c + z * s, np.broadcast_to(y, np.broadcast(x, c).shape), -x * s + z * c], axis=-1)
    return out


def alignment_offsets(nominal: np.ndarray, spacing: float) -> np.ndarray:
    """The UAVs in one line along the direction of travel, ``spacing`` metres apart, centred.

    UAVs keep their front-to-back order (ties broken left to right), so the leader stays in
    front: with the paper's triangle UAV1 leads, UAV2 is in the middle and UAV3 at the back."""
    n = nominal.shape[0]
    order = sorted(range(n), key=lambda i: (-nominal[i, 1], nominal[i, 0]))
    out = np.zeros_like(nominal)
    for rank, i in enumerate(order):
        out[i, 1] = spacing * ((n - 1) / 2.0 - rank)
    return out


def polygon_offsets(n: int, radius: float) -> np.ndarray:
    """A generalised nominal shape for n UAVs: a regular polygon of ``radius`` with vertex 0
    straight ahead (n = 3 gives an equilateral version of the paper's triangle)."""
    a = np.pi / 2 - 2 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)], axis=-1)


class ShapeError(ValueError):
    """No admissible shape for a gap; the message says why."""


def _fits(offsets: np.ndarray, gap_width: float, r_q: float, margin: float) -> bool:
    return lateral_half_width(offsets) + r_q + margin <= gap_width / 2.0 + 1e-9


def design_shape(kind: str, nominal: np.ndarray, *, gap_width: float, r_q: float, spacing: float,
                 margin: float, rotation_angle: float, vertical_room: float) -> Shape:
    """Design the shape ``kind`` (alignment, rotation, shrink or auto) for a gap ``gap_width``
    metres wide (surface to surface).

    The shape must let every UAV pass with its safe radius r_Q plus ``margin`` to both surfaces
    when the centroid is on the gap's midpoint, keep every pair at least ``spacing`` apart
    (2 r_Q + separation margin), and (rotation) not reach more than ``vertical_room`` metres
    above or below the centroid.  ``auto`` picks the admissible shape that moves the UAVs least.
    Raises :class:`ShapeError` naming the rule that fails.
    """
    if kind == "auto":
        found, reasons = [], []
        for k in ("shrink", "alignment", "rotation"):
            try:
                found.append(design_shape(k, nominal, gap_width=gap_width, r_q=r_q, spacing=spacing, margin=margin,
                                          rotation_angle=rotation_angle, vertical_room=vertical_room))
            except ShapeError as exc:
                reasons.append(str(exc))
        if not found:
            raise ShapeError("no shape fits: " + "; ".join(reasons))
        best = min(found, key=lambda s: s.displacement)
        return Shape(best.kind, best.nominal, best.offsets, best.angle, best.scale,
                     reason=f"auto: least change of {', '.join(s.kind for s in found)}")
    need = f"gap {gap_width:.2f} m needs lateral half-width <= {gap_width / 2 - r_q - margin:.2f} m"
    if kind == "alignment":
        off = alignment_offsets(nominal, spacing)
        shape = Shape("alignment", nominal, off)
    elif kind == "rotation":
        off = rotate_about_forward(nominal, rotation_angle)
        if float(np.max(np.abs(off[:, 2]))) > vertical_room + 1e-9:
            raise ShapeError(f"rotation needs {np.max(np.abs(off[:, 2])):.2f} m above/below the centroid, "
                             f"the altitude band leaves {vertical_room:.2f} m")
        shape = Shape("rotation", nominal, off, angle=rotation_angle)
    elif kind == "shrink":
        hw = lateral_half_width(nominal)
        allowed = gap_width / 2.0 - r_q - margin
        if hw <= 0 or allowed <= 0:
            raise ShapeError(f"shrink cannot help: {need}")
        scale = min(1.0, allowed / hw)
        mind = min_pair_distance(nominal) * scale
        if mind < spacing - 1e-9:
            raise ShapeError(f"shrink to fit the {gap_width:.2f} m gap (x{scale:.2f}) brings UAVs "
                             f"{mind:.2f} m apart, below the {spacing:.2f} m spacing")
        shape = Shape("shrink", nominal, nominal * scale, scale=scale)
    else:
        raise ShapeError(f"unknown shape {kind!r}")
    if not _fits(shape.offsets, gap_width, r_q, margin):
        raise ShapeError(f"{kind} is {shape.lateral_half_width:.2f} m wide either side; {need}")
    if len(nominal) > 1 and min_pair_distance(shape.offsets) < spacing - 1e-9:
        raise ShapeError(f"{kind} brings UAVs {min_pair_distance(shape.offsets):.2f} m apart, "
                         f"below the {spacing:.2f} m spacing")
    return shape
