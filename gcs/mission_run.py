"""One flight, end to end, shared by the headless runner and the TUI.

:func:`simulated_fleet` starts simulated vehicles at the plan's start slots and yields the fleet
config that describes them; :class:`FlightSession` opens the logs, the fleet link and the executor
together (and closes them in the right order); :func:`fly` runs preflight → take-off → mission →
return and writes ``summary.json``.  Faults for simulated vehicles are sent to their control
sockets when the mission clock starts, with T counted on it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import AsyncIterator

from sitl.faults import BASE, Fault
from sitl.fleet import SimFleet, send_control
from sitl.wind import CALM, WindSpec

from .corrections import CorrectionsError, CorrectionsFeed, parse_source
from .executor import MissionExecutor
from .exit_codes import EXIT_ABORTED, EXIT_LEFT_ARMED, EXIT_OK, EXIT_PREFLIGHT
from .fleet_file import FleetConfig, parse_fleet
from .fleet_link import DRAIN_S, FleetLink
from .mission_log import MissionLog
from .mission_plan import MissionPlan

log = logging.getLogger("gcs.run")

LEAVE_DRAIN_S = 0.3  # s the link waits for MAVSDK calls under way when the operator leaves at once


@contextlib.asynccontextmanager
async def simulated_fleet(mp: MissionPlan, *, ready_delay: float = 1.5, firmware: str = "4x", seed: int = 0,
                          truth_dir: Path | None = None, params: list[str] | None = None,
                          wind: WindSpec = CALM, ready_timeout: float = 60.0, gnss: str = "ideal",
                          battery_pct: float = 100.0, rtk_base: bool = False, faults: list[Fault] | None = None,
                          refuse_params: list[str] | None = None,
                          images_dir: Path | None = None) -> AsyncIterator[tuple[FleetConfig, SimFleet]]:
    """Simulated vehicles (one process each) at the plan's start slots, in the day's ``wind``, with
    batteries at ``battery_pct`` and receivers of class ``gnss``, and (``rtk_base``) a simulated RTK base at the site's origin whose caster URL the fleet
    config carries as ``rtk``; stopped on exit, whatever happens.  ``faults`` here are only the
    base's own launch-time ones (mission-clock faults go through :func:`schedule_faults`).
    ``refuse_params``: ``SYSID:NAME`` parameter writes a vehicle denies.  ``images_dir``: each
    vehicle's camera writes its pictures to ``camera-N/`` there (what the scene ``scene.json``
    there looks like from its true pose; none without it: rendering costs a core a twentieth of a
    second a picture)."""
    from .fleet_launch import build_specs, scene_of, start_slot_homes

    homes = start_slot_homes(mp.mission, mp=mp)
    if truth_dir is not None:
        truth_dir = truth_dir.resolve()  # the vehicles run in the project's folder, not the caller's
        truth_dir.mkdir(parents=True, exist_ok=True)
    if images_dir is not None:
        images_dir = images_dir.resolve()
        images_dir.mkdir(parents=True, exist_ok=True)
    specs = build_specs(homes, truth_dir=truth_dir, images_dir=images_dir)
    scene = scene_of(mp.mission).write(images_dir / "scene.json") if images_dir is not None else None
    f = mp.mission.frame
    fleet = SimFleet(specs, firmware=firmware, ready_delay=ready_delay, seed=seed, params=params, wind=wind, scene=scene,
                     gnss=gnss, battery_pct=battery_pct, rtk_base_at=(f.lat0, f.lon0, f.alt0) if rtk_base else None, faults=faults,
                     refuse_params=refuse_params)
    fleet.start()
    try:
        missing = await asyncio.to_thread(fleet.wait_ready, ready_timeout)
        if missing:
            tail = "; ".join(f"[{s or 'rtk base'}] {' | '.join(fleet.output[s][-3:])}" for s in missing)
            raise RuntimeError(f"simulated vehicles {missing} did not start: {tail}")
        yield parse_fleet(fleet.fleet_dict(), "simulated fleet"), fleet
    finally:
        # vehicles still in the air (leaving at once, quitting the UI in flight) fly on and come
        # down on their own failsafe, as real ones would; only those on the ground stop with us
        await asyncio.to_thread(fleet.release)
        await asyncio.to_thread(fleet.stop)


class FlightSession:
    """Logs + fleet link + executor for one mission, as one ``async with``.  With a ``log_dir``
    and ``tlog``, every UDP vehicle connection is relayed and logged to ``vehicle-<sysid>.tlog``
    there (:mod:`gcs.link_adapter`)."""

    def __init__(self, mp: MissionPlan, fleet: FleetConfig, log_dir: Path | None, *, rate_hz: float | None = None,
                 rtk: str | None = None, tlog: bool = True, adapter: bool = True):
        fleet.check_formation(mp.trajectories.n_uavs)
        self.mp, self.fleet = mp, fleet
        rtk = rtk or fleet.rtk
        self.rtk_source = parse_source(rtk) if rtk else None  # CorrectionsError (bad input) before anything opens
        self.log = MissionLog(log_dir, [v.sysid for v in fleet.vehicles])
        self.link = FleetLink(fleet, mp.mission.frame, on_event=lambda kind, f: self.log.event(kind, **f),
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


def schedule_faults(ex: MissionExecutor, fleet: FleetConfig, faults: list[Fault]) -> None:
    """Send each fault to its vehicle's control socket when the mission clock starts (T on that clock)."""
    if not faults:
        return
    addr = {v.sysid: v.control for v in fleet.vehicles}
    addr[BASE] = fleet.rtk_control
    for f in faults:
        if not addr.get(f.sysid):
            raise ValueError(f"fault {f.to_spec()}: " + ("no simulated RTK base (--rtk-base)" if f.sysid == BASE else
                                                        f"vehicle {f.sysid} has no control socket (simulated vehicles only)"))

    tasks: list[asyncio.Task] = []  # kept referenced until done

    def on_start() -> None:
        async def send_all():
            for f in faults:
                try:
                    reply = await asyncio.to_thread(send_control, addr[f.sysid], f"inject {f.to_spec()}")
                except OSError as exc:
                    reply = f"error: {exc}"
                ex.log.event("fault_injected", spec=f.to_spec(), reply=reply)
        tasks.append(asyncio.get_running_loop().create_task(send_all(), name="faults"))

    ex.mission_start_listeners.append(on_start)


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

