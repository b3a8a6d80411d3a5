"""The air mass the simulated vehicle flies in: a steady wind, first-order Gauss-Markov
turbulence about it (time constant 3 s, 1 sigma = a quarter of the wind speed), and gusts
injected as faults.  Horizontal only, NED, m/s."""

from __future__ import annotations

import math
import random

TURB_TAU_S = 3.0
TURB_FRACTION = 0.25


class Wind:
    def __init__(self, speed: float, toward_deg: float, rng: random.Random):
        self.speed, self.toward_deg, self.rng = speed, toward_deg, rng
        self.turb = [0.0, 0.0]
        self.gust: tuple[float, float, float] | None = None  # (vn, ve, until s)

    def add_gust(self, mps: float, toward_deg: float, until: float) -> None:
        d = math.radians(toward_deg)
        self.gust = (mps * math.cos(d), mps * math.sin(d), until)

    def sample(self, now: float, dt: float) -> tuple[float, float]:
        """Advance the turbulence by ``dt`` s and return the wind (north, east) m/s at ``now``."""
        d = math.radians(self.toward_deg)
        wn, we = self.speed * math.cos(d), self.speed * math.sin(d)
        tau, sig = TURB_TAU_S, TURB_FRACTION * self.speed
        for i in range(2):
            self.turb[i] += (-self.turb[i] / tau) * dt + sig * math.sqrt(2 * dt / tau) * self.rng.gauss(0, 1)
        wn, we = wn + self.turb[0], we + self.turb[1]
        if self.gust and now < self.gust[2]:
            wn, we = wn + self.gust[0], we + self.gust[1]
        return wn, we
