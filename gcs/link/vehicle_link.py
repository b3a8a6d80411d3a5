"""One vehicle of the fleet link: its MAVSDK plugins, its latest state, and the commands the GCS
gives it.

* setpoints in the mission's ENU frame (metres, m/s), converted to the vehicle's LOCAL_NED frame
  about its own EKF origin (:mod:`gcs.link.frames`), one at a time per vehicle (an abort's hold is
  never overwritten by a stream setpoint queued before it);
* parameters looked up by logical key under both name generations (``SYSID_MYGCS`` on Solo /
  ArduCopter < 4.7, ``MAV_GCS_SYSID`` on 4.7+), the generation chosen from AUTOPILOT_VERSION;
* MAVLink messages sent and received as they are (``mavlink_direct``), message signing installed
  through the link adapter, and the on-board fence up and down by the mission protocol or
  FENCE_POINT (:mod:`gcs.link.fence_point`).

Its telemetry streams are :mod:`gcs.link.telemetry_streams`'; the fleet around it is
:class:`gcs.link.fleet_link.FleetLink`.  Every MAVSDK call has a timeout.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from typing import TYPE_CHECKING

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.log_files import LogFilesAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.rtk import RtkAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.geofence import FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.mavlink_direct import MavlinkMessage
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw

from wire.ardupilot import PARAM_NAMES, param_name

from ..tasks import with_timeout
from . import fence_point
from .autopilot import Autopilot
from .fleet_file import FleetVehicle
from .frames import SetpointFrame, VehicleFrame

if TYPE_CHECKING:
    from .fleet_link import FleetLink

log = logging.getLogger("gcs.link")

INT_PARAMS = {"sysid", "gcs_sysid", "FS_GCS_ENABLE", "RTL_ALT", "LAND_SPEED", "RTL_SPEED", "FENCE_ENABLE", "FENCE_TYPE",
              "FENCE_ACTION", "FENCE_TOTAL", "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT", "camera_type", "mount_type"}
FENCE_S = 20.0     # s a fence upload or download may take (MAVSDK's mission transfer retries on its own)
CALL_S = 3.0       # s any MAVSDK call of the link's own may take
SETPOINT_S = 0.5   # s a setpoint send may take (a UDP send: no answer is awaited)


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
        relay = self.fleet.relay
        return relay.speaks_v1(self.cfg.name) if relay is not None else self.cfg.mavlink_version == "1"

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
        relay = self.fleet.relay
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
