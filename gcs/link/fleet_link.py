"""The fleet link: one MAVSDK 4.x ``Mavsdk`` (ground station) serving every vehicle of a fleet file.

This is the only module that imports :mod:`mavsdk`.  It gives the rest of the GCS

* :class:`VehicleState` per vehicle, kept current by one long-lived task per telemetry stream
  (closed with :func:`contextlib.aclosing`, all under one :class:`asyncio.TaskGroup`), with the
  time each sample arrived, so link loss is judged from the age of the last sample and not from
  MAVSDK's late disconnect event or from setpoint calls that keep "succeeding";
* telemetry rates requested after connecting and again whenever a connected vehicle sends no
  telemetry (a reconnected or rebooted ArduCopter forgets them);
* commands that return one :class:`CommandResult` per vehicle, so one vehicle's failure or
  timeout never blocks the others;
* parameters looked up under both name generations (``SYSID_MYGCS`` on Solo / ArduCopter < 4.7,
  ``MAV_GCS_SYSID`` on 4.7+), the generation chosen from the autopilot's version;
* MAVSDK's own log routed into :mod:`logging` (logger ``mavsdk``), never to stdout.

Positions are reported in the mission's ENU frame (metres; heights above each vehicle's home);
setpoints are given in the mission's ENU frame and converted to each vehicle's LOCAL_NED frame
about its own EKF origin (:mod:`gcs.link.frames`).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import logging
import math
import os
import re
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Awaitable, Callable

from mavsdk import logging as mavsdk_logging
from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.exceptions import MavsdkConnectionError
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.log_files import LogFilesAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.rtk import RtkAsync
from mavsdk.plugins.geofence import FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.mavlink_direct import MavlinkMessage
from mavsdk.plugins.rtk import RtcmData
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw

from planning.frames import LocalFrame
from wire.ardupilot import COPTER_MODES, PARAM_NAMES, param_name

from . import fence_point
from .autopilot import Autopilot
from .call_pool import CallPool
from .fleet_file import ConnectionOpenError, FleetConfig, FleetVehicle
from ..tasks import TaskScope, with_timeout
from .link_adapter import LinkAdapter
from . import telemetry_decode as decode
from .frames import SetpointFrame, VehicleFrame, ned_to_enu_vector
from .vehicle_state import CommandResult, VehicleState

log = logging.getLogger("gcs.link")
_mavsdk_log = logging.getLogger("mavsdk")

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
# MAVSDK's status-text types, as MAVLink's severities are said (MAVSDK numbers them the other way up)
SEVERITY_NAMES = {"DEBUG": "debug", "INFO": "info", "NOTICE": "notice", "WARNING": "warning", "ERROR": "error",
                  "CRITICAL": "critical", "ALERT": "alert", "EMERGENCY": "emergency"}
WARNING_OR_WORSE = {"warning", "error", "critical", "alert", "emergency"}

INT_PARAMS = {"sysid", "gcs_sysid", "FS_GCS_ENABLE", "RTL_ALT", "LAND_SPEED", "RTL_SPEED", "FENCE_ENABLE", "FENCE_TYPE",
              "FENCE_ACTION", "FENCE_TOTAL", "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT", "camera_type", "mount_type"}
FENCE_S = 20.0     # s a fence upload or download may take (MAVSDK's mission transfer retries on its own)
DRAIN_S = 3.0      # s a closing link waits for MAVSDK calls under way (its command timeout x retries)
DESTROY_S = 3.0    # s a closing link waits for Mavsdk.destroy()
CALL_S = 3.0       # s any MAVSDK call of the link's own may take
RTCM_SEND_S = 1.0  # s one send_rtcm_data may take (it only queues GPS_RTCM_DATA; a late frame is stale anyway)
GIMBAL_REPORT_HZ = 2.0  # the gimbal's attitude asked at this rate (MOUNT_STATUS / GIMBAL_DEVICE_ATTITUDE_STATUS)

SETPOINT_S = 0.5   # s a setpoint send may take (a UDP send: no answer is awaited)
_LEFT_ALIVE: list = []  # (Mavsdk, its CallPool) not destroyed because a call was still blocked in them


def reap_left_alive(timeout: float = 5.0) -> int:
    """Destroy the MAVSDK instances left alive whose blocked calls have since ended (waiting up to
    ``timeout`` s for them); returns how many are still left.  For a process that goes on after a
    link closed with a call blocked (tests, a UI that reconnects): a live instance keeps its
    connections and their log lines."""
    left = []
    for mavsdk, pool in _LEFT_ALIVE:
        if pool is None or not pool.drain(timeout):
            mavsdk.destroy()
        else:
            left.append((mavsdk, pool))
    _LEFT_ALIVE[:] = left
    return len(left)


def exit_now_if_left_alive(code: int) -> None:
    """End the process with ``code`` at once if a fleet link had to leave MAVSDK alive.

    A MAVSDK instance left alive (a call was still blocked in it when its link closed) keeps
    native threads running that interpreter shutdown could trip over; ``os._exit`` ends the
    process without running that shutdown.  Output is flushed first."""
    if not _LEFT_ALIVE:
        return
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def mavsdk_error(exc: BaseException) -> str:
    """A MAVSDK error in words: its result (e.g. "TIMEOUT"), without the call's origin and the
    reprs of its arguments that MAVSDK appends."""
    text = str(exc).split("; origin:")[0].strip()
    return text or type(exc).__name__


# --------------------------------------------------------------------------- MAVSDK's log
_LEVELS = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}
_log_routed = False
# who a MAVSDK line concerns: its connection's port or its system id -> the vehicle's label
_LOG_WHO: dict[str, str] = {}
_WHO = re.compile(r"(?::(\d{2,5})\b)|(?:system ?(?:id)?:? ?(\d{1,3})\b)", re.IGNORECASE)


def mavsdk_log_vehicle(port: int | None, sysid: int, label: str) -> None:
    """Name the vehicle behind a connection port and a system id in MAVSDK's log lines."""
    if port is not None:
        _LOG_WHO[f"port {port}"] = label
    _LOG_WHO[f"sysid {sysid}"] = label


