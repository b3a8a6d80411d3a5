"""What every fleet link gives the rest of the GCS, whatever carries its MAVLink: the vehicles'
states, events, commands that return one :class:`CommandResult` per vehicle, and the waits.

Two links build on it: :class:`gcs.link.fleet_link.FleetLink` (MAVSDK over UDP, the flights of
the field) and :class:`gcs.link.pymavlink_link.PymavlinkFleetLink` (pymavlink frames to simulated
vehicles in the same process, on simulated time: issue 30).  The executor, the safety monitor,
preflight and the return use only what is here and on the vehicle links
(:class:`gcs.link.vehicle_core.VehicleCore`).

Times are the running asyncio loop's (``time.monotonic()`` s on a standard loop, simulated
seconds on a simulated one: :mod:`gcs.flight.flight_time`).  No MAVSDK import here.
"""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING, Any, Awaitable, Callable

from planning.frames import LocalFrame

from ..tasks import loop_now, with_timeout
from .fleet_file import FleetConfig
from .telemetry_streams import WARNING_OR_WORSE, TelemetryRates
from .vehicle_state import CommandResult, VehicleState

if TYPE_CHECKING:
    from .vehicle_core import VehicleCore

log = logging.getLogger("gcs.link")


class FleetCore:
    """The vehicles of a fleet file, their states and the commands to them (the part of a fleet
    link that does not depend on how MAVLink travels)."""

    def __init__(self, config: FleetConfig, mission_frame: LocalFrame, *, rates: TelemetryRates = TelemetryRates(),
                 on_event: Callable[[str, dict], None] | None = None):
        self.config = config
        self.mission_frame = mission_frame
        self.rates = rates
        self.on_event = on_event
        self.states: dict[int, VehicleState] = {v.sysid: VehicleState(v.sysid, v.name, v.slot, v.label)
                                                for v in config.vehicles}
        self.vehicles: dict[int, "VehicleCore"] = {}
        self.updated = asyncio.Event()  # set on every position / mode sample (the safety monitor waits on it)
        self.statustext_listeners: list[Callable[[VehicleState, str, str], None]] = []
        self.last_update = 0.0
        self.relay = None  # the link adapter (gcs.link.link_adapter), where the link has one
        self.tlogs: dict[str, dict] = {}  # vehicle name -> path and packet counts, once closed
        self.blocked_calls: list[str] = []  # calls still blocked when the link closed

    # -- events ------------------------------------------------------------------------------
    def event(self, kind: str, **fields) -> None:
        if self.on_event is not None:
            self.on_event(kind, fields)

    def statustext(self, state: VehicleState, severity: str, text: str) -> None:
        """A vehicle's STATUSTEXT: logged as an event with its severity, then to every listener."""
        self.event("statustext", sysid=state.sysid, severity=severity, text=text)
        log.log(logging.WARNING if severity in WARNING_OR_WORSE else logging.INFO, "%s: %s", state.label, text)
        for cb in list(self.statustext_listeners):
            cb(state, severity, text)

    def notify(self, sysid: int, now: float) -> None:
        """A position or mode sample came: the safety monitor looks now."""
        self.last_update = now
        self.updated.set()

    def by_slot(self) -> list[VehicleState]:
        return sorted(self.states.values(), key=lambda s: s.slot)

    def link_health(self) -> dict[str, dict]:
        """Per vehicle name: packets each way, packets lost, unparsable frames, the MAVLink version
        heard ({} for a link that keeps no such account)."""
        return self.relay.health() if self.relay is not None else {}

    def error_text(self, exc: BaseException) -> str:
        """A failed call's error in words (the MAVSDK link strips MAVSDK's origin text)."""
        return str(exc) or type(exc).__name__

    # -- waits -------------------------------------------------------------------------------
    async def wait_discovered(self, timeout: float) -> list[int]:
        """Wait for every configured vehicle; returns the sysids still missing."""
        deadline = loop_now() + timeout
        while loop_now() < deadline and len(self.vehicles) < len(self.states):
            await asyncio.sleep(0.1)
        return sorted(set(self.states) - set(self.vehicles))

    async def wait_telemetry(self, timeout: float) -> list[int]:
        """Wait until every discovered vehicle streams positions; returns the sysids that do not."""
        deadline = loop_now() + timeout
        while loop_now() < deadline:
            now = loop_now()
            if not [s for s, st in self.states.items() if st.link_age(now) > 1.0]:
                return []
            await asyncio.sleep(0.1)
        now = loop_now()
        return [s for s, st in self.states.items() if st.link_age(now) > 1.0]

    # -- commands ----------------------------------------------------------------------------
    async def command(self, sysid: int, name: str, fn: Callable[[Any], Awaitable[Any]],
                      timeout: float = 5.0) -> CommandResult:
        """Run ``fn(vehicle)`` with a timeout; never raises (the result says what happened)."""
        st = self.states[sysid]
        t0 = loop_now()
        vl = self.vehicles.get(sysid)
        if vl is None:
            res = CommandResult(sysid, st.name, name, False, "vehicle not connected", vehicle=st.label)
        else:
            try:
                value = await with_timeout(fn(vl), timeout)
                res = CommandResult(sysid, st.name, name, True, value=value, vehicle=st.label)
            except asyncio.TimeoutError:
                res = CommandResult(sysid, st.name, name, False, f"no answer within {timeout:.1f} s", vehicle=st.label)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a refused or failed command: reported per vehicle
                res = CommandResult(sysid, st.name, name, False, self.error_text(exc), vehicle=st.label)
        res.elapsed_s = loop_now() - t0
        self.event("command", sysid=sysid, command=name, ok=res.ok, error=res.error,
                   elapsed_ms=round(res.elapsed_s * 1000, 1))
        return res

    async def for_all(self, name: str, fn: Callable[[Any], Awaitable[Any]], *, sysids=None,
                      timeout: float = 5.0) -> dict[int, CommandResult]:
        """The same command to several vehicles at once: one result each, none waits for another."""
        ids = list(self.states) if sysids is None else list(sysids)
        results = await asyncio.gather(*(self.command(s, name, fn, timeout) for s in ids))
        return dict(zip(ids, results))

    async def hold(self, sysid: int) -> CommandResult:
        """Stop a vehicle where it is in a mode of its own (ArduCopter's LOITER, as MAVSDK's hold
        sets it), as the return guard stops a vehicle in RTL or LAND that closes on another."""
        return await self.command(sysid, "hold", lambda v: v.action.hold(), 3.0)
