"""Ten times a second, through the whole flight: each vehicle's telemetry row into the mission log
(``telemetry_<sysid>.csv``: ENU m and m/s in the mission frame, its last setpoint, tracking error,
mode, fix, accuracies, RTK and link age), the GNSS fix types and worst h_acc seen while armed,
and every touchdown judged (:mod:`gcs.flight.touchdown`); a crash in flight aborts the mission."""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Awaitable, Callable

import numpy as np

from . import flight_time
from .endings import Endings
from .setpoint_stream import SetpointStream

if TYPE_CHECKING:
    from ..link.fleet_core import FleetCore
    from ..records.mission_log import MissionLog
    from ..rtk.corrections import CorrectionsFeed

PERIOD_S = 0.1  # s between rows


class TelemetryRecorder:
    """The telemetry rows, the fixes seen, and the touchdown watch.

    ``in_flight()`` says whether a crash now must abort (the mission is flying and no abort is under
    way); ``abort(reason, sysids, rule)`` is the executor's."""

    def __init__(self, link: "FleetCore", log: "MissionLog", endings: Endings, stream: SetpointStream, *,
                 mission_time: Callable[[], float | None], corrections: Callable[[], "CorrectionsFeed | None"],
                 in_flight: Callable[[], bool], abort: Callable[[str, list[int], str], Awaitable[None]]):
        self.link, self.log, self.endings, self.stream = link, log, endings, stream
        self._mission_time, self._corrections, self._in_flight, self._abort = mission_time, corrections, in_flight, abort
        self.fixes_seen: dict[int, set[int]] = {}  # sysid -> GPS_RAW_INT fix types seen while armed
        self.worst_h_acc: dict[int, float] = {}   # sysid -> worst horizontal accuracy (m) seen while armed
        self._side_tasks: set[asyncio.Task] = set()

    def _watch_touchdown(self, st, now: float, mt: float | None) -> None:
        """Judge a touchdown (landing or crash); a crash in flight aborts the mission."""
        td = self.endings.touchdown(st, now, mt)
        if td is None:
            return
        self.log.event("crash" if td.crashed else "touchdown", **td.to_dict())
        if td.crashed and self._in_flight():
            task = asyncio.get_running_loop().create_task(
                self._abort(f"{st.label}: {td.describe()}", [st.sysid], "crash"), name="crash-abort")
            self._side_tasks.add(task)
            task.add_done_callback(self._side_tasks.discard)

    def record(self, now: float) -> None:
        """One pass: every vehicle's touchdown watch, fixes and telemetry row at ``now`` (monotonic s)."""
        mt = self._mission_time()
        corrections = self._corrections()
        for st in self.link.states.values():
            self._watch_touchdown(st, now, mt)
            if st.fix_type >= 0 and st.armed:
                self.fixes_seen.setdefault(st.sysid, set()).add(st.fix_type)
                if math.isfinite(st.h_acc):
                    self.worst_h_acc[st.sysid] = max(self.worst_h_acc.get(st.sysid, 0.0), st.h_acc)
            p = st.enu if st.enu is not None else np.full(3, np.nan)
            v = st.vel_enu if st.vel_enu is not None else np.full(3, np.nan)
            sp = self.stream.sp.get(st.sysid, (np.full(3, np.nan), None))[0]
            self.log.telemetry(st.sysid, {
                "t": round(flight_time.epoch(), 3), "mission_t": "" if mt is None else f"{mt:.3f}",
                "east": p[0], "north": p[1], "up": p[2], "v_east": v[0], "v_north": v[1], "v_up": v[2],
                "sp_east": sp[0], "sp_north": sp[1], "sp_up": sp[2],
                "tracking_error": self.stream.tracking_errors.get(st.sysid, math.nan), "mode": st.mode,
                "armed": st.armed, "landed": st.landed, "battery_pct": st.battery_pct, "gps_fix": st.gps_fix,
                "satellites": st.satellites, "fix_type": st.fix_type, "h_acc": st.h_acc, "v_acc": st.v_acc,
                "ekf_pos_var": st.ekf_pos_var,
                "rtk_age": ("" if corrections is None else round(min(corrections.stats.age(now), 1e6), 2)),
                "link_age": min(st.link_age(now), 1e6)})

    async def run(self) -> None:
        while True:
            self.record(flight_time.now())
            await asyncio.sleep(PERIOD_S)