def mavsdk_line_vehicle(message: str) -> str | None:
    """The vehicle a MAVSDK log line names (by port or system id), if any."""
    for m in _WHO.finditer(message):
        key = f"port {m.group(1)}" if m.group(1) else f"sysid {int(m.group(2))}"
        if key in _LOG_WHO:
            return _LOG_WHO[key]
    return None


def _url_port(url: str) -> int | None:
    m = re.search(r":(\d{2,5})(?:$|[/?])", url)
    return int(m.group(1)) if m else None


def route_mavsdk_log() -> None:
    """Send MAVSDK's own log lines to the ``mavsdk`` logger (with their level, and the vehicle
    they concern where the line names its port or system id) instead of stdout (idempotent)."""
    global _log_routed
    if _log_routed:
        return

    last = {"msg": None, "t": 0.0, "repeats": 0}

    def on_log(level, message, file, line) -> bool:
        # a dead link makes MAVSDK repeat one line at the send rate: log it once per 5 s with a count
        now = time.monotonic()
        if message == last["msg"] and now - last["t"] < 5.0:
            last["repeats"] += 1
            return True
        if last["repeats"]:
            _mavsdk_log.log(logging.INFO, "(previous message repeated %d times)", last["repeats"])
        last.update(msg=message, t=now, repeats=0)
        who = mavsdk_line_vehicle(message)
        _mavsdk_log.log(_LEVELS.get(int(level), logging.INFO), "%s%s", f"[{who}] " if who else "", message)
        return True  # suppress MAVSDK's default print

    mavsdk_logging.log_subscribe(on_log)
    _log_routed = True


@dataclass(frozen=True)
class TelemetryRates:
    """Requested stream rates, Hz."""

    position: float = 10.0
    attitude: float = 4.0  # display only; safety uses position and velocity
    battery: float = 2.0
    gps: float = 2.0
    landed: float = 2.0
    health: float = 2.0
    home: float = 1.0  # HOME_POSITION streamed: a request made before the EKF had a home is not retried


def _decoded(msg, decoder: Callable[..., Any], *args) -> Any:
    """``decoder`` (:mod:`gcs.link.telemetry_decode`) of a mavlink_direct message's fields, or None
    when its JSON does not parse."""
    try:
        fields = json.loads(msg.fields_json)
    except (ValueError, TypeError):
        return None
    return decoder(fields, *args) if isinstance(fields, dict) else None


