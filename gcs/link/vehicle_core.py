"""One vehicle of a fleet link, the part that does not depend on how MAVLink travels: its frame,
setpoints in the mission's ENU frame, parameters by logical key under both name generations,
its autopilot's version, signing, and the fence by the mission protocol or FENCE_POINT.

* setpoints in the mission's ENU frame (metres, m/s), converted to the vehicle's LOCAL_NED frame
  about its own EKF origin (:mod:`gcs.link.frames`), one at a time per vehicle (an abort's hold is
  never overwritten by a stream setpoint queued before it);
* parameters looked up by logical key under both name generations (``SYSID_MYGCS`` on Solo /
  ArduCopter < 4.7, ``MAV_GCS_SYSID`` on 4.7+), the generation chosen from AUTOPILOT_VERSION;
* the on-board fence up and down by the mission protocol or FENCE_POINT
  (:mod:`gcs.link.fence_point`), as preflight chooses from the firmware and the link.

Two vehicle links build on it: :class:`gcs.link.vehicle_link.VehicleLink` (MAVSDK's plugins) and
:class:`gcs.link.pymavlink_link.PymavlinkVehicleLink` (pymavlink frames, in the process).  Each
gives the few transport calls below (``_get_param`` ...).  Times are the running loop's
(:func:`gcs.tasks.loop_now`).  Every call has a timeout.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from typing import TYPE_CHECKING

from wire.ardupilot import PARAM_NAMES, param_name

from ..tasks import loop_now, with_timeout
from . import fence_point
from .autopilot import Autopilot
from .fleet_file import FleetVehicle
from .frames import SetpointFrame, VehicleFrame

if TYPE_CHECKING:
    from .fleet_core import FleetCore

log = logging.getLogger("gcs.link")

INT_PARAMS = {"sysid", "gcs_sysid", "FS_GCS_ENABLE", "RTL_ALT", "LAND_SPEED", "RTL_SPEED", "FENCE_ENABLE", "FENCE_TYPE",
              "FENCE_ACTION", "FENCE_TOTAL", "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT", "camera_type", "mount_type"}
FENCE_S = 20.0     # s a fence upload or download may take (the mission transfer retries on its own)
CALL_S = 3.0       # s any call of the link's own may take
SETPOINT_S = 0.5   # s a setpoint send may take (a UDP send: no answer is awaited)
ORIGIN_S = 3.0     # s the EKF origin may take to come


class VehicleCore:
    """One vehicle: its frame, setpoints, parameters, autopilot and fence (mission ENU in, vehicle
    NED out); the transport's calls are its subclass's."""

    def __init__(self, fleet: "FleetCore", cfg: FleetVehicle):
        self.fleet = fleet
        self.cfg = cfg
        self.state = fleet.states[cfg.sysid]
        self._frame: VehicleFrame | None = None
        self.frames = SetpointFrame(fleet.mission_frame, None)  # per-sample conversions, both ways
        self.generation: str | None = None
        self.fence_via = "mission"  # how its fence goes up: "mission" or "fence_point" (preflight decides)
        self._param_names: dict[str, str] = {}
        self._setpoint_lock = asyncio.Lock()
        self.setpoints_sent = 0

    # -- what a transport gives ---------------------------------------------------------------
    async def _gps_global_origin(self) -> tuple[float, float, float] | None:
        """The EKF origin (lat, lon deg, alt m AMSL), None while it has none."""
        raise NotImplementedError

    async def _send_target(self, ned: tuple[float, float, float], vel_ned: tuple[float, float, float],
                           yaw_deg: float) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (position + velocity + yaw)."""
        raise NotImplementedError

    async def _start_guided(self) -> None:
        """Switch to GUIDED (the stream of targets is already on its way)."""
        raise NotImplementedError

    async def send_direct(self, message: str, fields: dict) -> None:
        """Send one MAVLink message as it is, addressed to the vehicle's autopilot
        (``target_system``/``target_component`` filled in)."""
        raise NotImplementedError

    def receive_direct(self, message: str) -> contextlib.AbstractAsyncContextManager[asyncio.Queue]:
        """An asyncio.Queue of the fields (dict) of every ``message`` the vehicle's autopilot sends
        while the context is open."""
        raise NotImplementedError

    async def _firmware_version(self, timeout: float) -> Autopilot:
        """The version by the transport's own means when AUTOPILOT_VERSION was not heard."""
        raise NotImplementedError

    async def _get_param(self, name: str, is_int: bool) -> float:
        raise NotImplementedError

    async def _set_param(self, name: str, value: float, is_int: bool) -> None:
        raise NotImplementedError

    async def _upload_mission_fence(self, polygon_geo) -> None:
        raise NotImplementedError

    async def _download_mission_fence(self) -> list[list[tuple[float, float]]]:
        raise NotImplementedError

    async def _clear_mission_fence(self) -> None:
        raise NotImplementedError

    # -- identity and frame -------------------------------------------------------------------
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
            origin = await with_timeout(self._gps_global_origin(), ORIGIN_S)
        except (asyncio.TimeoutError, Exception) as exc:  # noqa: BLE001 - asked again by the caller
            log.info("%s: no GPS_GLOBAL_ORIGIN (%s)", self.state.label, exc)
            return None
        if origin is None or math.isnan(origin[0]):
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
        ned = self.to_ned(pos_enu)
        vel_ned = (float(vel_enu[1]), float(vel_enu[0]), -float(vel_enu[2]))
        async with self._setpoint_lock:
            if unless is not None and unless.is_set():
                return False
            try:
                await with_timeout(self._send_target(ned, vel_ned, yaw_deg), SETPOINT_S)
            except TimeoutError:
                raise TimeoutError(f"{self.state.label}: setpoint send took over {SETPOINT_S:.1f} s (a UDP send: the "
                                   "GCS process or its link is stalled)") from None
        self.setpoints_sent += 1
        return True

    async def enter_guided(self, pos_enu, yaw_deg: float) -> None:
        """Enter GUIDED with a first position target: setpoint first, then the mode."""
        await self.send_setpoint(pos_enu, (0.0, 0.0, 0.0), yaw_deg)
        await with_timeout(self._start_guided(), CALL_S)

    async def command_long(self, command: int, *params: float) -> None:
        """Send one COMMAND_LONG as it is (no answer awaited)."""
        p = list(params) + [0.0] * (7 - len(params))
        await self.send_direct("COMMAND_LONG", {"command": command, "confirmation": 0,
                                                **{f"param{i + 1}": float(x) for i, x in enumerate(p)}})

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
            deadline = loop_now() + wait_s
            while loop_now() < deadline and not relay.vehicle_signs(self.cfg.name):
                await asyncio.sleep(0.05)
        return relay.vehicle_signs(self.cfg.name)

    # -- the autopilot -----------------------------------------------------------------------
    async def read_autopilot(self, timeout: float = 4.0) -> Autopilot:
        """The vehicle's AUTOPILOT_VERSION (:class:`gcs.link.autopilot.Autopilot`): as heard, else asked
        for (MAV_CMD_REQUEST_MESSAGE, then the older MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES a 3.x
        firmware knows), else the transport's version without capabilities, else "not heard"."""
        deadline = loop_now() + timeout
        # REQUEST_MESSAGE(AUTOPILOT_VERSION), then REQUEST_AUTOPILOT_CAPABILITIES; each given a second
        for cmd, p1 in ((512, 148.0), (520, 1.0)):
            if self.state.autopilot is not None:
                break
            with contextlib.suppress(asyncio.TimeoutError, Exception):
                await self.command_long(cmd, p1)
            wait_until = min(deadline, loop_now() + 1.0)
            while self.state.autopilot is None and loop_now() < wait_until:
                await asyncio.sleep(0.05)
        while self.state.autopilot is None and loop_now() < deadline:
            await asyncio.sleep(0.05)
        if self.state.autopilot is None:
            try:
                self.state.autopilot = await with_timeout(self._firmware_version(max(0.5, deadline - loop_now())),
                                                          max(0.5, deadline - loop_now()))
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

    # -- parameters --------------------------------------------------------------------------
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
                val = float(await with_timeout(self._get_param(name, key in INT_PARAMS), CALL_S))
                self._param_names[key] = name
                return name, val
            except Exception as exc:  # unknown name on this firmware: try the other spelling
                last = exc
        raise RuntimeError(f"parameter {key} not readable ({last})")

    async def set_param(self, key: str, value: float) -> str:
        name, _ = await self.get_param(key) if key not in self._param_names else (self._param_names[key], None)
        is_int = key in INT_PARAMS
        await with_timeout(self._set_param(name, float(int(round(value))) if is_int else float(value), is_int), CALL_S)
        return name

    # -- the on-board fence: the mission protocol (fence type) or FENCE_POINT + FENCE_TOTAL
    #    (gcs.link.fence_point), as ``fence_via`` says (preflight sets it from the firmware and
    #    the link: gcs.link.autopilot.Autopilot.fence_protocol) ----------------------------------
    async def upload_fence(self, polygon_geo) -> None:
        """Replace the vehicle's fence by one inclusion polygon of (lat, lon) degrees."""
        if self.fence_via == "fence_point":
            await fence_point.upload(self, polygon_geo)
            return
        await with_timeout(self._upload_mission_fence(polygon_geo), FENCE_S)

    async def download_fence(self) -> list[list[tuple[float, float]]]:
        """The inclusion polygons the vehicle holds, each as (lat, lon) degrees."""
        if self.fence_via == "fence_point":
            return await with_timeout(fence_point.download(self), FENCE_S)
        return await with_timeout(self._download_mission_fence(), FENCE_S)

    async def clear_fence(self) -> None:
        if self.fence_via == "fence_point":
            await fence_point.clear(self)
            return
        await with_timeout(self._clear_mission_fence(), FENCE_S)

