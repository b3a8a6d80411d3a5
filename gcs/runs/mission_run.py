"""One flight, end to end, shared by the headless runner and the TUI.

:class:`FlightSession` opens the logs, the fleet link and the executor together (and closes them
in the right order); :func:`fly` runs preflight → take-off → mission → return and writes
``summary.json``.  A simulated fleet to fly, and faults sent to it on the mission clock, come from
the sim room (:mod:`gcs.sim.fleet`).
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass
from pathlib import Path

from ..rtk.corrections import CorrectionsError, CorrectionsFeed, parse_source
from ..flight.executor import MissionExecutor
from ..exit_codes import EXIT_ABORTED, EXIT_LEFT_ARMED, EXIT_OK, EXIT_PREFLIGHT
from ..link.fleet_file import FleetConfig
from ..link.fleet_link import DRAIN_S, FleetLink
from ..records.mission_log import MissionLog
from ..plan.mission_plan import MissionPlan

log = logging.getLogger("gcs.run")

LEAVE_DRAIN_S = 0.3  # s the link waits for MAVSDK calls under way when the operator leaves at once


class FlightSession:
    """Logs + fleet link + executor for one mission, as one ``async with``.  With a ``log_dir``
    and ``tlog``, every UDP vehicle connection is relayed and logged to ``vehicle-<sysid>.tlog``
    there (:mod:`gcs.link.link_adapter`).  ``link_factory(fleet, mission_frame, on_event)``:
    the fleet link to use instead of MAVSDK's (the in-process fleet's, on simulated time)."""

    def __init__(self, mp: MissionPlan, fleet: FleetConfig, log_dir: Path | None, *, rate_hz: float | None = None,
                 rtk: str | None = None, tlog: bool = True, adapter: bool = True, link_factory=None):
        fleet.check_formation(mp.trajectories.n_uavs)
        self.mp, self.fleet = mp, fleet
        rtk = rtk or fleet.rtk
        self.rtk_source = parse_source(rtk) if rtk else None  # CorrectionsError (bad input) before anything opens
        self.log = MissionLog(log_dir, [v.sysid for v in fleet.vehicles])
        on_event = lambda kind, f: self.log.event(kind, **f)  # noqa: E731
        if link_factory is not None:  # another link to the fleet (the in-process one: gcs.sim.in_process_fleet)
            self.link = link_factory(fleet, mp.mission.frame, on_event)
        else:
            self.link = FleetLink(fleet, mp.mission.frame, on_event=on_event,
                                  tlog_dir=Path(log_dir) if log_dir is not None and tlog else None, adapter=adapter)
        self.executor: MissionExecutor | None = None
        self.rate_hz = rate_hz

    async def __aenter__(self) -> MissionExecutor:
        await self.log.__aenter__()
        prov = self.mp.provenance
        self.log.event("session", mission=self.mp.mission.name, vehicles=[v.model_dump() for v in self.fleet.vehicles],
                       plan_digest=prov.digest if prov is not None else None,
                       plan_source=prov.source if prov is not None else None)
        try:
            await self.link.__aenter__()
            self.executor = MissionExecutor(self.mp, self.link, self.log, rate_hz=self.rate_hz)
            await self.executor.__aenter__()
            if self.rtk_source is not None:
                self._start_corrections(self.executor)
        except BaseException:
            await self.link.close()
            await self.log.close()
            raise
        return self.executor

    def _start_corrections(self, ex: MissionExecutor) -> None:
        """Feed the RTK source to every vehicle for as long as the session lasts."""
        frame = self.mp.mission.frame

        def position() -> tuple[float, float, float]:
            """Where the fleet is (lat, lon, alt AMSL), for the GGA a VRS caster needs."""
            pts = [(s.lat, s.lon, s.abs_alt) for s in self.link.states.values() if s.lat == s.lat]
            if not pts:
                return frame.lat0, frame.lon0, frame.alt0
            return tuple(sum(p[i] for p in pts) / len(pts) for i in range(3))

        async def send(data: bytes) -> None:
            failed = await self.link.send_rtcm(data)
            feed.stats.send_failures += failed

        feed = CorrectionsFeed(self.rtk_source, send, position, event=lambda kind, **f: self.log.event(kind, **f))
        ex.corrections = feed
        ex.monitor.corrections_age = feed.stats.age
        ex._scope.spawn(feed.run(), "rtk-corrections")

    async def __aexit__(self, exc_type, exc, tb) -> None:
        leaving = exc_type is not None and issubclass(exc_type, asyncio.CancelledError)
        try:
            if self.executor is not None:
                await self.log.write_summary(self.executor.summary())
                await self.executor.__aexit__(exc_type, exc, tb)
        finally:
            try:
                # leaving at once: calls under way get a moment, not MAVSDK's whole command timeout
                await self.link.close(drain_s=LEAVE_DRAIN_S if leaving else DRAIN_S)
            finally:
                await self.log.close()


@dataclass
class FlightResult:
    outcome: str
    exit_code: int
    summary: dict


RTK_FIRST_FRAME_S = 15.0  # s a corrections source has to deliver its first valid frame before flight


async def fly(ex: MissionExecutor, *, preflight_wait: float = 30.0) -> FlightResult:
    """Preflight, take off, fly, return; the result says how it ended.  A corrections source that
    gives nothing usable before flight raises :class:`CorrectionsError` (bad input, one line)."""
    if ex.corrections is not None:
        why = await ex.corrections.wait_first(RTK_FIRST_FRAME_S)
        if why is not None:
            ex.log.event("rtk_refused", reason=why)
            raise CorrectionsError(why)
    report = await ex.preflight(wait_s=preflight_wait)
    if not report.ok:
        return FlightResult("refused", EXIT_PREFLIGHT, ex.summary())
    await ex.takeoff()
    if ex.phase == "airborne":
        await ex.start()
    await ex.done.wait()
    summary = ex.summary()
    outcome = summary["outcome"] or "aborted"
    return FlightResult(outcome, exit_code_of(summary), summary)


def exit_code_of(summary: dict) -> int:
    """A flown run's exit code: any vehicle left armed wins (:data:`EXIT_LEFT_ARMED`, whatever the
    outcome), then an abort or crash, then 0 for a completed mission."""
    if summary.get("left_armed"):
        return EXIT_LEFT_ARMED
    return EXIT_OK if summary.get("outcome") == "completed" else EXIT_ABORTED