# --------------------------------------------------------------------------- one vehicle
class VehicleLink:
    """One vehicle: its MAVSDK plugins, latest state and commands (mission ENU in, vehicle NED out)."""

    def __init__(self, fleet: "FleetLink", cfg: FleetVehicle, system):
        self.fleet = fleet
        self.cfg = cfg
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)
        self.info = InfoAsync(system)
        self.direct = MavlinkDirectAsync(system)
        self.rtk = RtkAsync(system)
        self.log_files: LogFilesAsync | None = None  # created when its logs are first asked for
        self.geofence: GeofenceAsync | None = None    # created when its fence is first set
        self.state = fleet.states[cfg.sysid]
        self._frame: VehicleFrame | None = None
        self.frames = SetpointFrame(fleet.mission_frame, None)  # per-sample conversions, both ways
        self.generation: str | None = None
        self.fence_via = "mission"  # how its fence goes up: "mission" or "fence_point" (preflight decides)
        self._param_names: dict[str, str] = {}
        self._setpoint_lock = asyncio.Lock()
        self.setpoints_sent = 0

    @property
    def sysid(self) -> int:
        return self.cfg.sysid

    @property
    def frame(self) -> VehicleFrame | None:
        """The vehicle's LOCAL_NED frame (None until :meth:`resolve_frame` found it)."""
        return self._frame

    @frame.setter
    def frame(self, frame: VehicleFrame | None) -> None:
        self._frame = frame
        self.frames = SetpointFrame(self.fleet.mission_frame, frame)

    @property
    def mavlink1(self) -> bool:
        """Whether this vehicle's link carries MAVLink 1 only (said in the fleet file, or heard)."""
        relay = self.fleet._relay
        return relay.speaks_v1(self.cfg.name) if relay is not None else self.cfg.mavlink_version == "1"

    # -- telemetry ---------------------------------------------------------------------------
    def stream_specs(self) -> list[tuple[str, Callable[[], Any], Callable[[Any], None]]]:
        t, s = self.telemetry, self.state

        clock = s.sample_clock

        def on_position(msg):  # GLOBAL_POSITION_INT: position and velocity, stamped by the vehicle
            now = time.monotonic()
            p = _decoded(msg, decode.global_position)
            if p is None:
                return
            s.lat, s.lon, s.rel_alt, s.abs_alt = p.lat, p.lon, p.rel_alt, p.abs_alt
            s.enu = self.frames.to_mission(s.lat, s.lon, s.rel_alt)
            s.vel_enu = ned_to_enu_vector(list(p.vel_ned))
            s.last_heard = now
            s.last_position = s.last_velocity = clock.stamp(p.boot_ms, now)  # when it was true
            s.position_samples += 1
            self.fleet._notify(self.sysid, now)

        def on_att(a):
            s.roll_deg, s.pitch_deg, s.yaw_deg = a.roll_deg, a.pitch_deg, a.yaw_deg
            s.last_heard = time.monotonic()

        def on_armed(a):
            s.armed = bool(a)

        def on_landed(ls):
            s.landed = ls.name

        def on_battery(b):
            s.battery_pct, s.voltage_v = float(b.remaining_percent), float(b.voltage_v)

        def on_gps_raw(msg):
            g = _decoded(msg, decode.gps_raw)
            if g is None:
                return
            s.fix_type, s.gps_fix, s.satellites = g.fix_type, g.fix_name, g.satellites
            s.h_acc, s.h_acc_assumed, s.v_acc = g.h_acc, g.h_acc_assumed, g.v_acc
            s.last_gps = time.monotonic()

        def on_ekf(msg):
            var = _decoded(msg, decode.ekf_position_variance)
            if var is not None:
                s.ekf_pos_var = var

        def on_fence(msg):
            fs = _decoded(msg, decode.fence_status)
            if fs is not None:
                s.fence_breached, s.fence_breach_count = fs

        def on_mount_status(msg):  # 3.x and OpenSolo 4.0
            pitch = _decoded(msg, decode.mount_pitch_deg)
            if pitch is not None:
                s.gimbal_pitch_deg, s.last_gimbal = pitch, time.monotonic()

        def on_gimbal_attitude(msg):  # 4.3+
            pitch = _decoded(msg, decode.gimbal_pitch_deg, s.pitch_deg if s.gimbal_body_frame else None)
            if pitch is not None:
                s.gimbal_pitch_deg, s.last_gimbal = pitch, time.monotonic()

        def on_health(h):
            s.health = {"global_position": h.is_global_position_ok, "home_position": h.is_home_position_ok,
                        "local_position": h.is_local_position_ok, "armable": h.is_armable}

        def on_home(h):
            if not math.isnan(h.latitude_deg):
                s.home = (h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)

        def on_statustext(st):
            severity = SEVERITY_NAMES.get(st.type.name, st.type.name.lower())
            self.fleet.statustext(self.state, severity, str(st.text))

        def on_autopilot(msg):
            if msg.component_id != 1:
                return
            try:
                s.autopilot = Autopilot.from_message(json.loads(msg.fields_json))
            except (ValueError, TypeError):
                return

        def on_heartbeat(msg):
            if msg.component_id != 1:
                return  # the autopilot's heartbeat only (not a camera's or gimbal's)
            try:
                hb = json.loads(msg.fields_json)
            except ValueError:
                return
            if hb.get("autopilot") == MAV_AUTOPILOT_ARDUPILOTMEGA:
                mode = int(hb.get("custom_mode", -1))
                name = COPTER_MODES.get(mode, f"MODE_{mode}")
                if name != s.mode:
                    s.mode = name
                    self.fleet._notify(self.sysid, time.monotonic())  # the mode rule looks at once

        return [("position", lambda: self.direct.subscribe_message("GLOBAL_POSITION_INT"), on_position),
                ("attitude", t.subscribe_attitude_euler, on_att),
                ("armed", t.subscribe_armed, on_armed),
                ("landed_state", t.subscribe_landed_state, on_landed),
                ("battery", t.subscribe_battery, on_battery),
                ("gps_raw", lambda: self.direct.subscribe_message("GPS_RAW_INT"), on_gps_raw),
                ("ekf_status", lambda: self.direct.subscribe_message("EKF_STATUS_REPORT"), on_ekf),
                ("fence_status", lambda: self.direct.subscribe_message("FENCE_STATUS"), on_fence),
                ("mount_status", lambda: self.direct.subscribe_message("MOUNT_STATUS"), on_mount_status),
                ("gimbal_attitude", lambda: self.direct.subscribe_message("GIMBAL_DEVICE_ATTITUDE_STATUS"),
                 on_gimbal_attitude),
                ("health", t.subscribe_health, on_health),
                ("home", t.subscribe_home, on_home),
                ("status_text", t.subscribe_status_text, on_statustext),
                ("heartbeat", lambda: self.direct.subscribe_message("HEARTBEAT"), on_heartbeat),
                ("autopilot_version", lambda: self.direct.subscribe_message("AUTOPILOT_VERSION"), on_autopilot)]

    async def consume(self, name: str, subscribe, apply) -> None:
        """Keep one stream's latest value, for as long as the link lives."""
        while True:
            try:
                async with contextlib.aclosing(subscribe()) as gen:
                    async for sample in gen:
                        apply(sample)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a stream that breaks is restarted, loudly
                task = asyncio.current_task()
                if task is not None and task.cancelling():
                    # the error came while the stream was being closed (MAVSDK's unsubscribe): we are done
                    raise asyncio.CancelledError from exc
                log.warning("%s: telemetry stream %s failed (%s); restarting", self.state.label, name, exc)
                await asyncio.sleep(1.0)

    async def request_rates(self) -> bool:
        """Ask for every stream the GCS needs (MAV_CMD_SET_MESSAGE_INTERVAL).  True if all accepted."""
        r, t = self.fleet.rates, self.telemetry
        ok = True
        for fn, hz in ((t.set_rate_position, r.position), (t.set_rate_position_velocity_ned, r.position),
                       (t.set_rate_attitude_euler, r.attitude), (t.set_rate_battery, r.battery),
                       (t.set_rate_gps_info, r.gps), (t.set_rate_landed_state, r.landed),
                       (t.set_rate_health, r.health), (t.set_rate_home, r.home)):
            try:
                await with_timeout(fn(hz), 3.0)
            except (asyncio.TimeoutError, Exception) as exc:  # noqa: PERF203 - per stream, logged
                ok = False
                log.info("%s: rate request %s failed: %s", self.state.label, fn.__name__, exc)
        # EKF_STATUS_REPORT and the gimbal's attitude have no MAVSDK stream of their own:
        # MAV_CMD_SET_MESSAGE_INTERVAL, sent as is (MOUNT_STATUS for 3.x and OpenSolo 4.0,
        # GIMBAL_DEVICE_ATTITUDE_STATUS for 4.3+; a firmware without one denies it)
        for msg_id, hz in ((193, r.gps), (158, GIMBAL_REPORT_HZ), (285, GIMBAL_REPORT_HZ)):
            cmd = {"target_system": self.sysid, "target_component": 1, "command": 511, "confirmation": 0,
                   "param1": msg_id, "param2": 1e6 / hz, "param3": 0, "param4": 0, "param5": 0, "param6": 0, "param7": 0}
            try:
                await with_timeout(self.direct.send_message(MavlinkMessage(
                    "COMMAND_LONG", self.fleet.config.gcs_sysid, 190, self.sysid, 1, json.dumps(cmd))), 3.0)
            except (asyncio.TimeoutError, Exception) as exc:  # noqa: BLE001 - the figure is then just absent
                log.info("%s: message %d interval request failed: %s", self.state.label, msg_id, exc)
        self.state.rate_requests += 1
        self.fleet.event("rates_requested", sysid=self.sysid, ok=ok)
        return ok

    async def keep_rates(self) -> None:
        """Re-request telemetry rates when a connected vehicle is silent (reconnect / reboot)."""
        last_request = -math.inf
        was_connected = False
        while True:
            try:
                connected = await with_timeout(self.system.is_connected(), CALL_S)
            except (asyncio.TimeoutError, Exception) as exc:  # noqa: BLE001 - logged, state kept
                log.info("%s: is_connected failed (%s)", self.state.label, exc)
                connected = False
            self.state.connected = connected
            now = time.monotonic()
            silent = now - self.state.last_heard > 2.0
            if connected and ((not was_connected) or silent) and now - last_request > 3.0:
                last_request = now
                if not was_connected and self.state.rate_requests:
                    self.fleet.event("reconnected", sysid=self.sysid)
                await self.request_rates()
            was_connected = connected
            await asyncio.sleep(0.5)

    async def resolve_frame(self) -> VehicleFrame | None:
        """The vehicle's LOCAL_NED frame (EKF origin + home altitude), or None if not set yet."""
        if self.state.home is None:
            return None
        try:
            o = await with_timeout(self.telemetry.get_gps_global_origin(), 3.0)
            origin = (o.latitude_deg, o.longitude_deg, o.altitude_m)
        except (asyncio.TimeoutError, Exception) as exc:
            log.info("%s: no GPS_GLOBAL_ORIGIN (%s)", self.state.label, exc)
            return None
        if math.isnan(origin[0]):
            return None
        self.state.origin = origin
        self.frame = VehicleFrame(origin[0], origin[1], origin[2], self.state.home[2])
        return self.frame

    # -- setpoints ---------------------------------------------------------------------------
    def to_ned(self, enu) -> tuple[float, float, float]:
        """A mission ENU point (m) -> (north, east, down) m in the vehicle's LOCAL_NED."""
        if self.frame is None:
            raise RuntimeError(f"{self.state.label}: vehicle frame unknown (no home / EKF origin yet)")
        return self.frames.to_ned(float(enu[0]), float(enu[1]), float(enu[2]))

    async def send_setpoint(self, pos_enu, vel_enu, yaw_deg: float, unless: asyncio.Event | None = None) -> bool:
        """Position + velocity target (GUIDED, type mask 0x0DC0 plus yaw), mission ENU in.

        ``unless``: skip the send if this event is set by the time the vehicle's setpoint lock
        is ours (an abort's hold setpoint is never overwritten by a stream setpoint queued
        before it).  Returns whether it was sent."""
        n, e, d = self.to_ned(pos_enu)
        vn, ve, vu = float(vel_enu[1]), float(vel_enu[0]), float(vel_enu[2])
        async with self._setpoint_lock:
            if unless is not None and unless.is_set():
                return False
            try:
                await with_timeout(self.offboard.set_position_velocity_ned(PositionNedYaw(n, e, d, yaw_deg),
                                                                           VelocityNedYaw(vn, ve, -vu, yaw_deg)),
                                   SETPOINT_S)
            except TimeoutError:
                raise TimeoutError(f"{self.label}: setpoint send took over {SETPOINT_S:.1f} s (a UDP send: the "
                                   "GCS process or MAVSDK is stalled)") from None
        self.setpoints_sent += 1
        return True

    async def enter_guided(self, pos_enu, yaw_deg: float) -> None:
        """Enter GUIDED with a first position target: setpoint first, then offboard start."""
        await self.send_setpoint(pos_enu, (0.0, 0.0, 0.0), yaw_deg)
        await with_timeout(self.offboard.start(), CALL_S)

    # -- parameters --------------------------------------------------------------------------
    async def send_direct(self, message: str, fields: dict) -> None:
        """Send one MAVLink message as it is (MAVSDK's mavlink_direct), addressed to the
        vehicle's autopilot (``target_system``/``target_component`` filled in)."""
        fields = {"target_system": self.sysid, "target_component": 1, **fields}
        await with_timeout(self.direct.send_message(MavlinkMessage(
            message, self.fleet.config.gcs_sysid, 190, self.sysid, 1, json.dumps(fields))), CALL_S)

    @contextlib.asynccontextmanager
    async def receive_direct(self, message: str):
        """An asyncio.Queue of the fields (dict) of every ``message`` the vehicle's autopilot sends
        while the context is open."""
        queue: asyncio.Queue = asyncio.Queue()

        async def listen() -> None:
            async with contextlib.aclosing(self.direct.subscribe_message(message)) as gen:
                async for m in gen:
                    if m.system_id == self.sysid and m.component_id == 1:
                        with contextlib.suppress(ValueError):
                            queue.put_nowait(json.loads(m.fields_json))

        task = asyncio.create_task(listen(), name=f"{self.sysid}-{message}")
        try:
            yield queue
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await asyncio.wait_for(task, CALL_S)

    async def install_signing(self, tries: int = 3, wait_s: float = 1.0) -> bool:
        """Install the vehicle's signing key (SETUP_SIGNING through the link adapter) until its
        frames come signed with it: True then; False after ``tries`` (or without an adapter)."""
        relay = self.fleet._relay
        if relay is None:
            return False
        for _ in range(tries):
            if relay.vehicle_signs(self.cfg.name):
                return True
            relay.install_key(self.cfg.name)
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and not relay.vehicle_signs(self.cfg.name):
                await asyncio.sleep(0.05)
        return relay.vehicle_signs(self.cfg.name)

    async def command_long(self, command: int, *params: float) -> None:
        """Send one COMMAND_LONG as it is (no answer awaited)."""
        p = list(params) + [0.0] * (7 - len(params))
        await self.send_direct("COMMAND_LONG", {"command": command, "confirmation": 0,
                                                **{f"param{i + 1}": float(x) for i, x in enumerate(p)}})

    async def read_autopilot(self, timeout: float = 4.0) -> Autopilot:
        """The vehicle's AUTOPILOT_VERSION (:class:`gcs.link.autopilot.Autopilot`): as heard, else asked
        for (MAV_CMD_REQUEST_MESSAGE, then the older MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES a 3.x
        firmware knows), else MAVSDK's version without capabilities, else "not heard"."""
        deadline = time.monotonic() + timeout
        # REQUEST_MESSAGE(AUTOPILOT_VERSION), then REQUEST_AUTOPILOT_CAPABILITIES; each given a second
        for cmd, p1 in ((512, 148.0), (520, 1.0)):
            if self.state.autopilot is not None:
                break
            with contextlib.suppress(asyncio.TimeoutError, Exception):
                await self.command_long(cmd, p1)
            wait_until = min(deadline, time.monotonic() + 1.0)
            while self.state.autopilot is None and time.monotonic() < wait_until:
                await asyncio.sleep(0.05)
        while self.state.autopilot is None and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        if self.state.autopilot is None:
            try:
                v = await with_timeout(self.info.get_version(), max(0.5, deadline - time.monotonic()))
                self.state.autopilot = Autopilot(v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch,
                                                 heard=True, capabilities_known=False)
            except (asyncio.TimeoutError, Exception) as exc:  # noqa: BLE001 - "not heard" is the answer
                log.info("%s: no autopilot version (%s)", self.state.label, exc)
                return Autopilot()
        return self.state.autopilot

    async def detect_generation(self) -> str:
        """'4x' (ArduCopter 4.7+ names) or 'solo' (SYSID_MYGCS & co.), from AUTOPILOT_VERSION."""
        if self.generation is None:
            ap = await self.read_autopilot(3.0)
            if not ap.heard:
                log.info("%s: no autopilot version; trying new parameter names first", self.state.label)
            self.generation = ap.param_generation
        return self.generation

    async def _param_candidates(self, key: str) -> list[str]:
        if key in self._param_names:
            return [self._param_names[key]]
        if key not in PARAM_NAMES:
            return [key]
        new, old = (param_name(key, g) for g in ("4x", "solo"))
        return [new, old] if await self.detect_generation() == "4x" else [old, new]

    async def get_param(self, key: str) -> tuple[str, float]:
        """(actual name, value) of a parameter by logical key, trying both name generations."""
        last: Exception | None = None
        for name in await self._param_candidates(key):
            try:
                if key in INT_PARAMS:
                    val = float(await with_timeout(self.param.get_param_int(name), CALL_S))
                else:
                    val = float(await with_timeout(self.param.get_param_float(name), CALL_S))
                self._param_names[key] = name
                return name, val
            except Exception as exc:  # unknown name on this firmware: try the other spelling
                last = exc
        raise RuntimeError(f"parameter {key} not readable ({last})")

    async def set_param(self, key: str, value: float) -> str:
        name, _ = await self.get_param(key) if key not in self._param_names else (self._param_names[key], None)
        if key in INT_PARAMS:
            await with_timeout(self.param.set_param_int(name, int(round(value))), CALL_S)
        else:
            await with_timeout(self.param.set_param_float(name, float(value)), CALL_S)
        return name

    # -- the on-board fence: MAVSDK's geofence plugin (the mission protocol, fence type) or
    #    FENCE_POINT + FENCE_TOTAL (gcs.link.fence_point), as ``fence_via`` says (preflight sets it
    #    from the firmware and the link: gcs.link.autopilot.Autopilot.fence_protocol) ---------------
    def _geofence(self) -> GeofenceAsync:
        if self.geofence is None:
            self.geofence = GeofenceAsync(self.system)
        return self.geofence

    async def upload_fence(self, polygon_geo) -> None:
        """Replace the vehicle's fence by one inclusion polygon of (lat, lon) degrees."""
        if self.fence_via == "fence_point":
            await fence_point.upload(self, polygon_geo)
            return
        poly = Polygon([Point(float(a), float(b)) for a, b in polygon_geo], FenceType.INCLUSION)
        await with_timeout(self._geofence().upload_geofence(GeofenceData(polygons=[poly], circles=[])), FENCE_S)

    async def download_fence(self) -> list[list[tuple[float, float]]]:
        """The inclusion polygons the vehicle holds, each as (lat, lon) degrees."""
        if self.fence_via == "fence_point":
            return await with_timeout(fence_point.download(self), FENCE_S)
        data = await with_timeout(self._geofence().download_geofence(), FENCE_S)
        return [[(p.latitude_deg, p.longitude_deg) for p in poly.points] for poly in data.polygons
                if poly.fence_type == FenceType.INCLUSION]

    async def clear_fence(self) -> None:
        if self.fence_via == "fence_point":
            await fence_point.clear(self)
            return
        await with_timeout(self._geofence().clear_geofence(), FENCE_S)


