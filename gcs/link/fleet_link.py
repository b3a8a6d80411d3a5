"""The fleet link: one MAVSDK 4.x ``Mavsdk`` (ground station) serving every vehicle of a fleet file.

The link room (``gcs/link/``) is the only part of the GCS that imports :mod:`mavsdk`: this
module, :mod:`gcs.link.vehicle_link` (one vehicle) and :mod:`gcs.link.mavsdk_runtime` (its log,
instances left alive).  The fleet link gives the rest of the GCS

* a :class:`VehicleState` per vehicle, kept current by one long-lived task per telemetry stream
  (:mod:`gcs.link.telemetry_streams`, all under one task scope), with the time each sample
  arrived, so link loss is judged from the age of the last sample and not from MAVSDK's late
  disconnect event or from setpoint calls that keep "succeeding";
* every UDP vehicle behind a link adapter (:mod:`gcs.link.link_adapter`: its own system id and
  MAVLink version on the wire, signing, a tlog);
* commands that return one :class:`CommandResult` per vehicle, so one vehicle's failure or
  timeout never blocks the others;
* the vehicles' on-board logs and RTCM corrections to all of them;
* a close that never hangs, whatever MAVSDK call is blocked.

Positions are reported in the mission's ENU frame (metres; heights above each vehicle's home);
setpoints are given in the mission's ENU frame and converted to each vehicle's LOCAL_NED frame
about its own EKF origin (:mod:`gcs.link.frames`).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import logging
import threading
import time
from pathlib import Path
from typing import Callable

from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.exceptions import MavsdkConnectionError
from mavsdk.asyncio.plugins.log_files import LogFilesAsync
from mavsdk.plugins.rtk import RtcmData

from planning.frames import LocalFrame

from ..tasks import TaskScope, with_timeout
from .call_pool import CallPool
from .fleet_file import ConnectionOpenError, FleetConfig, FleetVehicle
from .link_adapter import LinkAdapter
from .mavsdk_runtime import LEFT_ALIVE, mavsdk_error, mavsdk_log_vehicle, route_mavsdk_log, url_port
from .fleet_core import FleetCore
from .telemetry_streams import TelemetryRates, consume, keep_rates, stream_specs
from .vehicle_link import VehicleLink

log = logging.getLogger("gcs.link")

DRAIN_S = 3.0      # s a closing link waits for MAVSDK calls under way (its command timeout x retries)
DESTROY_S = 3.0    # s a closing link waits for Mavsdk.destroy()
CALL_S = 3.0       # s any MAVSDK call of the link's own may take
RTCM_SEND_S = 1.0  # s one send_rtcm_data may take (it only queues GPS_RTCM_DATA; a late frame is stale anyway)

__all__ = ["FleetLink", "VehicleLink", "TelemetryRates"]


class FleetLink(FleetCore):
    """All vehicles of a fleet file behind one ``Mavsdk``.  Use as ``async with FleetLink(...)``."""

    def __init__(self, config: FleetConfig, mission_frame: LocalFrame, *, rates: TelemetryRates = TelemetryRates(),
                 on_event: Callable[[str, dict], None] | None = None, tlog_dir: Path | None = None,
                 adapter: bool = True):
        """``adapter`` False (the benchmark's baseline only): MAVSDK on the vehicles' URLs itself,
        for a fleet that needs nothing adapted (own system ids, MAVLink 2, unsigned, no tlog)."""
        if not adapter and (config.shares_sysids or tlog_dir is not None or any(
                v.mavlink_version == "1" or v.signing_key is not None for v in config.vehicles)):
            raise ValueError("only a fleet of distinct system ids on MAVLink 2, unsigned and without tlogs can be "
                             "flown without the link adapter")
        memory = [v for v in config.vehicles if v.url.startswith("memory://")]
        if memory:
            raise ConnectionOpenError(f"{memory[0].label}: {memory[0].url} is a vehicle in the GCS's own process "
                                      "(run --sim --fast); MAVSDK cannot reach it")
        super().__init__(config, mission_frame, rates=rates, on_event=on_event)
        self.adapter = adapter
        self.tlog_dir = tlog_dir  # a .tlog per UDP vehicle connection goes here (gcs.link.link_adapter)
        self.relay: LinkAdapter | None = None
        self.vehicles: dict[int, VehicleLink] = {}
        self._ignored: set[int] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._mavsdk: Mavsdk | None = None
        self._scope = TaskScope("fleet-link")
        self._pool: CallPool | None = None

    def error_text(self, exc: BaseException) -> str:
        return mavsdk_error(exc)

    # -- lifecycle ---------------------------------------------------------------------------
    async def __aenter__(self) -> "FleetLink":
        route_mavsdk_log()
        loop = self._loop = asyncio.get_running_loop()
        # MAVSDK's asyncio calls run in the default executor.  A vehicle that stops answering
        # holds a thread for the command timeout, or for ever if its answer never comes: the
        # pool has room for every vehicle, and its daemon threads never hold up the exit.
        self._pool = CallPool(max_workers=16 + 8 * len(self.states), name="mavsdk")
        loop.set_default_executor(self._pool)
        self._mavsdk = Mavsdk(Configuration.create_manual(self.config.gcs_sysid, 190, True))
        urls = self._relayed_urls() if self.adapter else {}
        for v in self.config.vehicles:
            url = urls.get(v.sysid, v.url)
            mavsdk_log_vehicle(url_port(url), v.sysid, v.label)
            try:
                await with_timeout(self._mavsdk.add_any_connection(url), CALL_S)
            except MavsdkConnectionError as exc:
                self.event("connection_failed", sysid=v.sysid, url=v.url, error=str(exc))
                await self.close()
                why = " (another program holds that port)" if "BIND" in str(exc) else ""
                raise ConnectionOpenError(f"{v.label}: cannot open {v.url}: {exc}{why}") from None
            self.event("connection_added", sysid=v.sysid, url=v.url, **({"relayed_as": url} if url != v.url else {}))
        if self.relay is not None:
            self.relay.start()
        await self._scope.__aenter__()
        self._scope.spawn(self._discover(), "discover")
        return self

    def _relayed_urls(self) -> dict[int, str]:
        """A link adapter (:mod:`gcs.link.link_adapter`) for every UDP vehicle connection, with a tlog
        when ``tlog_dir`` is set; the URL MAVSDK uses for each.  A port that cannot be bound is a
        ConnectionOpenError, as MAVSDK's."""
        self.relay = LinkAdapter(self.tlog_dir, self._adapter_event)
        urls = {}
        for v in self.config.vehicles:
            try:
                local = self.relay.add(v.name, v.sysid, v.url, wire_sysid=v.wire_sysid, mavlink=v.mavlink_version,
                                        interface=v.interface, key=v.signing_key, gcs_sysid=self.config.gcs_sysid)
            except OSError as exc:
                self._close_relay()
                raise ConnectionOpenError(f"{v.label}: cannot open {v.url}: {exc.strerror} "
                                          "(another program holds that port)") from None
            if local is None:
                self.event("tlog_unavailable", sysid=v.sysid, url=v.url, reason="only UDP connections are relayed")
            else:
                urls[v.sysid] = local
        return urls

    def _adapter_event(self, kind: str, fields: dict) -> None:
        """An adapter's decision (from its thread): into the event log on the loop's thread."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(lambda: self.event(kind, **fields))

    def _close_relay(self) -> None:
        if self.relay is not None:
            relay, self.relay = self.relay, None
            self.tlogs = relay.stop()
            self.event("tlogs", files=self.tlogs)

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def close(self, drain_s: float = DRAIN_S) -> None:
        """Stop every task, let MAVSDK calls still under way finish (at most ``drain_s`` s),
        then destroy MAVSDK.  Never hangs: a call still blocked after that is named in the log and
        ``blocked_calls``, and MAVSDK is then left alive (destroying it under a running call is
        what leaves such a thread blocked for ever) for the process to end it at exit."""
        self.vehicles = {}  # commands from now on say "not connected", not a MAVSDK internal error
        try:
            await self._scope.close()
        finally:
            mavsdk, self._mavsdk = self._mavsdk, None
            if mavsdk is not None:
                t0 = time.monotonic()
                left = await self._drain(drain_s)
                drained = time.monotonic()
                if left:
                    self.blocked_calls = [str(c) for c in left]
                    log.warning("MAVSDK calls still blocked %.1f s after the link closed (left behind, "
                              "the process will not wait for them): %s", drain_s, "; ".join(self.blocked_calls))
                    self.event("blocked_calls", calls=self.blocked_calls)
                    LEFT_ALIVE.append((mavsdk, self._pool))
                else:
                    await self._destroy(mavsdk)
                # how long the close waited, and on what (a test of "leaves at once" reads it)
                self.event("link_closed", drain_s=round(drained - t0, 3), drain_limit_s=drain_s,
                           destroy_s=round(time.monotonic() - drained, 3), blocked_calls=len(left))
            self._close_relay()

    async def _drain(self, timeout: float) -> list:
        """Wait (polling, no thread of the pool) up to ``timeout`` s for the pool's calls to end."""
        if self._pool is None:
            return []
        deadline = time.monotonic() + timeout
        while (left := self._pool.running()) and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        return left

    async def _destroy(self, mavsdk: Mavsdk) -> None:
        """``Mavsdk.destroy()`` on a daemon thread, waited for at most DESTROY_S seconds."""
        done = threading.Event()

        def destroy() -> None:
            try:
                mavsdk.destroy()
            finally:
                done.set()

        threading.Thread(target=destroy, name="mavsdk-destroy", daemon=True).start()
        deadline = time.monotonic() + DESTROY_S
        while not done.is_set() and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        if not done.is_set():
            log.error("MAVSDK did not finish destroying within %.0f s; left to the process exit", DESTROY_S)

    async def _discover(self) -> None:
        by_sysid = {v.sysid: v for v in self.config.vehicles}
        while True:
            assert self._mavsdk is not None
            for system in await with_timeout(self._mavsdk.get_systems(), CALL_S):
                sid = await with_timeout(system.get_system_id(), CALL_S)
                if sid in self.vehicles:
                    continue
                if sid not in by_sysid:
                    if sid not in self._ignored:
                        self._ignored.add(sid)
                        log.warning("ignoring system %d: not in the fleet file", sid)
                        self.event("unknown_system", sysid=sid)
                    continue
                self._attach(by_sysid[sid], system)
            await asyncio.sleep(0.25 if len(self.vehicles) < len(by_sysid) else 2.0)

    def _attach(self, cfg: FleetVehicle, system) -> None:
        vl = VehicleLink(self, cfg, system)
        self.vehicles[cfg.sysid] = vl
        self.states[cfg.sysid].discovered = True
        for name, sub, apply in stream_specs(vl):
            self._scope.spawn(consume(vl.state.label, name, sub, apply), f"{cfg.sysid}-{name}")
        self._scope.spawn(keep_rates(vl, self.rates), f"{cfg.sysid}-rates")
        self.event("discovered", sysid=cfg.sysid, name=cfg.name)

    # -- on-board logs (MAVSDK's log-files plugin: LOG_REQUEST_LIST / LOG_REQUEST_DATA) --------
    def _log_files(self, sysid: int) -> LogFilesAsync:
        vl = self.vehicles[sysid]
        if vl.log_files is None:  # created when its logs are first asked for
            vl.log_files = LogFilesAsync(vl.system)
        return vl.log_files

    async def log_entries(self, sysid: int, timeout: float = 20.0) -> list:
        """The vehicle's on-board logs (MAVSDK ``Entry``: id, date, size_bytes), oldest first."""
        entries = await with_timeout(self._log_files(sysid).get_entries(), timeout)
        return sorted(entries, key=lambda e: e.id)

    async def download_log(self, sysid: int, entry, path: Path, on_progress=None, stall_s: float = 15.0) -> None:
        """Download one on-board log to ``path``; ``on_progress(fraction)`` as it comes.  A download
        that makes no progress for ``stall_s`` s is cancelled (TimeoutError): the caller retries."""
        plugin = self._log_files(sysid)
        stream = plugin.download_log_file(entry, str(path)).__aiter__()
        try:
            while True:
                try:
                    result, data = await asyncio.wait_for(stream.__anext__(), stall_s)
                except StopAsyncIteration:
                    return
                if on_progress is not None:
                    on_progress(float(data.progress))
        except asyncio.TimeoutError:
            with contextlib.suppress(Exception):
                await with_timeout(plugin.cancel_download_log_file(), CALL_S)
            raise
        finally:
            with contextlib.suppress(Exception):
                await stream.aclose()

    async def send_rtcm(self, data: bytes) -> int:
        """RTCM 3 frames (at most 720 bytes) to every vehicle through MAVSDK's RTK plugin
        (GPS_RTCM_DATA, fragmented by MAVSDK).  GPS_RTCM_DATA names no target: MAVSDK sends it on
        every connection of the one ``Mavsdk``, so one call through one vehicle's plugin reaches
        all of them (measured: through each vehicle's plugin in turn, every vehicle got every
        frame three times, tripling the radio load).  The vehicle used is the freshest heard; if
        its call fails the next is tried.  Returns 0 when sent, 1 when no vehicle could send it."""
        b64 = base64.b64encode(data).decode()
        now = time.monotonic()
        order = sorted(self.vehicles.values(), key=lambda v: v.state.link_age(now))
        for vl in order:
            try:
                await with_timeout(vl.rtk.send_rtcm_data(RtcmData(b64)), RTCM_SEND_S)
                return 0
            except (asyncio.TimeoutError, Exception) as exc:  # noqa: BLE001 - the next vehicle's plugin is tried
                log.debug("%s: send_rtcm_data failed: %s", vl.state.label, exc)
        return 1
