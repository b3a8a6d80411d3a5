"""One vehicle of the MAVSDK fleet link: its MAVSDK plugins, and the transport calls of
:class:`gcs.link.vehicle_core.VehicleCore` (setpoints, parameters, fence, MAVLink messages as they
are) made through them.

* setpoints through MAVSDK's offboard plugin (SET_POSITION_TARGET_LOCAL_NED; its start is
  ArduCopter's GUIDED);
* parameters through MAVSDK's param plugin;
* MAVLink messages sent and received as they are (``mavlink_direct``), and the fence by the
  mission protocol through MAVSDK's geofence plugin.

Its telemetry streams are :mod:`gcs.link.telemetry_streams`'; the fleet around it is
:class:`gcs.link.fleet_link.FleetLink`.  Every MAVSDK call has a timeout.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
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

from ..tasks import with_timeout
from .autopilot import Autopilot
from .fleet_file import FleetVehicle
from .vehicle_core import CALL_S, FENCE_S, INT_PARAMS, SETPOINT_S, VehicleCore

if TYPE_CHECKING:
    from .fleet_link import FleetLink

__all__ = ["VehicleLink", "INT_PARAMS", "CALL_S", "FENCE_S", "SETPOINT_S"]


class VehicleLink(VehicleCore):
    """One vehicle behind MAVSDK: its plugins, latest state and commands (mission ENU in, vehicle NED out)."""

    def __init__(self, fleet: "FleetLink", cfg: FleetVehicle, system):
        super().__init__(fleet, cfg)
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

    async def _gps_global_origin(self) -> tuple[float, float, float] | None:
        o = await self.telemetry.get_gps_global_origin()
        return o.latitude_deg, o.longitude_deg, o.altitude_m

    async def _send_target(self, ned, vel_ned, yaw_deg: float) -> None:
        await self.offboard.set_position_velocity_ned(PositionNedYaw(*ned, yaw_deg), VelocityNedYaw(*vel_ned, yaw_deg))

    async def _start_guided(self) -> None:
        await self.offboard.start()

    async def send_direct(self, message: str, fields: dict) -> None:
        fields = {"target_system": self.sysid, "target_component": 1, **fields}
        await with_timeout(self.direct.send_message(MavlinkMessage(
            message, self.fleet.config.gcs_sysid, 190, self.sysid, 1, json.dumps(fields))), CALL_S)

    @contextlib.asynccontextmanager
    async def receive_direct(self, message: str):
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

    async def _firmware_version(self, timeout: float) -> Autopilot:
        v = await with_timeout(self.info.get_version(), timeout)
        return Autopilot(v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch, heard=True, capabilities_known=False)

    async def _get_param(self, name: str, is_int: bool) -> float:
        return float(await (self.param.get_param_int(name) if is_int else self.param.get_param_float(name)))

    async def _set_param(self, name: str, value: float, is_int: bool) -> None:
        await (self.param.set_param_int(name, int(value)) if is_int else self.param.set_param_float(name, value))

    def _geofence(self) -> GeofenceAsync:
        if self.geofence is None:
            self.geofence = GeofenceAsync(self.system)
        return self.geofence

    async def _upload_mission_fence(self, polygon_geo) -> None:
        poly = Polygon([Point(float(a), float(b)) for a, b in polygon_geo], FenceType.INCLUSION)
        await self._geofence().upload_geofence(GeofenceData(polygons=[poly], circles=[]))

    async def _download_mission_fence(self) -> list[list[tuple[float, float]]]:
        data = await self._geofence().download_geofence()
        return [[(p.latitude_deg, p.longitude_deg) for p in poly.points] for poly in data.polygons
                if poly.fence_type == FenceType.INCLUSION]

    async def _clear_mission_fence(self) -> None:
        await self._geofence().clear_geofence()