# --------------------------------------------------------------------------- the fleet
class FleetLink:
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
        self.adapter = adapter
        self.config = config
        self.tlog_dir = tlog_dir  # a .tlog per UDP vehicle connection goes here (gcs.link.link_adapter)
        self._relay: LinkAdapter | None = None
        self.tlogs: dict[str, dict] = {}  # vehicle name -> path and packet counts, once closed
        self.mission_frame = mission_frame
        self.rates = rates
        self.on_event = on_event
        self.states: dict[int, VehicleState] = {v.sysid: VehicleState(v.sysid, v.name, v.slot, v.label)
                                                for v in config.vehicles}
        self.vehicles: dict[int, VehicleLink] = {}
        self.updated = asyncio.Event()  # set on every position / mode sample (the safety monitor waits on it)
        self.statustext_listeners: list[Callable[[VehicleState, str, str], None]] = []
        self.last_update = 0.0
        self._ignored: set[int] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._mavsdk: Mavsdk | None = None
        self._scope = TaskScope("fleet-link")
        self._pool: CallPool | None = None
        self.blocked_calls: list[str] = []  # MAVSDK calls still blocked when the link closed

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

    def _notify(self, sysid: int, now: float) -> None:
        self.last_update = now
        self.updated.set()

    def by_slot(self) -> list[VehicleState]:
        return sorted(self.states.values(), key=lambda s: s.slot)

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
            mavsdk_log_vehicle(_url_port(url), v.sysid, v.label)
            try:
                await with_timeout(self._mavsdk.add_any_connection(url), CALL_S)
            except MavsdkConnectionError as exc:
                self.event("connection_failed", sysid=v.sysid, url=v.url, error=str(exc))
                await self.close()
                why = " (another program holds that port)" if "BIND" in str(exc) else ""
                raise ConnectionOpenError(f"{v.label}: cannot open {v.url}: {exc}{why}") from None
            self.event("connection_added", sysid=v.sysid, url=v.url, **({"relayed_as": url} if url != v.url else {}))
        if self._relay is not None:
            self._relay.start()
        await self._scope.__aenter__()
        self._scope.spawn(self._discover(), "discover")
        return self

    def _relayed_urls(self) -> dict[int, str]:
        """A link adapter (:mod:`gcs.link.link_adapter`) for every UDP vehicle connection, with a tlog
        when ``tlog_dir`` is set; the URL MAVSDK uses for each.  A port that cannot be bound is a
        ConnectionOpenError, as MAVSDK's."""
        self._relay = LinkAdapter(self.tlog_dir, self._adapter_event)
        urls = {}
        for v in self.config.vehicles:
            try:
                local = self._relay.add(v.name, v.sysid, v.url, wire_sysid=v.wire_sysid, mavlink=v.mavlink_version,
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

    def link_health(self) -> dict[str, dict]:
        """Per vehicle name: packets each way, packets lost (sequence gaps in what it sent),
        unparsable frames, messages dropped for its MAVLink 1 link, the MAVLink version heard."""
        return self._relay.health() if self._relay is not None else {}

    def _close_relay(self) -> None:
        if self._relay is not None:
            relay, self._relay = self._relay, None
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
                left = await self._drain(drain_s)
                if left:
                    self.blocked_calls = [str(c) for c in left]
                    log.warning("MAVSDK calls still blocked %.1f s after the link closed (left behind, "
                              "the process will not wait for them): %s", drain_s, "; ".join(self.blocked_calls))
                    self.event("blocked_calls", calls=self.blocked_calls)
                    _LEFT_ALIVE.append((mavsdk, self._pool))
                else:
                    await self._destroy(mavsdk)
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
        for name, sub, apply in vl.stream_specs():
            self._scope.spawn(vl.consume(name, sub, apply), f"{cfg.sysid}-{name}")
        self._scope.spawn(vl.keep_rates(), f"{cfg.sysid}-rates")
        self.event("discovered", sysid=cfg.sysid, name=cfg.name)

    async def wait_discovered(self, timeout: float) -> list[int]:
        """Wait for every configured vehicle; returns the sysids still missing."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and len(self.vehicles) < len(self.states):
            await asyncio.sleep(0.1)
        return sorted(set(self.states) - set(self.vehicles))

    async def wait_telemetry(self, timeout: float) -> list[int]:
        """Wait until every discovered vehicle streams positions; returns the sysids that do not."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            silent = [s for s, st in self.states.items() if st.link_age() > 1.0]
            if not silent:
                return []
            await asyncio.sleep(0.1)
        return [s for s, st in self.states.items() if st.link_age() > 1.0]

    # -- commands ----------------------------------------------------------------------------
    async def command(self, sysid: int, name: str, fn: Callable[[VehicleLink], Awaitable[Any]],
                      timeout: float = 5.0) -> CommandResult:
        """Run ``fn(vehicle)`` with a timeout; never raises (the result says what happened)."""
        st = self.states[sysid]
        t0 = time.monotonic()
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
            except Exception as exc:  # MAVSDK ActionError/OffboardError/ParamError: reported per vehicle
                res = CommandResult(sysid, st.name, name, False, mavsdk_error(exc), vehicle=st.label)
        res.elapsed_s = time.monotonic() - t0
        self.event("command", sysid=sysid, command=name, ok=res.ok, error=res.error,
                   elapsed_ms=round(res.elapsed_s * 1000, 1))
        return res

    async def for_all(self, name: str, fn: Callable[[VehicleLink], Awaitable[Any]], *, sysids=None,
                      timeout: float = 5.0) -> dict[int, CommandResult]:
        """The same command to several vehicles at once: one result each, none waits for another."""
        ids = list(self.states) if sysids is None else list(sysids)
        results = await asyncio.gather(*(self.command(s, name, fn, timeout) for s in ids))
        return dict(zip(ids, results))

    # -- convenience commands ----------------------------------------------------------------
    async def hold(self, sysid: int) -> CommandResult:
        return await self.command(sysid, "hold", lambda v: v.action.hold(), 3.0)

    async def rtl(self, sysid: int) -> CommandResult:
        return await self.command(sysid, "return_to_launch", lambda v: v.action.return_to_launch(), 3.0)

    async def land(self, sysid: int) -> CommandResult:
        return await self.command(sysid, "land", lambda v: v.action.land(), 3.0)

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
