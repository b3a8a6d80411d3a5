"""Per-UAV trajectories as data (paper, Section III-C): the sampled positions, velocities and
accelerations of N UAVs on the mission clock, their phases and their reconfigurations' t1–t4.

Built from a centroid plan by :func:`planning.trajectory_build.build_trajectories`; read by
everything after planning (the return proof, the capture plan, the GCS's stream) without the
planner.  ENU metres, m/s, m/s^2; the mission clock in seconds (t = 0 when the formation leaves
its start slots, t < 0 the climb from the ground).  Nothing here is tied to three UAVs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .formation import Shape
from .frames import LocalFrame

PHASES = ("takeoff", "nominal", "transforming", "holding", "restoring", "hold")
TAKEOFF, NOMINAL, TRANSFORMING, HOLDING, RESTORING, HOLD = range(len(PHASES))


@dataclass
class Transition:
    """Timing and cost of one reconfiguration (seconds on the mission clock, metres, m/s).

    ``delta_d_in``/``delta_d_out`` are the paper's Δd_n: how much farther (m) UAV n travels than
    the centroid over [t1, t2] / [t3, t4]; ``delta_v_in``/``delta_v_out`` the mean ground-speed
    increment ΔV_n (m/s) that it takes."""

    gap_index: int
    labels: tuple[str, str]
    shape: Shape
    t1: float
    t2: float
    t3: float
    t4: float
    inspect: tuple[int, ...] = ()
    delta_d_in: np.ndarray = field(default_factory=lambda: np.zeros(0))
    delta_d_out: np.ndarray = field(default_factory=lambda: np.zeros(0))
    delta_v_in: np.ndarray = field(default_factory=lambda: np.zeros(0))
    delta_v_out: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def times(self) -> dict[str, float]:
        return {"t1": self.t1, "t2": self.t2, "t3": self.t3, "t4": self.t4}


@dataclass
class Trajectories:
    """Sampled trajectories of N UAVs (index n is UAV n+1 and formation slot n)."""

    t: np.ndarray            # (T,) mission clock, s
    phase: np.ndarray        # (T,) index into PHASES
    pos: np.ndarray          # (N, T, 3) ENU m
    vel: np.ndarray          # (N, T, 3) ENU m/s
    acc: np.ndarray          # (N, T, 3) ENU m/s^2
    centroid: np.ndarray     # (T, 3) ENU m
    offsets: np.ndarray      # (T, N, 3) formation-frame offsets, m
    transitions: list[Transition]
    rate_hz: float
    frame: LocalFrame
    path_end_s: float        # when the centroid reaches the goal (s)

    @property
    def n_uavs(self) -> int:
        return self.pos.shape[0]

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    def geodetic(self, n: int) -> np.ndarray:
        """(T, 3) [lat deg, lon deg, alt m] of UAV n (0-based)."""
        return self.frame.enu_to_geodetic_array(self.pos[n])

    @property
    def start_index(self) -> int:
        """Index of mission time 0 (the formation at its start slots)."""
        return int(np.argmin(np.abs(self.t)))

    def start_slots(self) -> np.ndarray:
        """(N, 3) ENU start slot of each UAV: its planned position at mission time 0."""
        return self.pos[:, self.start_index]

    def phase_name(self, i: int) -> str:
        """The name of the phase sample ``i`` is in (one of :data:`PHASES`)."""
        return PHASES[int(self.phase[i])]

    def sample_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (N, 3) at mission time t, linearly interpolated (ENU)."""
        # min/max, not np.clip: the same values, without numpy's cost on scalars (the GCS samples
        # five times a tick)
        i = min(max(int(np.searchsorted(self.t, t)) - 1, 0), self.t.size - 2)
        w = min(max(float((t - self.t[i]) / (self.t[i + 1] - self.t[i])), 0.0), 1.0)
        p = self.pos[:, i] * (1 - w) + self.pos[:, i + 1] * w
        v = self.vel[:, i] * (1 - w) + self.vel[:, i + 1] * w
        return p, v
