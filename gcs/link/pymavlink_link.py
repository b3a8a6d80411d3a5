"""The fleet link without MAVSDK (issue 30): pymavlink frames to and from vehicles that a
``transmit`` function reaches -- the simulated vehicles stepped in the GCS's own process on
simulated time (:mod:`gcs.sim.in_process_fleet`), whose frames come back through
:meth:`PymavlinkFleetLink.receive`.

It gives the executor, the safety monitor, preflight and the return what
:class:`gcs.link.fleet_link.FleetLink` gives them (:class:`gcs.link.fleet_core.FleetCore`,
:class:`gcs.link.vehicle_core.VehicleCore`), and puts on the wire what MAVSDK puts there for
ArduCopter, as the MAVSDK link's tlogs show it:

* a HEARTBEAT a second (MAV_TYPE_GCS); a vehicle is discovered by its autopilot's HEARTBEAT;
* the message intervals MAVSDK's rate calls ask for (MAV_CMD_SET_MESSAGE_INTERVAL), asked again
  when a connected vehicle falls silent (:func:`gcs.link.telemetry_streams.keep_rates`, shared);
* commands as COMMAND_LONG, each awaiting its COMMAND_ACK (three tries, as MAVSDK's command
  sender); modes by MAV_CMD_DO_SET_MODE: take-off is GUIDED then MAV_CMD_NAV_TAKEOFF to the
  take-off altitude, hold is LOITER, the return RTL, the landing MAV_CMD_NAV_LAND;
* setpoints as SET_POSITION_TARGET_LOCAL_NED, the last one repeated at 20 Hz from the GUIDED
  start until the vehicle leaves GUIDED (MAVSDK's offboard);
* parameters by PARAM_REQUEST_READ and PARAM_SET, answered by PARAM_VALUE (a write counts once
  the vehicle echoes the value written; a denied write is echoed with the old value and times out,
  as in MAVSDK);
* the fence by the mission protocol (mission type FENCE: MISSION_COUNT, MISSION_REQUEST_INT,
  MISSION_ITEM_INT, MISSION_ACK) or FENCE_POINT (:mod:`gcs.link.fence_point`, shared);
* RTCM as GPS_RTCM_DATA fragments (180 bytes each, four at most), to every vehicle.

The vehicle's messages become :class:`gcs.link.vehicle_state.VehicleState` through the same
functions the MAVSDK link uses (:mod:`gcs.link.telemetry_decode`, ``apply_*`` of
:mod:`gcs.link.telemetry_streams`), stamped with the loop's time.  What it does not do: TIMESYNC,
message signing, the link adapter and its tlogs, on-board log download (the MAVSDK link's own).

Times are the running loop's (simulated seconds on a simulated loop); positions as the MAVSDK
link's (mission ENU metres in, each vehicle's LOCAL_NED out).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from planning.frames import LocalFrame
from wire.ardupilot import MODE_NUMBERS

from ..tasks import TaskScope, loop_now
from . import telemetry_decode as decode
from .autopilot import Autopilot
from .fleet_core import FleetCore
from .fleet_file import FleetConfig, FleetVehicle
from .telemetry_streams import (TelemetryRates, apply_autopilot, apply_gimbal_pitch, apply_gps, apply_heartbeat,
                                apply_position, keep_rates)
from .vehicle_core import VehicleCore

log = logging.getLogger("gcs.link")

GCS_COMPONENT = 190        # MAV_COMP_ID_MISSIONPLANNER, as the MAVSDK link's configuration
AUTOPILOT = 1              # the vehicle's autopilot component
COMMAND_TRY_S = 0.5        # s a command waits for its COMMAND_ACK before it is sent again (MAVSDK's)
COMMAND_TRIES = 3
PARAM_TRY_S = 0.5          # s a parameter read or write waits for PARAM_VALUE before it is sent again
PARAM_S = 2.9              # s a parameter read or write may take in all (inside the core's CALL_S)
MISSION_TRY_S = 0.5        # s a mission-protocol step waits for its answer before it is sent again
MISSION_TRIES = 5
CONNECTED_S = 3.0          # s without the autopilot's HEARTBEAT after which the vehicle is not connected
RTCM_FRAGMENT = 180        # bytes of one GPS_RTCM_DATA
OFFBOARD_REPEAT_S = 0.05   # s between MAVSDK offboard's repeats of the last setpoint (20 Hz)
LANDED_NAMES = {0: "UNKNOWN", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKING_OFF", 4: "LANDING"}
SEVERITIES = ("emergency", "alert", "critical", "error", "warning", "notice", "info", "debug")
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
VERTEX = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
# MAVSDK's rate calls, as the message each asks an interval for (the MAVSDK link's tlogs)
RATE_MESSAGES = {"set_rate_position": ("GLOBAL_POSITION_INT",), "set_rate_position_velocity_ned": ("LOCAL_POSITION_NED",),
                 "set_rate_attitude_euler": ("ATTITUDE",), "set_rate_battery": ("BATTERY_STATUS",),
                 "set_rate_gps_info": ("GPS_RAW_INT",), "set_rate_landed_state": ("EXTENDED_SYS_STATE",),
                 "set_rate_health": ("SYS_STATUS",), "set_rate_home": ("HOME_POSITION",)}


class CommandRefused(RuntimeError):
    """A command the vehicle answered with other than MAV_RESULT_ACCEPTED, or did not answer."""


def _result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else f"RESULT_{result}"


class _Rates:
    """The rate calls :func:`gcs.link.telemetry_streams.request_rates` makes (MAVSDK's telemetry
    plugin's names), each one MAV_CMD_SET_MESSAGE_INTERVAL awaiting its answer."""

    def __init__(self, v: "PymavlinkVehicleLink"):
        for call, names in RATE_MESSAGES.items():
            async def ask(hz: float, names=names) -> None:
                for name in names:
                    await v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                    getattr(mavlink, f"MAVLINK_MSG_ID_{name}"), 1e6 / hz if hz > 0 else -1.0)
            ask.__name__ = call
            setattr(self, call, ask)


