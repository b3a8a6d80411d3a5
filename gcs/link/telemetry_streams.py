"""One vehicle's telemetry, kept current: a long-lived task per stream, and the rates asked for.

Each stream is a MAVSDK subscription (a typed telemetry stream, or ``mavlink_direct`` for a
MAVLink message the GCS decodes itself through :mod:`gcs.link.telemetry_decode`) and a function
that puts one sample into the vehicle's :class:`gcs.link.vehicle_state.VehicleState`, stamped
with the time it arrived (``time.monotonic()`` s), so link loss is judged from the age of the
last sample.  A stream that breaks is restarted.  Rates are requested after connecting and again
whenever a connected vehicle has been silent (a reconnected or rebooted ArduCopter forgets them).
Positions go into the mission's ENU frame (metres; heights above the vehicle's home).

No MAVSDK import here: the subscriptions and calls are the vehicle's
(:class:`gcs.link.vehicle_link.VehicleLink`) plugins'.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

from ..tasks import loop_now, with_timeout
from . import telemetry_decode as decode
from .autopilot import Autopilot
from .frames import SetpointFrame, ned_to_enu_vector
from .vehicle_state import VehicleState

if TYPE_CHECKING:
    from .vehicle_link import VehicleLink

log = logging.getLogger("gcs.link")

CALL_S = 3.0       # s a rate request or is_connected call may take
GIMBAL_REPORT_HZ = 2.0  # the gimbal's attitude asked at this rate (MOUNT_STATUS / GIMBAL_DEVICE_ATTITUDE_STATUS)
SILENT_S = 2.0     # s without telemetry after which a connected vehicle's rates are asked for again
REQUEST_EVERY_S = 3.0  # s at least between two rate requests to one vehicle
# MAVSDK's status-text types, as MAVLink's severities are said (MAVSDK numbers them the other way up)
SEVERITY_NAMES = {"DEBUG": "debug", "INFO": "info", "NOTICE": "notice", "WARNING": "warning", "ERROR": "error",
                  "CRITICAL": "critical", "ALERT": "alert", "EMERGENCY": "emergency"}
WARNING_OR_WORSE = {"warning", "error", "critical", "alert", "emergency"}
AUTOPILOT_COMPONENT = 1  # MAV_COMP_ID_AUTOPILOT1: heartbeats and versions from a camera or gimbal are not the vehicle's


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


def fields_of(msg) -> dict | None:
    """A ``mavlink_direct`` message's fields (dict), or None when its JSON does not parse."""
    try:
        fields = json.loads(msg.fields_json)
    except (ValueError, TypeError):
        return None
    return fields if isinstance(fields, dict) else None


# ------------------------------------------------------------------ one sample into the state
def apply_position(s: VehicleState, p: decode.Position | None, frames: SetpointFrame, now: float) -> bool:
    """GLOBAL_POSITION_INT: position (mission ENU) and velocity, stamped with when it was true by
    the vehicle's boot clock (:mod:`gcs.link.sample_clock`).  Whether it was used."""
    if p is None:
        return False
    s.lat, s.lon, s.rel_alt, s.abs_alt = p.lat, p.lon, p.rel_alt, p.abs_alt
    s.enu = frames.to_mission(s.lat, s.lon, s.rel_alt)
    s.vel_enu = ned_to_enu_vector(list(p.vel_ned))
    s.last_heard = now
    s.last_position = s.last_velocity = s.sample_clock.stamp(p.boot_ms, now)
    s.position_samples += 1
    return True


def apply_gps(s: VehicleState, g: decode.GpsReport | None, now: float) -> None:
    """GPS_RAW_INT: fix type and name, satellites, accuracies (m)."""
    if g is None:
        return
    s.fix_type, s.gps_fix, s.satellites = g.fix_type, g.fix_name, g.satellites
    s.h_acc, s.h_acc_assumed, s.v_acc = g.h_acc, g.h_acc_assumed, g.v_acc
    s.last_gps = now


def apply_gimbal_pitch(s: VehicleState, pitch_deg: float | None, now: float) -> None:
    """MOUNT_STATUS or GIMBAL_DEVICE_ATTITUDE_STATUS: the gimbal's pitch (deg, against the horizon)."""
    if pitch_deg is not None:
        s.gimbal_pitch_deg, s.last_gimbal = pitch_deg, now


