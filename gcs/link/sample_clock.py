"""When a vehicle took a sample, on this process's clock: its ``time_boot_ms`` mapped onto
``time.monotonic()``.

A position is only as good as the time it belongs to.  Stamped when it reaches the GCS, a sample
delayed on the way (a Wi-Fi retry, a starved GCS process, MAVSDK's queue) reads as a vehicle that
is behind: at 3 m/s, 0.3 s of delay is 0.9 m of tracking error that is not there, enough to slow
the mission clock or hold it at a transition.  The firmware stamps each GLOBAL_POSITION_INT with
its boot time (ms); this maps that onto the GCS's clock, so the position can be carried forward
to "now" from when it was true.

The map is the offset ``received - boot`` of the least delayed sample seen: every sample's offset
is its true offset plus its delay (never negative), so the smallest is the truest.  That minimum
is let to creep up by :data:`DRIFT` (s/s, the two crystals' rate difference; a few 1e-5 in
practice) so that it follows the clocks' drift, and it starts again when the vehicle reboots (its
boot time goes back).  A stamp is never later than the sample's arrival.  A sample's *delay* is
its arrival after its stamp: the time it took beyond the quickest sample's trip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

DRIFT = 2e-4          # s/s the offset may rise by between samples (200 ppm: ten times a crystal's)
REBOOT_BACK_S = 1.0   # the vehicle's boot time going back by more than this: it rebooted


@dataclass
class SampleClock:
    """One vehicle's boot time → this process's monotonic time (seconds)."""

    offset: float = math.inf       # s: monotonic minus boot time, of the least delayed sample
    last_boot: float = -math.inf   # s: the vehicle's boot time of the last sample
    last_received: float = math.nan
    delays: list[float] = field(default_factory=list)  # s: each sample's arrival after its stamp

    def stamp(self, boot_ms: int | float, received: float) -> float:
        """The monotonic time (s) at which the vehicle took a sample stamped ``boot_ms`` (its
        time since boot, ms) that arrived at ``received`` (monotonic s)."""
        boot = float(boot_ms) / 1000.0
        if boot < self.last_boot - REBOOT_BACK_S or not math.isfinite(self.offset):
            self.offset = received - boot  # first sample, or a reboot: start again
        else:
            creep = DRIFT * max(received - self.last_received, 0.0)
            self.offset = min(self.offset + creep, received - boot)
        self.last_boot, self.last_received = boot, received
        t = min(boot + self.offset, received)
        self.delays.append(received - t)
        return t

    def delay_summary(self) -> dict[str, float]:
        """The samples' delays on the way (ms): median, 99th percentile and worst, and how many."""
        d = sorted(self.delays)
        if not d:
            return {"samples": 0}
        return {"samples": len(d), "p50_ms": round(1000 * d[len(d) // 2], 1),
                "p99_ms": round(1000 * d[min(len(d) - 1, int(0.99 * len(d)))], 1), "max_ms": round(1000 * d[-1], 1)}