class _System:
    """Whether the vehicle is connected, as MAVSDK's ``System.is_connected``: its autopilot's
    HEARTBEAT heard within :data:`CONNECTED_S`."""

    def __init__(self, v: "PymavlinkVehicleLink"):
        self.v = v

    async def is_connected(self) -> bool:
        return loop_now() - self.v.last_heartbeat <= CONNECTED_S


class _Action:
    """What MAVSDK's action plugin sends ArduCopter, one call each."""

    def __init__(self, v: "PymavlinkVehicleLink"):
        self.v = v
        self.takeoff_altitude = 2.5  # m, MAVSDK's default

    async def arm(self) -> None:
        await self.v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def disarm(self) -> None:
        await self.v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    async def set_takeoff_altitude(self, alt_m: float) -> None:
        self.takeoff_altitude = float(alt_m)  # kept here and sent with the take-off, as MAVSDK does for ArduPilot

    async def takeoff(self) -> None:
        await self.v.set_mode("GUIDED")
        await self.v.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, self.takeoff_altitude)

    async def return_to_launch(self) -> None:
        await self.v.set_mode("RTL")

    async def land(self) -> None:
        await self.v.command(mavlink.MAV_CMD_NAV_LAND)

    async def hold(self) -> None:
        await self.v.set_mode("LOITER")  # MAVSDK's FlightMode::Hold on ArduCopter


