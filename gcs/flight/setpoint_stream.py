"""The setpoint stream's schedule and what it sent.

Every tick (``1 / rate_hz`` s on the flight clock, :mod:`gcs.flight.flight_time`) each GCS-controlled UAV gets its
position + velocity setpoint (ENU m, m/s) from :meth:`Trajectories.sample_at` at the plan time of
the mission clock, with the velocity feed-forward scaled by the clock's rate factor, and a heading
``YAW_LEAD_S`` of wall time ahead.  A tick that is late by whole periods is skipped, and the
schedule kept.  What was sent is kept: each vehicle's tracking error is measured against it (as the
firmware runs a target on with its velocity, for GUID_TIMEOUT at most), and an abort holds from it.

The stream's driver (when to tick, when to stop, what the clock does) is
:meth:`gcs.flight.executor.MissionExecutor._stream`; the clock is :mod:`gcs.flight.mission_clock`.
"""

from __future__ import annotations

import asyncio
import math
from typing import Callable

import numpy as np

from planning.trajectory import Trajectories

from ..link.vehicle_core import VehicleCore
from . import flight_time
from .abort_holds import StreamNow
from .mission_clock import MissionClock
from .safety import Setpoint, extrapolated

YAW_LEAD_S = 0.25  # s: headings are sent this far ahead; ArduCopter 4.7 SITL's heading lagged its target
                   # by 0.24-0.28 s while photographing (sitl.flight_control.YAW_LAG_S models the same)


class SetpointStream:
    """The tick schedule, the setpoints of a tick, and the record of what was sent.

    ``yaw`` is the (N slots, T samples) compass heading table (deg) of :func:`planning.headings.uav_headings`
    on ``traj.t``; ``taus`` the look-ahead times (s) of the predicted-separation rule."""

    def __init__(self, traj: Trajectories, yaw: np.ndarray, rate_hz: float, guid_timeout: float,
                 taus: list[float]):
        self.traj, self._yaw, self._taus = traj, yaw, taus
        self.period = 1.0 / rate_hz
        self.guid_timeout = guid_timeout
        self.stop = asyncio.Event()  # set: no more setpoints (a send under way is dropped)
        self.sp: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # sysid -> last (position, velocity) sent (ENU)
        self.sent_at: dict[int, float] = {}  # sysid -> when it went (monotonic s)
        self.tracking_errors: dict[int, float] = {}
        self.tracking_error = 0.0
        self.tick_lateness_ms: list[float] = []
        self.tick_times: list[float] = []
        self.ticks_skipped = 0
        self.started = False
        self._t0 = 0.0
        self._k = 0

    def begin(self, t0: float) -> None:
        """The schedule's first tick is at ``t0`` (monotonic s)."""
        self._t0, self._k, self.started = t0, 0, True

    async def next_tick(self) -> float | None:
        """Sleep to the next tick and return its time (monotonic s); None once stopped."""
        if self.stop.is_set():
            return None
        target_t = self._t0 + self._k * self.period
        delay = target_t - flight_time.now()
        if delay > 0:
            await asyncio.sleep(delay)
        now = flight_time.now()
        late = now - target_t
        if late > self.period:  # fell behind by whole ticks: skip them, keep the schedule
            self._k = int((now - self._t0) / self.period)
            self.ticks_skipped += int(late / self.period)
        self.tick_lateness_ms.append(late * 1000.0)
        self.tick_times.append(now)
        self._k += 1
        return None if self.stop.is_set() else now

    def measure(self, now: float, vehicles: list[VehicleCore]) -> dict[int, float]:
        """Each vehicle's distance (m) from its GUIDED target at ``now``: the last setpoint sent,
        run on with its velocity since it was sent, as the firmware runs it (GUID_TIMEOUT at most).
        Kept as ``tracking_errors`` and their largest, ``tracking_error``."""
        errs = {}
        for v in vehicles:
            sp = self.sp.get(v.sysid)
            p = extrapolated(v.state, now)
            if sp is not None and p is not None:
                target = sp[0] + sp[1] * min(max(now - self.sent_at.get(v.sysid, now), 0.0), self.guid_timeout)
                errs[v.sysid] = math.dist(p.tolist(), target.tolist())
        self.tracking_errors = errs
        self.tracking_error = max(errs.values(), default=0.0)
        return errs

    async def send(self, vehicles: list[VehicleCore], clock: float, factor: float, now: float,
                   setpoints: dict[int, Setpoint], on_error: Callable[[int, str], None]) -> None:
        """One tick's setpoints to ``vehicles`` at plan time ``clock`` (s) and rate ``factor``, all at
        once; each also goes into ``setpoints`` (the safety monitor's) with its look-ahead."""
        pos, vel = self.traj.sample_at(clock)
        vel = vel * factor
        # the heading YAW_LEAD_S of wall time ahead (in plan time at the clock's rate): the firmware's
        # heading lags its target by about that, so it faces each picture's yaw at the picture
        i_yaw = self._index(clock + YAW_LEAD_S * factor)
        ahead = [(tau, self.traj.sample_at(clock + tau * factor)[0]) for tau in self._taus]
        sends = []
        for v in vehicles:
            n = v.cfg.slot
            self.sp[v.sysid] = (pos[n], vel[n])
            self.sent_at[v.sysid] = now
            setpoints[v.sysid] = Setpoint(pos[n], vel[n], [(t, a[n]) for t, a in ahead])
            sends.append(v.send_setpoint(pos[n], vel[n], float(self._yaw[n, i_yaw]), unless=self.stop))
        results = await asyncio.gather(*sends, return_exceptions=True)
        for v, r in zip(vehicles, results):
            if isinstance(r, Exception):
                on_error(v.sysid, str(r) or type(r).__name__)

    def _index(self, t: float) -> int:
        return min(max(int(np.searchsorted(self.traj.t, t)), 0), self.traj.t.size - 1)

    def yaw_at(self, t: float, slot: int) -> float:
        """Compass heading (deg) the UAV in formation slot ``slot`` faces at mission clock ``t``:
        its direction of travel, turned toward its surface for its pictures (planning.headings)."""
        return float(self._yaw[slot, self._index(t)])

    def now_for_abort(self, clock: MissionClock, max_tracking_error: float) -> StreamNow:
        """What the stream says now, for the abort's holds (:class:`gcs.flight.abort_holds.StreamNow`)."""
        return StreamNow(self.started and clock.ticked, clock.clock, clock.clock_at, self.tracking_errors, self.sp,
                         max_tracking_error)

    def figures(self) -> dict[str, float]:
        """Setpoint rate (Hz) and tick lateness p50/p99 (ms) over the stream so far."""
        if len(self.tick_times) < 2:
            return {"setpoint_rate_hz": 0.0, "setpoint_jitter_p50_ms": math.nan, "setpoint_jitter_p99_ms": math.nan}
        span = self.tick_times[-1] - self.tick_times[0]
        lat = np.asarray(self.tick_lateness_ms)
        return {"setpoint_rate_hz": (len(self.tick_times) - 1) / span if span > 0 else 0.0,
                "setpoint_jitter_p50_ms": float(np.percentile(lat, 50)),
                "setpoint_jitter_p99_ms": float(np.percentile(lat, 99))}


def climb_start(traj: Trajectories, alt: float) -> float:
    """First plan time (s, < 0) at which every UAV's planned climb has passed ``alt`` (m up)."""
    z = traj.pos[:, :, 2].min(axis=0)
    pre = (traj.t <= 0) & (z >= alt)
    return float(traj.t[np.argmax(pre)]) if pre.any() else 0.0
