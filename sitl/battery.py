"""The simulated 4S LiPo: charge drawn by the current (mAh), what it reports (percent, volts),
and a low-battery fault that overrides the reading."""

from __future__ import annotations

from typing import Callable

HOVER_A, IDLE_ARMED_A, DISARMED_A = 18.0, 2.0, 0.5


class Battery:
    def __init__(self, capacity_mah: Callable[[], float], start_pct: float = 100.0):
        self.capacity_mah = capacity_mah  # read each time: BATT_CAPACITY may be set in flight
        self.start_pct = start_pct  # a battery not full at boot (the day's --battery)
        self.used_mah = 0.0
        self.current_a = 0.0  # the last current drawn, A
        self.override_pct: float | None = None

    def drain(self, current_a: float, dt: float) -> None:
        self.current_a = current_a
        self.used_mah += current_a * dt / 3.6

    def pct(self) -> float:
        if self.override_pct is not None:
            return self.override_pct
        cap = max(self.capacity_mah(), 1.0)
        return max(0.0, self.start_pct - 100.0 * self.used_mah / cap)

    def voltage(self) -> float:
        return 13.0 + 3.8 * self.pct() / 100.0  # 4S LiPo, 13.0 V empty .. 16.8 V full