def apply_heartbeat(s: VehicleState, component: int, fields: dict | None) -> bool:
    """The autopilot's HEARTBEAT: its ArduCopter mode.  True when the mode changed (the mode rule
    looks at once); a camera's or gimbal's heartbeat, or one not ArduPilot's, changes nothing."""
    if component != AUTOPILOT_COMPONENT or fields is None:
        return False
    name = decode.heartbeat_mode(fields)
    if name is None or name == s.mode:
        return False
    s.mode = name
    return True


def apply_autopilot(s: VehicleState, component: int, fields: dict | None) -> None:
    """The autopilot's AUTOPILOT_VERSION (:class:`gcs.link.autopilot.Autopilot`)."""
    if component != AUTOPILOT_COMPONENT or fields is None:
        return
    with contextlib.suppress(ValueError, TypeError):
        s.autopilot = Autopilot.from_message(fields)


def health_flags(h) -> dict[str, bool]:
    """MAVSDK's Health as the GCS keeps it."""
    return {"global_position": h.is_global_position_ok, "home_position": h.is_home_position_ok,
            "local_position": h.is_local_position_ok, "armable": h.is_armable}


def home_of(h) -> tuple[float, float, float] | None:
    """MAVSDK's home Position as (lat deg, lon deg, metres above mean sea level); None before it has one."""
    return None if math.isnan(h.latitude_deg) else (h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)


def severity_of(type_name: str) -> str:
    """A MAVSDK StatusTextType name as MAVLink's severity (lower case)."""
    return SEVERITY_NAMES.get(type_name, type_name.lower())


# ------------------------------------------------------------------ the streams of one vehicle
Stream = tuple[str, Callable[[], Any], Callable[[Any], None]]


def stream_specs(vl: "VehicleLink") -> list[Stream]:
    """(name, subscribe, apply) of every stream the GCS keeps for ``vl``."""
    t, s, direct = vl.telemetry, vl.state, vl.direct
    fleet = vl.fleet

    def message(name: str) -> Callable[[], Any]:
        return lambda: direct.subscribe_message(name)

    def on_position(msg):  # GLOBAL_POSITION_INT: position and velocity, stamped by the vehicle
        now = time.monotonic()
        f = fields_of(msg)
        if f is not None and apply_position(s, decode.global_position(f), vl.frames, now):
            fleet.notify(vl.sysid, now)

    def on_att(a):
        s.roll_deg, s.pitch_deg, s.yaw_deg = a.roll_deg, a.pitch_deg, a.yaw_deg
        s.last_heard = time.monotonic()

    def on_gps_raw(msg):
        f = fields_of(msg)
        if f is not None:
            apply_gps(s, decode.gps_raw(f), time.monotonic())

    def on_ekf(msg):
        var = decode.ekf_position_variance(f) if (f := fields_of(msg)) is not None else None
        if var is not None:
            s.ekf_pos_var = var

    def on_fence(msg):
        fs = decode.fence_status(f) if (f := fields_of(msg)) is not None else None
        if fs is not None:
            s.fence_breached, s.fence_breach_count = fs

    def on_mount_status(msg):  # 3.x and OpenSolo 4.0
        f = fields_of(msg)
        apply_gimbal_pitch(s, decode.mount_pitch_deg(f) if f is not None else None, time.monotonic())

    def on_gimbal_attitude(msg):  # 4.3+
        f = fields_of(msg)
        pitch = decode.gimbal_pitch_deg(f, s.pitch_deg if s.gimbal_body_frame else None) if f is not None else None
        apply_gimbal_pitch(s, pitch, time.monotonic())

    def on_heartbeat(msg):
        if apply_heartbeat(s, msg.component_id, fields_of(msg)):
            fleet.notify(vl.sysid, time.monotonic())  # the mode rule looks at once

    def on_home(h):
        if (home := home_of(h)) is not None:
            s.home = home

    def set_battery(b):
        s.battery_pct, s.voltage_v = float(b.remaining_percent), float(b.voltage_v)

    return [("position", message("GLOBAL_POSITION_INT"), on_position),
            ("attitude", t.subscribe_attitude_euler, on_att),
            ("armed", t.subscribe_armed, lambda a: setattr(s, "armed", bool(a))),
            ("landed_state", t.subscribe_landed_state, lambda ls: setattr(s, "landed", ls.name)),
            ("battery", t.subscribe_battery, set_battery),
            ("gps_raw", message("GPS_RAW_INT"), on_gps_raw),
            ("ekf_status", message("EKF_STATUS_REPORT"), on_ekf),
            ("fence_status", message("FENCE_STATUS"), on_fence),
            ("mount_status", message("MOUNT_STATUS"), on_mount_status),
            ("gimbal_attitude", message("GIMBAL_DEVICE_ATTITUDE_STATUS"), on_gimbal_attitude),
            ("health", t.subscribe_health, lambda h: setattr(s, "health", health_flags(h))),
            ("home", t.subscribe_home, on_home),
            ("status_text", t.subscribe_status_text,
             lambda st: fleet.statustext(s, severity_of(st.type.name), str(st.text))),
            ("heartbeat", message("HEARTBEAT"), on_heartbeat),
            ("autopilot_version", message("AUTOPILOT_VERSION"),
             lambda msg: apply_autopilot(s, msg.component_id, fields_of(msg)))]