class PymavlinkVehicleLink(VehicleCore):
    """One vehicle, spoken to in pymavlink frames."""

    def __init__(self, fleet: "PymavlinkFleetLink", cfg: FleetVehicle):
        super().__init__(fleet, cfg)
        self.target = cfg.wire_sysid
        self.v1 = cfg.mavlink_version == "1"
        self.packer = mavlink.MAVLink(None, srcSystem=fleet.config.gcs_sysid, srcComponent=GCS_COMPONENT)
        self.action = _Action(self)
        self.telemetry = _Rates(self)
        self.system = _System(self)
        self.last_heartbeat = -math.inf
        self.origin: tuple[float, float, float] | None = None
        self._acks: dict[int, list[asyncio.Future]] = {}
        self._params: dict[str, list[asyncio.Future]] = {}
        self._param_types: dict[str, int] = {}  # each parameter's type as the vehicle said it (PARAM_SET sends it back)
        self._listeners: dict[str, list[asyncio.Queue]] = {}
        self._mission: asyncio.Queue = asyncio.Queue()
        self._mission_lock = asyncio.Lock()
        self._ekf_flags = 0
        self._prearm_ok = False
        self._target: mavlink.MAVLink_message | None = None  # the last setpoint (MAVSDK's offboard repeats it)
        self._offboard: asyncio.Task | None = None

    # -- the wire ----------------------------------------------------------------------------
    def send(self, msg: mavlink.MAVLink_message) -> None:
        """One message to the vehicle, packed as the GCS's (MAVLink 1 where its link is)."""
        self.fleet.transmit(self.sysid, msg.pack(self.packer, force_mavlink1=self.v1))

    def on_message(self, m: mavlink.MAVLink_message, now: float) -> None:
        """One message from the vehicle: into its state, and to whoever waits for it."""
        t = m.get_type()
        comp = m.get_srcComponent()
        s = self.state
        f = m.to_dict()
        if t == "HEARTBEAT":
            if comp == AUTOPILOT and m.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
                self.last_heartbeat = now
                s.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if apply_heartbeat(s, comp, f):
                self.fleet.notify(self.sysid, now)  # the mode rule looks at once
            if comp == AUTOPILOT and s.mode != "GUIDED" and self._offboard is not None:
                self._stop_offboard()  # as MAVSDK's offboard: out of GUIDED, the repeats end
        if comp != AUTOPILOT:
            return
        for q in self._listeners.get(t, ()):
            q.put_nowait(f)
        if t == "GLOBAL_POSITION_INT":
            if apply_position(s, decode.global_position(f), self.frames, now):
                self.fleet.notify(self.sysid, now)
        elif t == "ATTITUDE":
            s.roll_deg, s.pitch_deg, s.yaw_deg = (math.degrees(x) for x in (m.roll, m.pitch, m.yaw))
            s.last_heard = now
        elif t == "GPS_RAW_INT":
            apply_gps(s, decode.gps_raw(f), now)
            self._health()
        elif t == "EXTENDED_SYS_STATE":
            s.landed = LANDED_NAMES.get(int(m.landed_state), "UNKNOWN")
        elif t == "SYS_STATUS":
            s.battery_pct, s.voltage_v = float(m.battery_remaining), m.voltage_battery / 1000.0
            self._prearm_ok = bool(m.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)
            self._health()
        elif t == "EKF_STATUS_REPORT":
            var = decode.ekf_position_variance(f)
            if var is not None:
                s.ekf_pos_var = var
            self._ekf_flags = int(m.flags)
            self._health()
        elif t == "FENCE_STATUS":
            fs = decode.fence_status(f)
            if fs is not None:
                s.fence_breached, s.fence_breach_count = fs
        elif t == "MOUNT_STATUS":
            apply_gimbal_pitch(s, decode.mount_pitch_deg(f), now)
        elif t == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            apply_gimbal_pitch(s, decode.gimbal_pitch_deg(f, s.pitch_deg if s.gimbal_body_frame else None), now)
        elif t == "HOME_POSITION":
            s.home = (m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
            self._health()
        elif t == "GPS_GLOBAL_ORIGIN":
            self.origin = (m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
        elif t == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            sev = SEVERITIES[m.severity] if 0 <= m.severity < len(SEVERITIES) else str(m.severity)
            self.fleet.statustext(s, sev, text.rstrip("\x00"))
        elif t == "AUTOPILOT_VERSION":
            apply_autopilot(s, comp, f)
        elif t == "COMMAND_ACK":
            waiting = self._acks.get(int(m.command))
            if waiting:
                fut = waiting.pop(0)
                if not fut.done():
                    fut.set_result(int(m.result))
        elif t == "PARAM_VALUE":
            name = (m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")).rstrip("\x00")
            self._param_types[name] = int(m.param_type)
            for fut in self._params.pop(name, []):
                if not fut.done():
                    fut.set_result(float(m.param_value))
        elif t.startswith("MISSION_") and getattr(m, "mission_type", FENCE) == FENCE:
            self._mission.put_nowait(m)

    def _health(self) -> None:
        """MAVSDK's four health flags, from what ArduCopter reports: a 3-D fix and the EKF's
        absolute horizontal position (global), its relative one (local), HOME_POSITION (home),
        the pre-arm checks' bit of SYS_STATUS (armable)."""
        s, flags = self.state, self._ekf_flags
        s.health = {"global_position": s.fix_type >= 3 and bool(flags & mavlink.EKF_POS_HORIZ_ABS),
                    "home_position": s.home is not None,
                    "local_position": bool(flags & mavlink.EKF_POS_HORIZ_REL), "armable": self._prearm_ok}

    # -- commands ----------------------------------------------------------------------------
    async def command(self, command: int, *params: float) -> None:
        """COMMAND_LONG until its COMMAND_ACK (:data:`COMMAND_TRIES` tries); CommandRefused
        naming the result when it is not accepted, or when no answer came."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        loop = asyncio.get_running_loop()
        for attempt in range(COMMAND_TRIES):
            fut = loop.create_future()
            self._acks.setdefault(command, []).append(fut)
            self.send(self.packer.command_long_encode(self.target, AUTOPILOT, command, attempt, *p))
            try:
                result = await asyncio.wait_for(fut, COMMAND_TRY_S)
            except asyncio.TimeoutError:
                with contextlib.suppress(ValueError):
                    self._acks.get(command, []).remove(fut)
                continue
            if result == mavlink.MAV_RESULT_ACCEPTED:
                return
            raise CommandRefused(f"{_command_name(command)}: {_result_name(result)}")
        raise CommandRefused(f"{_command_name(command)}: TIMEOUT (no COMMAND_ACK in {COMMAND_TRIES} tries)")

    async def set_mode(self, mode: str) -> None:
        """An ArduCopter mode by MAV_CMD_DO_SET_MODE (custom mode, the armed flag as it is)."""
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.state.armed else 0)
        await self.command(mavlink.MAV_CMD_DO_SET_MODE, flags, MODE_NUMBERS[mode])

    # -- VehicleCore's transport calls --------------------------------------------------------
    async def _gps_global_origin(self) -> tuple[float, float, float] | None:
        if self.origin is None:
            self.send(self.packer.command_long_encode(self.target, AUTOPILOT, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                      mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0))
            deadline = loop_now() + 1.0
            while self.origin is None and loop_now() < deadline:
                await asyncio.sleep(0.05)
        return self.origin

    async def _send_target(self, ned, vel_ned, yaw_deg: float) -> None:
        # MAVSDK's set_position_velocity_ned: type mask 0x09C0 (no acceleration, no yaw rate), sent
        # at once and kept for the offboard repeats
        self._target = self.packer.set_position_target_local_ned_encode(
            int(loop_now() * 1000) & 0xFFFFFFFF, self.target, AUTOPILOT, mavlink.MAV_FRAME_LOCAL_NED, 0x09C0,
            *ned, *vel_ned, 0.0, 0.0, 0.0, math.radians(yaw_deg), 0.0)
        self.send(self._target)

    async def _start_guided(self) -> None:
        """GUIDED, then the last setpoint again every :data:`OFFBOARD_REPEAT_S` until the vehicle
        leaves GUIDED: what MAVSDK's offboard start does (its tlogs show the repeats at 20 Hz
        between the GCS's own setpoints, from the start until the heartbeat says RTL), so a
        setpoint the GCS sends once (a hold, a step of the way out) keeps ArduCopter's
        GUID_TIMEOUT from stopping the vehicle."""
        await self.set_mode("GUIDED")
        self._stop_offboard()
        self._offboard = asyncio.get_running_loop().create_task(self._repeat_target(), name=f"{self.sysid}-offboard")

    async def _repeat_target(self) -> None:
        while True:
            await asyncio.sleep(OFFBOARD_REPEAT_S)
            if self._target is not None:
                self.send(self._target)

    def _stop_offboard(self) -> None:
        if self._offboard is not None:
            self._offboard.cancel()
            self._offboard = None

    async def send_direct(self, message: str, fields: dict) -> None:
        cls = getattr(mavlink, f"MAVLink_{message.lower()}_message")
        values = {"target_system": self.target, "target_component": AUTOPILOT, **fields}
        args = []
        for name, kind in zip(cls.fieldnames, cls.fieldtypes):
            v = values.get(name, 0)
            args.append(v.encode() if kind == "char" and isinstance(v, str) else v)
        self.send(cls(*args))

    @contextlib.asynccontextmanager
    async def receive_direct(self, message: str):
        queue: asyncio.Queue = asyncio.Queue()
        self._listeners.setdefault(message, []).append(queue)
        try:
            yield queue
        finally:
            self._listeners[message].remove(queue)

    async def _firmware_version(self, timeout: float) -> Autopilot:
        raise RuntimeError("no AUTOPILOT_VERSION heard")

    async def _param(self, msg: mavlink.MAVLink_message, name: str, want: float | None) -> float:
        """Send ``msg`` every :data:`PARAM_TRY_S` until a PARAM_VALUE of ``name`` answers (with
        ``want``, when given: a denied write is echoed with the old value); TimeoutError after
        :data:`PARAM_S` (an unknown name is never answered, as ArduPilot).  Its own deadline, not
        only the caller's: Python 3.11's ``wait_for`` drops a cancellation that comes in the same
        loop pass as the answer, which on simulated time they do."""
        loop = asyncio.get_running_loop()
        deadline = loop_now() + PARAM_S
        while (left := deadline - loop_now()) > 0:
            fut = loop.create_future()
            self._params.setdefault(name, []).append(fut)
            self.send(msg)
            try_end = loop_now() + min(PARAM_TRY_S, left)
            try:
                value = await asyncio.wait_for(fut, min(PARAM_TRY_S, left))
            except asyncio.TimeoutError:
                continue
            if want is None or math.isclose(value, want, rel_tol=1e-6, abs_tol=1e-6):
                return value
            await asyncio.sleep(max(0.0, try_end - loop_now()))  # not the value written: ask again in turn
        raise TimeoutError(f"PARAM_VALUE of {name}" + (f" = {want:g}" if want is not None else "")
                           + f" not heard in {PARAM_S:g} s")

    async def _get_param(self, name: str, is_int: bool) -> float:
        return await self._param(self.packer.param_request_read_encode(self.target, AUTOPILOT, name.encode(), -1),
                                 name, None)

    async def _set_param(self, name: str, value: float, is_int: bool) -> None:
        kind = self._param_types.get(name, mavlink.MAV_PARAM_TYPE_INT32 if is_int else mavlink.MAV_PARAM_TYPE_REAL32)
        await self._param(self.packer.param_set_encode(self.target, AUTOPILOT, name.encode(), float(value), kind),
                          name, float(value))

    async def _mission_step(self, msg: mavlink.MAVLink_message | None, accept: Callable[[object], bool]):
        """Send ``msg`` (None: nothing) until a fence-type mission message that ``accept`` takes
        comes back (:data:`MISSION_TRIES` tries)."""
        for _ in range(MISSION_TRIES):
            if msg is not None:
                self.send(msg)
            deadline = loop_now() + MISSION_TRY_S
            while (left := deadline - loop_now()) > 0:
                try:
                    m = await asyncio.wait_for(self._mission.get(), left)
                except asyncio.TimeoutError:
                    break
                if m.get_type() == "MISSION_ACK" and m.type != mavlink.MAV_MISSION_ACCEPTED and not accept(m):
                    raise RuntimeError(f"fence transfer refused: {mavlink.enums['MAV_MISSION_RESULT'][m.type].name}")
                if accept(m):
                    return m
        raise RuntimeError(f"fence transfer: no answer in {MISSION_TRIES} tries")

    async def _upload_mission_fence(self, polygon_geo) -> None:
        pts = [(float(a), float(b)) for a, b in polygon_geo]
        p = self.packer
        async with self._mission_lock:
            self._drain_mission()
            msg = p.mission_count_encode(self.target, AUTOPILOT, len(pts), FENCE)
            while True:
                m = await self._mission_step(msg, lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST",
                                                                             "MISSION_ACK"))
                if m.get_type() == "MISSION_ACK":
                    return
                lat, lon = pts[m.seq]
                msg = p.mission_item_int_encode(self.target, AUTOPILOT, m.seq, mavlink.MAV_FRAME_GLOBAL, VERTEX,
                                                int(m.seq == 0), 0, len(pts), 0, 0, 0, int(round(lat * 1e7)),
                                                int(round(lon * 1e7)), 0.0, FENCE)

    async def _download_mission_fence(self) -> list[list[tuple[float, float]]]:
        p = self.packer
        async with self._mission_lock:
            self._drain_mission()
            m = await self._mission_step(p.mission_request_list_encode(self.target, AUTOPILOT, FENCE),
                                         lambda m: m.get_type() == "MISSION_COUNT")
            items = []
            for seq in range(int(m.count)):
                items.append(await self._mission_step(
                    p.mission_request_int_encode(self.target, AUTOPILOT, seq, FENCE),
                    lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq))
            self.send(p.mission_ack_encode(self.target, AUTOPILOT, mavlink.MAV_MISSION_ACCEPTED, FENCE))
        polygons, current = [], []
        for it in items:
            if it.command != VERTEX:
                continue
            current.append((it.x / 1e7, it.y / 1e7))
            if len(current) == int(it.param1):
                polygons.append(current)
                current = []
        return polygons

    async def _clear_mission_fence(self) -> None:
        async with self._mission_lock:
            self._drain_mission()
            await self._mission_step(self.packer.mission_clear_all_encode(self.target, AUTOPILOT, FENCE),
                                     lambda m: m.get_type() == "MISSION_ACK")

    def _drain_mission(self) -> None:
        while not self._mission.empty():
            self._mission.get_nowait()


def _command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"


class PymavlinkFleetLink(FleetCore):
    """Every vehicle of a fleet reached through ``transmit(sysid, frame_bytes)``; what the
    vehicles send comes in through :meth:`receive`.  Use as ``async with``."""

    def __init__(self, config: FleetConfig, mission_frame: LocalFrame, transmit: Callable[[int, bytes], None], *,
                 rates: TelemetryRates = TelemetryRates(), on_event: Callable[[str, dict], None] | None = None):
        super().__init__(config, mission_frame, rates=rates, on_event=on_event)
        self.transmit = transmit
        self.vehicles: dict[int, PymavlinkVehicleLink] = {}
        self._cfg = {v.sysid: v for v in config.vehicles}
        self._parsers = {}
        for v in config.vehicles:
            parser = mavlink.MAVLink(None)
            parser.robust_parsing = True
            self._parsers[v.sysid] = parser
        self._heartbeat = mavlink.MAVLink(None, srcSystem=config.gcs_sysid, srcComponent=GCS_COMPONENT)
        self._scope = TaskScope("pymavlink-link")
        self.frames_in = {v.sysid: 0 for v in config.vehicles}
        self.opened = False  # entered: until then what the vehicles send is not heard (a port not yet open)
        self.closed = False

    async def __aenter__(self) -> "PymavlinkFleetLink":
        await self._scope.__aenter__()
        self._scope.spawn(self._heartbeats(), "gcs-heartbeat")
        self.opened = True
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def close(self, drain_s: float = 0.0) -> None:
        """Stop every task (nothing here can block: no call leaves the process)."""
        self.closed = True  # what the vehicles still send is dropped (none is discovered again)
        for vl in self.vehicles.values():
            vl._stop_offboard()
        self.vehicles = {}  # commands from now on say "not connected"
        await self._scope.close()
        self.event("link_closed", drain_s=0.0, drain_limit_s=drain_s, destroy_s=0.0, blocked_calls=0)

    async def _heartbeats(self) -> None:
        """The GCS's HEARTBEAT to every vehicle once a second (ArduCopter's GCS failsafe counts them)."""
        while True:
            for v in self.config.vehicles:
                hb = self._heartbeat.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.transmit(v.sysid, hb.pack(self._heartbeat, force_mavlink1=v.mavlink_version == "1"))
            await asyncio.sleep(1.0)

    def receive(self, sysid: int, data: bytes) -> None:
        """Bytes the vehicle ``sysid`` sent (one datagram: a frame or several); dropped before the
        link is entered (the session opens its logs first, and the fleet steps meanwhile: a link
        not yet open, like a port not yet bound, hears nothing) and once it has closed (the
        vehicles fly on, and a closed link starts no task)."""
        if self.closed or not self.opened:
            return
        msgs = self._parsers[sysid].parse_buffer(data) or []
        now = loop_now()
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                continue
            self.frames_in[sysid] += 1
            vl = self.vehicles.get(sysid)
            if vl is None:
                if not (m.get_type() == "HEARTBEAT" and m.get_srcComponent() == AUTOPILOT):
                    continue
                vl = self._attach(self._cfg[sysid])
            vl.on_message(m, now)

    def _attach(self, cfg: FleetVehicle) -> PymavlinkVehicleLink:
        vl = PymavlinkVehicleLink(self, cfg)
        self.vehicles[cfg.sysid] = vl
        self.states[cfg.sysid].discovered = True
        self._scope.spawn(keep_rates(vl, self.rates), f"{cfg.sysid}-rates")
        self.event("discovered", sysid=cfg.sysid, name=cfg.name)
        return vl

    def link_health(self) -> dict[str, dict]:
        return {self._cfg[s].name: {"frames_from_vehicle": n} for s, n in self.frames_in.items()}

    async def send_rtcm(self, data: bytes) -> int:
        """RTCM 3 frames (at most 720 bytes) to every vehicle as GPS_RTCM_DATA: fragments of
        :data:`RTCM_FRAGMENT` bytes, flags bit 0 fragmented, bits 1-2 the fragment, bits 3-7 the
        sequence (as MAVSDK's RTK plugin).  0 when sent, 1 when it cannot be (too long)."""
        if len(data) > 4 * RTCM_FRAGMENT:
            return 1
        self._rtcm_seq = (getattr(self, "_rtcm_seq", -1) + 1) % 32
        pieces = [data[i:i + RTCM_FRAGMENT] for i in range(0, len(data), RTCM_FRAGMENT)] or [b""]
        fragmented = len(data) > RTCM_FRAGMENT
        for vl in self.vehicles.values():
            for k, piece in enumerate(pieces):
                flags = (int(fragmented) | (k << 1) | (self._rtcm_seq << 3)) & 0xFF
                vl.send(vl.packer.gps_rtcm_data_encode(flags, len(piece), piece.ljust(RTCM_FRAGMENT, b"\0")))
        return 0

    async def log_entries(self, sysid: int, timeout: float = 20.0) -> list:
        raise RuntimeError("on-board logs are downloaded by the MAVSDK link only (run without --fast)")