async def consume(label: str, name: str, subscribe: Callable[[], Any], apply: Callable[[Any], None]) -> None:
    """Keep one stream's latest value, for as long as the link lives (a stream that breaks is
    restarted after 1 s, with a warning naming the vehicle ``label``)."""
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
            log.warning("%s: telemetry stream %s failed (%s); restarting", label, name, exc)
            await asyncio.sleep(1.0)


async def request_rates(vl: "VehicleLink", r: TelemetryRates) -> bool:
    """Ask ``vl`` for every stream the GCS needs (MAV_CMD_SET_MESSAGE_INTERVAL).  True if all accepted."""
    t = vl.telemetry
    ok = True
    for fn, hz in ((t.set_rate_position, r.position), (t.set_rate_position_velocity_ned, r.position),
                   (t.set_rate_attitude_euler, r.attitude), (t.set_rate_battery, r.battery),
                   (t.set_rate_gps_info, r.gps), (t.set_rate_landed_state, r.landed),
                   (t.set_rate_health, r.health), (t.set_rate_home, r.home)):
        try:
            await with_timeout(fn(hz), CALL_S)
        except (asyncio.TimeoutError, Exception) as exc:  # noqa: PERF203 - per stream, logged
            ok = False
            log.info("%s: rate request %s failed: %s", vl.state.label, fn.__name__, exc)
    # EKF_STATUS_REPORT and the gimbal's attitude have no MAVSDK stream of their own:
    # MAV_CMD_SET_MESSAGE_INTERVAL, sent as is (MOUNT_STATUS for 3.x and OpenSolo 4.0,
    # GIMBAL_DEVICE_ATTITUDE_STATUS for 4.3+; a firmware without one denies it)
    for msg_id, hz in ((193, r.gps), (158, GIMBAL_REPORT_HZ), (285, GIMBAL_REPORT_HZ)):
        try:
            await vl.command_long(511, msg_id, 1e6 / hz)
        except (asyncio.TimeoutError, Exception) as exc:  # noqa: BLE001 - the figure is then just absent
            log.info("%s: message %d interval request failed: %s", vl.state.label, msg_id, exc)
    vl.state.rate_requests += 1
    vl.fleet.event("rates_requested", sysid=vl.sysid, ok=ok)
    return ok


async def keep_rates(vl: "VehicleLink", rates: TelemetryRates) -> None:
    """Re-request telemetry rates when a connected vehicle is silent (reconnect / reboot)."""
    last_request = -math.inf
    was_connected = False
    while True:
        try:
            connected = await with_timeout(vl.system.is_connected(), CALL_S)
        except (asyncio.TimeoutError, Exception) as exc:  # noqa: BLE001 - logged, state kept
            log.info("%s: is_connected failed (%s)", vl.state.label, exc)
            connected = False
        vl.state.connected = connected
        now = loop_now()
        silent = now - vl.state.last_heard > SILENT_S
        if connected and ((not was_connected) or silent) and now - last_request > REQUEST_EVERY_S:
            last_request = now
            if not was_connected and vl.state.rate_requests:
                vl.fleet.event("reconnected", sysid=vl.sysid)
            await request_rates(vl, rates)
        was_connected = connected
        await asyncio.sleep(0.5)
