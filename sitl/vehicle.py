"""A simulated ArduCopter quadcopter speaking MAVLink 2 over UDP (one process per vehicle).

Faithful enough that the unchanged GCS (mavsdk 4.x) flies it as it would fly ArduCopter SITL:
identity, modes and parameters as ArduCopter's; no telemetry until streams are requested;
GUIDED position/velocity targets with ArduCopter's type masks, ignored outside GUIDED; BRAKE,
LOITER, RTL, LAND; GCS failsafe counting only heartbeats from the configured GCS system id;
GUID_TIMEOUT; battery drain; seeded wind, gusts and GPS error; scheduled and on-demand faults.

Frames: the vehicle's local frame is NED about its home (its EKF origin), as ArduPilot's, with
ArduPilot's flat-earth latitude/longitude scaling.  Units: metres, m/s, seconds.

Run: ``python -m sitl.vehicle --sysid 1 --home LAT,LON,ALT,HDG --gcs-port 14551 ...``
"""

from __future__ import annotations

import argparse
import math
import os
import random
import select
import socket
import sys
import time
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from .faults import Fault, FaultSpecError, parse_fault  # noqa: E402
from .params import INT8, REAL32, default_params, gcs_sysid_param  # noqa: E402

# ArduCopter mode numbers
STABILIZE, ACRO, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, CIRCLE, LAND, POSHOLD, BRAKE, SMART_RTL = (
    0, 1, 2, 3, 4, 5, 6, 7, 9, 16, 17, 21)
MODE_NAMES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
              7: "CIRCLE", 9: "LAND", 16: "POSHOLD", 17: "BRAKE", 21: "SMART_RTL"}
ARMABLE = {STABILIZE, ALT_HOLD, GUIDED, LOITER, POSHOLD, ACRO}
G = 9.80665
_DEBUG = bool(os.environ.get("SITL_DEBUG"))
LATLON_TO_M = 0.011131884502145034  # ArduPilot: metres per 1e-7 degree of latitude
SHAPE_TAU_S = 0.1  # s: how fast the shaped reference's velocity follows its demand (_shaped_reference)
REF_P = 0.5         # 1/s: position gain of the reference's square-root controller (PSC_POSXY_P)
TRACK_P = 1.0       # 1/s: how hard the vehicle tracks the shaped reference
ACCEL_FF_S = 0.3    # s: the reference acceleration fed forward into the velocity demand


def sqrt_controller(error: float, p: float, accel: float) -> float:
    """ArduPilot's sqrt_controller: linear (p x error) near the target, the square-root law that
    brakes at ``accel`` farther out.  Non-negative for a non-negative error (m -> m/s)."""
    if accel <= 0 or p <= 0:
        return p * error
    linear = accel / (p * p)
    if error > linear:
        return math.sqrt(2.0 * accel * (error - linear / 2.0))
    return p * error

# type masks (yaw / yaw-rate bits removed) that ArduCopter accepts
MASK_POS, MASK_VEL, MASK_POSVEL, MASK_PVA = 0x1F8, 0x1C7, 0x1C0, 0x000
YAW_BITS = 0xC00
FORCE_BIT = 0x200

# message groups of the legacy REQUEST_DATA_STREAM ids
STREAM_GROUPS = {
    2: ("SYS_STATUS", "GPS_RAW_INT", "EXTENDED_SYS_STATE", "BATTERY_STATUS"),
    6: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    10: ("ATTITUDE",),
    11: ("VFR_HUD",),
    12: ("BATTERY_STATUS", "SYSTEM_TIME", "EKF_STATUS_REPORT"),
}
STREAM_GROUPS[0] = tuple(sorted({m for g in STREAM_GROUPS.values() for m in g}))
TELEMETRY = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in (
    "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "VFR_HUD", "SYS_STATUS", "BATTERY_STATUS",
    "GPS_RAW_INT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "EXTENDED_SYS_STATE", "SYSTEM_TIME", "EKF_STATUS_REPORT")}
TELEMETRY_BY_ID = {v: k for k, v in TELEMETRY.items()}


@dataclass
class Home:
    lat: float
    lon: float
    alt: float  # AMSL m
    heading: float = 0.0


class _Writer:
    """File-like sink pymavlink writes packed messages into; applies link faults."""

    def __init__(self, vehicle: "SimVehicle"):
        self.v = vehicle

    def write(self, buf: bytes) -> None:
        self.v._send_raw(bytes(buf))


class SimVehicle:
    """One simulated ArduCopter.  Call :meth:`step` at the physics rate; it does I/O too."""

    def __init__(self, *, sysid: int, home: Home, gcs_addr: tuple[str, int], firmware: str = "4x",
                 gcs_sysid: int = 255, ready_delay: float = 2.0, seed: int = 0, wind: tuple[float, float] = (0.0, 0.0),
                 gps_noise: float = 0.15, control_port: int | None = None, truth_log: str | None = None,
                 faults: list[Fault] | None = None, speedup: float = 1.0):
        self.sysid, self.home, self.firmware = sysid, home, firmware
        self.gcs_addr = gcs_addr
        self.rng = random.Random(seed)
        self.params = default_params(firmware, sysid, gcs_sysid)
        self.ready_delay = ready_delay
        self.base_wind = wind  # (speed m/s, toward-direction deg)
        self.gps_noise_sigma = gps_noise
        self.speedup = speedup
        self.mav = mavlink.MAVLink(_Writer(self), srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.in_mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.in_mav.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.ctrl = None
        if control_port is not None:
            self.ctrl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.ctrl.bind(("127.0.0.1", control_port))
            self.ctrl.setblocking(False)
        self.truth = open(truth_log, "w", buffering=1) if truth_log else None
        if self.truth:
            self.truth.write("t,north,east,down,vn,ve,vd,lat,lon,alt,mode,armed,landed\n")
        self.pending_faults = sorted(faults or [], key=lambda f: f.at_s)
        self.t0 = self.clock()
        self._reset_state()

    # ---------------------------------------------------------------- time and state
    def clock(self) -> float:
        return time.monotonic() * self.speedup

    def now(self) -> float:
        """Seconds since this process booted the simulated firmware."""
        return self.clock() - self.t0

    def _reset_state(self) -> None:
        self.boot = self.clock()
        self.pos = [0.0, 0.0, 0.0]       # NED about home, m (truth)
        self.vel = [0.0, 0.0, 0.0]
        self.acc_cmd = [0.0, 0.0, 0.0]   # lagged commanded acceleration
        self.vel_int = [0.0, 0.0, 0.0]   # velocity-controller integrator
        self.yaw = math.radians(self.home.heading)
        self.mode = STABILIZE
        self.armed = False
        self.landed = True
        self.crashed = False
        self.motor_failed = False
        self.takeoff_alt: float | None = None
        self.target_pos: list[float] | None = None
        self.target_vel = [0.0, 0.0, 0.0]
        self.target_kind = None
        self.target_time = 0.0
        self.rtl_stage = None
        self._rtl_alt: float | None = None
        self.land_touch_time = None
        self.armed_idle_since = None
        self.intervals: dict[int, float] = {}   # msg id -> interval s (streams off until asked)
        self.next_send: dict[int, float] = {}
        self.last_hb = -1.0
        self.last_gcs_hb: float | None = None
        self.gcs_failsafe = False
        self.ekf_failsafe = False
        self.batt_mah = 0.0
        self.batt_override_pct: float | None = None
        self.batt_warned = set()
        self.link_down_until = 0.0
        self.loss_pct, self.loss_until = 0.0, 0.0
        self.latency_s, self.latency_until = 0.0, 0.0
        self.out_queue: list[tuple[float, bytes]] = []
        self.gps_lost_until = 0.0
        self.gust = None  # (vn, ve, until)
        self.gps_err = [0.0, 0.0, 0.0]
        self.wind_turb = [0.0, 0.0]
        self.last_truth = -1.0
        self.ready_announced = False
        self.detached_at: float | None = None  # set by the control command ``detach``
        self._ref: dict | None = None  # shaped horizontal reference (p, v, a) the position controller tracks

    def param(self, name: str) -> float:
        return self.params[name][0]

    @property
    def ready(self) -> bool:
        """GPS 3-D fix, EKF using GPS, home set (after the boot delay, and no GPS loss)."""
        return self.now() - (self.boot - self.t0) >= self.ready_delay and not self.gps_lost

    @property
    def gps_lost(self) -> bool:
        return self.now() < self.gps_lost_until

    # ---------------------------------------------------------------- I/O
    def _send_raw(self, buf: bytes) -> None:
        now = self.now()
        if now < self.link_down_until:
            return
        if now < self.loss_until and self.rng.random() * 100 < self.loss_pct:
            return
        if now < self.latency_until and self.latency_s > 0:
            self.out_queue.append((now + self.latency_s, buf))
            return
        self._sendto(buf)

    def _sendto(self, buf: bytes) -> None:
        try:
            self.sock.sendto(buf, self.gcs_addr)
        except OSError:
            pass  # nobody listening yet (ICMP port unreachable): UDP is fire-and-forget

    def _flush_queue(self) -> None:
        if not self.out_queue:
            return
        now = self.now()
        due = [b for t, b in self.out_queue if t <= now]
        self.out_queue = [(t, b) for t, b in self.out_queue if t > now]
        for b in due:
            self._sendto(b)

    def statustext(self, text: str, severity: int = 6) -> None:
        self.mav.statustext_send(severity, text.encode()[:50])

    def _receive(self) -> None:
        while True:
            try:
                data, _addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            now = self.now()
            if now < self.link_down_until:
                continue
            if now < self.loss_until and self.rng.random() * 100 < self.loss_pct:
                continue
            try:
                msgs = self.in_mav.parse_buffer(data) or []
            except mavlink.MAVError:
                continue
            for m in msgs:
                try:
                    self._handle(m)
                except Exception as exc:  # a bad message must not bring the vehicle down
                    print(f"[sim {self.sysid}] error handling {m.get_type()}: {exc!r}", file=sys.stderr, flush=True)
        if self.ctrl is not None:
            while True:
                try:
                    data, addr = self.ctrl.recvfrom(4096)
                except (BlockingIOError, InterruptedError, OSError):
                    break
                reply = self._control(data.decode(errors="replace").strip())
                try:
                    self.ctrl.sendto(reply.encode(), addr)
                except OSError:
                    pass

    def _control(self, line: str) -> str:
        """Control socket: ``inject SPEC`` (T relative to now), ``state``, ``stats``, ``ping`` or
        ``detach`` (outlive the launcher until landed and disarmed, as a real aircraft would)."""
        if line == "ping":
            return "pong"
        if line == "detach":
            if self.detached_at is None:
                self.detached_at = self.now()
                _quiet_stdio()  # the launcher that reads our output is about to go
            return f"ok detached armed={int(self.armed)}"
        if line == "stats":
            wall = time.monotonic() - self._run_started if getattr(self, "_run_started", None) else 0.0
            return f"steps={self._steps} sim_s={self._sim_s:.3f} wall_s={wall:.3f}"
        if line == "state":
            return (f"mode={MODE_NAMES.get(self.mode, self.mode)} armed={int(self.armed)} landed={int(self.landed)} "
                    f"n={self.pos[0]:.3f} e={self.pos[1]:.3f} d={self.pos[2]:.3f}")
        if line.startswith("inject "):
            try:
                f = parse_fault(line[7:])
            except FaultSpecError as exc:
                return f"error {exc}"
            self.pending_faults.append(Fault(f.kind, f.sysid, self.now() + f.at_s, f.duration_s, f.params))
            self.pending_faults.sort(key=lambda x: x.at_s)
            return f"ok {f.to_spec()}"
        return f"error unknown control command {line!r}"

    # ---------------------------------------------------------------- MAVLink handlers
    def _ack(self, cmd: int, result: int) -> None:
        self.mav.command_ack_send(cmd, result)

    def _handle(self, m) -> None:
        t = m.get_type()
        if _DEBUG and t != "HEARTBEAT":
            print(f"[sim {self.sysid}] <- {m}", file=sys.stderr, flush=True)
        if t == "HEARTBEAT":
            if m.get_srcSystem() == int(self.param(gcs_sysid_param(self.firmware))):
                self.last_gcs_hb = self.now()
                if self.gcs_failsafe:
                    self.gcs_failsafe = False
                    self.statustext("GCS Failsafe Cleared")
            return
        tgt = getattr(m, "target_system", None)
        if tgt not in (None, 0, self.sysid):
            return
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            p = [m.param1, m.param2, m.param3, m.param4]
            p += [m.param5, m.param6, m.param7] if t == "COMMAND_LONG" else [m.x, m.y, m.z]
            self._command(m.command, p)
        elif t == "SET_MODE":
            self._set_mode(int(m.custom_mode))
        elif t == "PARAM_REQUEST_LIST":
            names = sorted(self.params)
            for i, n in enumerate(names):
                self._param_value(n, i, len(names))
        elif t == "PARAM_REQUEST_READ":
            names = sorted(self.params)
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            name = name.rstrip("\x00")
            if m.param_index >= 0 and not name:
                if m.param_index < len(names):
                    self._param_value(names[m.param_index], m.param_index, len(names))
            elif name in self.params:
                self._param_value(name, names.index(name), len(names))
            # unknown names are never answered, as ArduPilot
        elif t == "PARAM_SET":
            name = (m.param_id if isinstance(m.param_id, str) else m.param_id.decode()).rstrip("\x00")
            if name in self.params:
                kind = self.params[name][1]
                value = float(m.param_value) if kind == REAL32 else float(round(m.param_value))
                self.params[name] = (value, kind)
                names = sorted(self.params)
                self._param_value(name, names.index(name), len(names))
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._set_target_local(m)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            self._set_target_global(m)
        elif t == "TIMESYNC":
            if m.tc1 == 0:
                self.mav.timesync_send(int(time.monotonic() * 1e9), m.ts1)
        elif t == "REQUEST_DATA_STREAM":
            names = STREAM_GROUPS.get(m.req_stream_id, ())
            for n in names:
                mid = TELEMETRY[n]
                if m.start_stop and m.req_message_rate > 0:
                    self.intervals[mid] = 1.0 / m.req_message_rate
                else:
                    self.intervals.pop(mid, None)

    def _param_value(self, name: str, index: int, count: int) -> None:
        value, kind = self.params[name]
        self.mav.param_value_send(name.encode(), float(value), kind, count, index)

    def _command(self, cmd: int, p: list[float]) -> None:
        M = mavlink
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                self._ack(cmd, self._arm(force=int(p[1]) == 21196))
            else:
                if self.landed or int(p[1]) == 21196:
                    self.armed = False
                    self.statustext("Disarming motors")
                    self._ack(cmd, M.MAV_RESULT_ACCEPTED)
                else:
                    self._ack(cmd, M.MAV_RESULT_FAILED)
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            if not self.armed or self.mode != GUIDED or not self.landed:
                self._ack(cmd, M.MAV_RESULT_FAILED)
            else:
                alt = max(float(p[6]), 1.0)
                self.takeoff_alt = alt
                self.landed = False
                self.target_pos = [self.pos[0], self.pos[1], -alt]
                self.target_vel = [0.0, 0.0, 0.0]
                self.target_kind = "takeoff"
                self.target_time = self.now()
                self._ack(cmd, M.MAV_RESULT_ACCEPTED)
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            ok = self._set_mode(int(p[1]))
            self._ack(cmd, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED)
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._ack(cmd, M.MAV_RESULT_ACCEPTED if self._set_mode(RTL) else M.MAV_RESULT_FAILED)
        elif cmd == M.MAV_CMD_NAV_LAND:
            self._ack(cmd, M.MAV_RESULT_ACCEPTED if self._set_mode(LAND) else M.MAV_RESULT_FAILED)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, interval = int(p[0]), float(p[1])
            if mid not in TELEMETRY_BY_ID:
                self._ack(cmd, M.MAV_RESULT_DENIED if mid else M.MAV_RESULT_FAILED)
                return
            if interval < 0:
                self.intervals.pop(mid, None)
            elif interval == 0:
                self.intervals[mid] = 0.25  # "default rate"
            else:
                self.intervals[mid] = max(interval / 1e6, 0.02)
            self.next_send[mid] = self.now()
            self._ack(cmd, M.MAV_RESULT_ACCEPTED)
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0])
            if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._ack(cmd, M.MAV_RESULT_ACCEPTED)
                self._autopilot_version()
            elif mid in TELEMETRY_BY_ID:
                if mid in (TELEMETRY["HOME_POSITION"], TELEMETRY["GPS_GLOBAL_ORIGIN"]) and not self.ready:
                    self._ack(cmd, M.MAV_RESULT_FAILED)
                    return
                self._ack(cmd, M.MAV_RESULT_ACCEPTED)
                self._send_telemetry(TELEMETRY_BY_ID[mid])
            else:
                self._ack(cmd, M.MAV_RESULT_UNSUPPORTED)
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(cmd, M.MAV_RESULT_ACCEPTED)
            self._autopilot_version()
        elif cmd == M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if self.armed:
                self._ack(cmd, M.MAV_RESULT_FAILED)
            else:
                self._ack(cmd, M.MAV_RESULT_ACCEPTED)
                self._reboot()
        elif cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            self._ack(cmd, M.MAV_RESULT_ACCEPTED)
        else:
            self._ack(cmd, M.MAV_RESULT_UNSUPPORTED)

    def _reboot(self) -> None:
        params = self.params
        self._reset_state()
        self.params = params  # stored parameters survive; stream requests do not
        self.statustext("Rebooting")

    def _autopilot_version(self) -> None:
        M = mavlink
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        version = (3 << 24) | (3 << 16) | (0 << 8) | 255 if self.firmware == "solo" else (4 << 24) | (7 << 16) | (0 << 8) | 0
        self.mav.autopilot_version_send(caps, version, 0, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8, 0x1209, 0x5740,
                                        0x5349_4D00 + self.sysid, b"\0" * 18)

    def _arm(self, force: bool) -> int:
        M = mavlink
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not force:
            if not self.ready:
                self.statustext("PreArm: GPS 1: Bad fix" if self.gps_lost else "PreArm: EKF attitude is bad", 3)
                return M.MAV_RESULT_FAILED
            if self.mode not in ARMABLE:
                self.statustext(f"Arm: Mode not armable", 3)
                return M.MAV_RESULT_FAILED
            if self.crashed or self.motor_failed:
                self.statustext("PreArm: Motors: check failed", 3)
                return M.MAV_RESULT_FAILED
        self.armed = True
        self.armed_idle_since = self.now()
        self.statustext("Arming motors")
        return M.MAV_RESULT_ACCEPTED

    def _set_mode(self, mode: int) -> bool:
        if mode not in MODE_NAMES or mode in (AUTO, CIRCLE, ACRO):
            return False
        if mode in (GUIDED, LOITER, RTL, BRAKE, POSHOLD, SMART_RTL) and not self.ready and self.armed:
            return False
        if mode == SMART_RTL:
            mode = RTL
        self.mode = mode
        if mode in (LOITER, BRAKE, POSHOLD):
            # stop where braking ends: target = current position, zero velocity
            self.target_pos = list(self.pos)
            self.target_vel = [0.0, 0.0, 0.0]
            self.target_kind = "hold"
        elif mode == GUIDED:
            if self.target_pos is None or self.landed:
                self.target_pos = list(self.pos)
            self.target_vel = [0.0, 0.0, 0.0]
            self.target_kind = "hold"
        elif mode == RTL:
            self.rtl_stage = "climb"
            self._rtl_alt = None  # return altitude fixed afresh by each RTL
        self.statustext(f"Mode {MODE_NAMES[mode]}")
        return True

    def _accept_target(self, mask: int) -> str | None:
        mask &= ~(YAW_BITS | FORCE_BIT)
        return {MASK_POS: "pos", MASK_VEL: "vel", MASK_POSVEL: "posvel", MASK_PVA: "pva"}.get(mask)

    def _set_target_local(self, m) -> None:
        if self.mode != GUIDED or self.landed and self.takeoff_alt is None:
            return  # ignored outside GUIDED (and on the ground: take off first)
        kind = self._accept_target(m.type_mask)
        if kind is None or m.coordinate_frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED):
            return
        off = m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED
        pos = [m.x, m.y, m.z]
        if off:
            pos = [self.pos[i] + pos[i] for i in range(3)]
        self._apply_target(kind, pos, [m.vx, m.vy, m.vz])

    def _set_target_global(self, m) -> None:
        if self.mode != GUIDED or self.landed and self.takeoff_alt is None:
            return
        kind = self._accept_target(m.type_mask)
        F = mavlink
        if kind is None or m.coordinate_frame not in (F.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, F.MAV_FRAME_GLOBAL_INT,
                                                       F.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            return
        n, e = self.geo_to_ne(m.lat_int / 1e7, m.lon_int / 1e7)
        alt = m.alt if m.coordinate_frame != F.MAV_FRAME_GLOBAL_INT else m.alt - self.home.alt
        self._apply_target(kind, [n, e, -alt], [m.vx, m.vy, m.vz])

    def _apply_target(self, kind: str, pos: list[float], vel: list[float]) -> None:
        if kind == "vel":
            self.target_pos = None
        else:
            self.target_pos = [float(v) for v in pos]
        self.target_vel = [float(v) for v in vel] if kind != "pos" else [0.0, 0.0, 0.0]
        self.target_kind = kind
        self.target_time = self.now()

    # ---------------------------------------------------------------- geodesy (ArduPilot flat earth)
    def ne_to_geo(self, n: float, e: float) -> tuple[float, float]:
        lat = self.home.lat + n / (LATLON_TO_M * 1e7)
        scale = max(math.cos(math.radians((self.home.lat + lat) / 2)), 0.01)
        return lat, self.home.lon + e / (LATLON_TO_M * 1e7 * scale)

    def geo_to_ne(self, lat: float, lon: float) -> tuple[float, float]:
        scale = max(math.cos(math.radians((self.home.lat + lat) / 2)), 0.01)
        return (lat - self.home.lat) * LATLON_TO_M * 1e7, (lon - self.home.lon) * LATLON_TO_M * 1e7 * scale

    # ---------------------------------------------------------------- faults
    def _apply_due_faults(self) -> None:
        now = self.now()
        while self.pending_faults and self.pending_faults[0].at_s <= now:
            f = self.pending_faults.pop(0)
            self.apply_fault(f)

    def apply_fault(self, f: Fault) -> None:
        now = self.now()
        until = now + (f.duration_s or 0.0)
        k = f.kind
        if k == "link-drop":
            self.link_down_until = until
        elif k == "packet-loss":
            self.loss_pct, self.loss_until = float(f.params["pct"]), until
        elif k == "latency":
            self.latency_s, self.latency_until = float(f.params["ms"]) / 1000.0, until
        elif k == "gps-loss":
            self.gps_lost_until = until
            self.statustext("GPS 1: lost fix", 2)
        elif k == "mode-change":
            mode = {v: kk for kk, v in MODE_NAMES.items()}.get(str(f.params["mode"]).upper(), LOITER)
            self._set_mode(mode)
        elif k == "low-battery":
            self.batt_override_pct = float(f.params["pct"])
        elif k == "motor-failure":
            self.motor_failed = True
            self.statustext("Motor 1 failure", 1)
        elif k == "gust":
            d = math.radians(float(f.params["dir"]))
            mps = float(f.params["mps"])
            self.gust = (mps * math.cos(d), mps * math.sin(d), until)

    # ---------------------------------------------------------------- physics and flight modes
    def _wind(self, dt: float) -> tuple[float, float]:
        sp, d = self.base_wind
        wn, we = sp * math.cos(math.radians(d)), sp * math.sin(math.radians(d))
        tau, sig = 3.0, 0.25 * sp
        for i in range(2):
            self.wind_turb[i] += (-self.wind_turb[i] / tau) * dt + sig * math.sqrt(2 * dt / tau) * self.rng.gauss(0, 1)
        wn, we = wn + self.wind_turb[0], we + self.wind_turb[1]
        if self.gust and self.now() < self.gust[2]:
            wn, we = wn + self.gust[0], we + self.gust[1]
        return wn, we

    def _update_gps_error(self, dt: float) -> None:
        tau, sig = 10.0, self.gps_noise_sigma
        for i in range(3):
            s = sig * (1.5 if i == 2 else 1.0)
            self.gps_err[i] += (-self.gps_err[i] / tau) * dt + s * math.sqrt(2 * dt / tau) * self.rng.gauss(0, 1)

    def estimate(self) -> tuple[list[float], list[float]]:
        """What the EKF believes: truth plus a slowly wandering GPS error (m, m/s, NED)."""
        return [self.pos[i] + self.gps_err[i] for i in range(3)], list(self.vel)

    def _mode_targets(self, now: float, dt: float) -> tuple[list[float] | None, list[float], float]:
        """Position and velocity target (NED) for the current mode, and the max horizontal speed."""
        wp_speed = self.param("WPNAV_SPEED") / 100.0
        if self.mode == GUIDED:
            if self.target_kind in ("posvel", "pva", "vel") and now - self.target_time > self.param("GUID_TIMEOUT"):
                self.target_vel = [0.0, 0.0, 0.0]
                if self.target_pos is None:
                    self.target_pos = list(self.estimate()[0])
            if self.target_pos is not None and self.target_kind in ("posvel", "pva"):
                for i in range(3):
                    self.target_pos[i] += self.target_vel[i] * dt  # the target moves with its velocity
            if self.target_kind == "takeoff" and self.takeoff_alt is not None and -self.pos[2] >= self.takeoff_alt - 0.1:
                self.target_kind = "hold"
            return self.target_pos, self.target_vel, wp_speed
        if self.mode in (LOITER, BRAKE, POSHOLD):
            return self.target_pos, [0.0, 0.0, 0.0], wp_speed
        if self.mode == RTL:
            est = self.estimate()[0]
            rtl_alt = max(self.param("RTL_ALT") / 100.0, -est[2])
            speed = self.param("RTL_SPEED") / 100.0 or wp_speed
            if self.rtl_stage == "climb":
                if -est[2] >= rtl_alt - 0.2:
                    self.rtl_stage = "return"
                return [est[0], est[1], -rtl_alt], [0, 0, 0], speed
            if self.rtl_stage == "return":
                if self._rtl_alt is None:
                    self._rtl_alt = rtl_alt
                if math.hypot(est[0], est[1]) < 0.5:
                    self.rtl_stage = "land"
                return [0.0, 0.0, -self._rtl_alt], [0, 0, 0], speed
            return None, [0, 0, 0], speed
        return None, [0, 0, 0], wp_speed

    def _physics(self, now: float, dt: float) -> None:
        self._update_gps_error(dt)
        wn, we = self._wind(dt)
        if self.motor_failed and not self.landed:
            # no thrust to speak of: it falls, tumbling with the wind
            acc = [0.5 * (wn - self.vel[0]), 0.5 * (we - self.vel[1]), G * 0.9 - 0.2 * self.vel[2]]
            self._integrate(acc, dt)
            return
        if not self.armed or self.landed and self.target_kind != "takeoff":
            self.vel = [0.0, 0.0, 0.0]
            self.pos[2] = 0.0
            return
        landing = self.mode == LAND or (self.mode == RTL and self.rtl_stage == "land") or self.ekf_failsafe
        tpos, tvel, vmax = self._mode_targets(now, dt)
        est_p, est_v = self.estimate()
        if self.gps_lost:
            est_p = list(self.pos)  # (dead reckoning: no position hold; see LAND below)
        kp, kv, ki = 1.0, 2.0, 0.5
        v_cmd = list(tvel)
        if landing:
            v_cmd = [0.0, 0.0, 0.0]
            if not self.gps_lost:
                hold = getattr(self, "_land_xy", None) or (est_p[0], est_p[1])
                self._land_xy = hold
                v_cmd[0] = kp * (hold[0] - est_p[0])
                v_cmd[1] = kp * (hold[1] - est_p[1])
            alt = -est_p[2]
            high = self.param("LAND_SPEED_HIGH") / 100.0 or self.param("WPNAV_SPEED_DN") / 100.0
            v_cmd[2] = self.param("LAND_SPEED") / 100.0 if alt < 10.0 else high
        elif tpos is not None:
            for i in range(3):
                v_cmd[i] = tvel[i] + kp * (tpos[i] - est_p[i])
        else:
            v_cmd = [0.0, 0.0, 0.0] if self.mode not in (GUIDED,) else list(tvel)
        if not landing:
            self._land_xy = None
        h = math.hypot(v_cmd[0], v_cmd[1])
        hmax = max(vmax, math.hypot(tvel[0], tvel[1]))
        if h > hmax:
            v_cmd[0] *= hmax / h
            v_cmd[1] *= hmax / h
        if not landing and tpos is not None:
            v_cmd[0], v_cmd[1] = self._shaped_reference(tpos, tvel, est_p, est_v, hmax, dt)
        else:
            self._ref = None
        up, dn = self.param("WPNAV_SPEED_UP") / 100.0, self.param("WPNAV_SPEED_DN") / 100.0
        v_cmd[2] = min(max(v_cmd[2], -max(up, -tvel[2])), max(dn, tvel[2], self.param("LAND_SPEED") / 100.0 if landing else 0))
        a_tilt = G * math.tan(math.radians(self.param("ANGLE_MAX") / 100.0))
        a = [0.0, 0.0, 0.0]
        for i in range(3):
            err = v_cmd[i] - est_v[i]
            self.vel_int[i] = max(-4.0, min(4.0, self.vel_int[i] + ki * err * dt))
            a[i] = (kv if i < 2 else 3.0) * err + self.vel_int[i]
        ah = math.hypot(a[0], a[1])
        if ah > a_tilt:
            a[0] *= a_tilt / ah
            a[1] *= a_tilt / ah
        a[2] = max(-0.6 * G, min(0.6 * G, a[2]))
        # attitude/thrust response lag (about 0.15 s), then drag against the air mass
        lag = min(1.0, dt / 0.15)
        for i in range(3):
            self.acc_cmd[i] += (a[i] - self.acc_cmd[i]) * lag
        drag = 0.5
        acc = [self.acc_cmd[0] + drag * (wn - self.vel[0]), self.acc_cmd[1] + drag * (we - self.vel[1]),
               self.acc_cmd[2] - 0.2 * self.vel[2]]
        # the controller compensates the still-air drag of its own motion
        acc[0] += drag * self.vel[0] * 0.9
        acc[1] += drag * self.vel[1] * 0.9
        self._integrate(acc, dt)
        if math.hypot(self.vel[0], self.vel[1]) > 0.2:
            self.yaw = math.atan2(self.vel[1], self.vel[0]) if self.mode != GUIDED else self.yaw

    def _shaped_reference(self, tpos, tvel, est_p, est_v, vmax: float, dt: float) -> tuple[float, float]:
        """ArduCopter's position controller, horizontally: the target is not tracked directly but
        through a shaped reference that moves toward it with at most WPNAV_ACCEL and PSC_JERK_XY
        (a square-root controller on the position error, so it decelerates into a stopped target),
        and the vehicle tracks that reference.  A target that stops dead (a GUIDED setpoint timing
        out) is therefore braked for as the firmware brakes: the vehicle overshoots and comes back.
        Calibrated against ArduCopter 4.7 SITL: pos+vel setpoints at 3 m/s, then silence with
        GUID_TIMEOUT 2 s: it stopped 2.8 m beyond where its target stopped, and came back to it.
        Returns the horizontal velocity demand (m/s, NED)."""
        a_max = self.param("WPNAV_ACCEL") / 100.0
        j_max = self.param("PSC_JERK_XY")
        if self._ref is None:
            self._ref = {"p": [est_p[0], est_p[1]], "v": [est_v[0], est_v[1]], "a": [0.0, 0.0]}
        ref = self._ref
        e = (tpos[0] - ref["p"][0], tpos[1] - ref["p"][1])
        en = math.hypot(*e)
        corr = sqrt_controller(en, REF_P, a_max)
        v_want = [tvel[0] + (corr * e[0] / en if en > 1e-9 else 0.0), tvel[1] + (corr * e[1] / en if en > 1e-9 else 0.0)]
        vn = math.hypot(*v_want)
        if vn > vmax:
            v_want = [v_want[0] * vmax / vn, v_want[1] * vmax / vn]
        want = [(v_want[i] - ref["v"][i]) / SHAPE_TAU_S for i in range(2)]
        wn = math.hypot(*want)
        if wn > a_max:
            want = [w * a_max / wn for w in want]
        da = [want[i] - ref["a"][i] for i in range(2)]
        dn = math.hypot(*da)
        if dn > j_max * dt:
            da = [d * j_max * dt / dn for d in da]
        for i in range(2):
            ref["a"][i] += da[i]
            ref["v"][i] += ref["a"][i] * dt
            ref["p"][i] += ref["v"][i] * dt
        # the reference's acceleration is fed forward over the vehicle's own response lag, as
        # ArduCopter feeds its shaped acceleration forward to the attitude controller
        return tuple(ref["v"][i] + ref["a"][i] * ACCEL_FF_S + TRACK_P * (ref["p"][i] - est_p[i]) for i in range(2))

    def _integrate(self, acc: list[float], dt: float) -> None:
        for i in range(3):
            self.vel[i] += acc[i] * dt
            self.pos[i] += self.vel[i] * dt
        self._last_acc = acc
        if self.pos[2] >= 0.0:  # at or below ground level
            impact = self.vel[2]
            self.pos[2] = 0.0
            if not self.landed and self.vel[2] >= 0:
                self.vel = [0.0, 0.0, 0.0]
                self.landed = True
                self.takeoff_alt = None
                self.land_touch_time = self.now()
                if self.motor_failed or impact > 3.0:
                    self.crashed = True
                    self.armed = False
                    self.statustext("Crash: Disarming", 2)

    def _housekeeping(self, now: float, dt: float) -> None:
        # take-off finished -> flying; touchdown in LAND/RTL -> disarm after a short delay
        if self.landed and self.armed:
            if self.land_touch_time is not None and self.mode in (LAND, RTL) and now - self.land_touch_time > 1.0:
                self.armed = False
                self.statustext("Disarming motors")
                self.land_touch_time = None
                if self.mode == RTL:
                    self.mode = LAND  # ArduCopter stays in LAND after an RTL's touchdown
            elif self.armed_idle_since is not None and self.target_kind != "takeoff" \
                    and now - self.armed_idle_since > self.param("DISARM_DELAY") > 0:
                self.armed = False
                self.statustext("Disarming motors")
        if not self.landed:
            self.armed_idle_since = now
        # GCS failsafe: only heartbeats from the configured GCS sysid count; inactive until seen
        fs = int(self.param("FS_GCS_ENABLE"))
        if (fs and self.armed and not self.landed and self.last_gcs_hb is not None and not self.gcs_failsafe
                and now - self.last_gcs_hb > self.param("FS_GCS_TIMEOUT")):
            self.gcs_failsafe = True
            self.statustext("GCS Failsafe", 2)
            self._set_mode(LAND if fs in (4, 5) else RTL)
        # EKF failsafe on GPS loss: LAND (FS_EKF_ACTION 1)
        if self.gps_lost and self.armed and not self.landed and not self.ekf_failsafe and int(self.param("FS_EKF_ACTION")):
            self.ekf_failsafe = True
            self.statustext("EKF Failsafe", 2)
            self._set_mode(LAND)
        if not self.gps_lost and self.ekf_failsafe and self.landed:
            self.ekf_failsafe = False
        # battery: about 18 A hovering, 2 A idle
        current = 18.0 if self.armed and not self.landed else (2.0 if self.armed else 0.5)
        self.batt_mah += current * dt / 3.6
        pct = self.battery_pct()
        for level, act_param, text in ((25.0, "BATT_FS_LOW_ACT", "Battery 1 is low"),
                                       (10.0, "BATT_FS_CRT_ACT", "Battery 1 is critical")):
            if pct <= level and level not in self.batt_warned:
                self.batt_warned.add(level)
                self.statustext(text, 2)
                act = int(self.param(act_param))
                if act and self.armed and not self.landed:
                    self._set_mode({1: LAND, 2: RTL}.get(act, LAND))

    def battery_pct(self) -> float:
        if self.batt_override_pct is not None:
            return self.batt_override_pct
        cap = max(self.param("BATT_CAPACITY"), 1.0)
        return max(0.0, 100.0 * (1.0 - self.batt_mah / cap))

    def battery_voltage(self) -> float:
        return 13.0 + 3.8 * self.battery_pct() / 100.0  # 4S LiPo, 13.0 V empty .. 16.8 V full

    # ---------------------------------------------------------------- telemetry
    def _landed_state(self) -> int:
        if self.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.target_kind == "takeoff":
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.mode == LAND or (self.mode == RTL and self.rtl_stage == "land"):
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def _heartbeat(self) -> None:
        M = mavlink
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode == GUIDED:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        if self.crashed:
            status = M.MAV_STATE_CRITICAL
        self.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, status)

    def _send_telemetry(self, name: str) -> None:
        M = mavlink
        ms = int(self.now() * 1000) & 0xFFFFFFFF
        est_p, est_v = self.estimate()
        lat, lon = self.ne_to_geo(est_p[0], est_p[1])
        alt_rel = -est_p[2]
        home = self.home
        if name == "GLOBAL_POSITION_INT":
            if not self.ready and not self.gps_lost:
                return
            hdg = int((math.degrees(self.yaw) % 360) * 100)
            self.mav.global_position_int_send(ms, int(lat * 1e7), int(lon * 1e7), int((home.alt + alt_rel) * 1000),
                                              int(alt_rel * 1000), int(est_v[0] * 100), int(est_v[1] * 100),
                                              int(est_v[2] * 100), hdg)
        elif name == "LOCAL_POSITION_NED":
            if not self.ready and not self.gps_lost:
                return
            self.mav.local_position_ned_send(ms, est_p[0], est_p[1], est_p[2], est_v[0], est_v[1], est_v[2])
        elif name == "ATTITUDE":
            a = getattr(self, "_last_acc", [0.0, 0.0, 0.0])
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            fwd, right = a[0] * c + a[1] * s, -a[0] * s + a[1] * c
            self.mav.attitude_send(ms, math.atan2(right, G), -math.atan2(fwd, G),
                                   math.atan2(math.sin(self.yaw), math.cos(self.yaw)), 0.0, 0.0, 0.0)
        elif name == "VFR_HUD":
            gs = math.hypot(est_v[0], est_v[1])
            self.mav.vfr_hud_send(gs, gs, int(math.degrees(self.yaw) % 360), 50 if self.armed else 0,
                                  home.alt + alt_rel, -est_v[2])
        elif name == "SYS_STATUS":
            S = M
            present = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL | S.MAV_SYS_STATUS_SENSOR_3D_MAG
                       | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | S.MAV_SYS_STATUS_SENSOR_GPS
                       | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                       | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                       | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                       | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_SENSOR_BATTERY | S.MAV_SYS_STATUS_PREARM_CHECK)
            health = present
            if not self.ready:
                health &= ~(S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_PREARM_CHECK)
            if self.motor_failed:
                health &= ~S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            pct = self.battery_pct()
            self.mav.sys_status_send(present, present, health, 200, int(self.battery_voltage() * 1000),
                                     1800 if self.armed else 50, int(pct), 0, 0, 0, 0, 0, 0)
        elif name == "BATTERY_STATUS":
            cells = [int(self.battery_voltage() / 4 * 1000)] * 4 + [65535] * 6
            self.mav.battery_status_send(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 3000, cells,
                                         1800 if self.armed else 50, int(self.batt_mah), -1, int(self.battery_pct()))
        elif name == "GPS_RAW_INT":
            fix, sats = (3, 14) if self.ready else ((1, 0) if self.gps_lost else (0, 0))
            tlat, tlon = self.ne_to_geo(self.pos[0], self.pos[1])
            self.mav.gps_raw_int_send(int(self.now() * 1e6), fix, int(tlat * 1e7), int(tlon * 1e7),
                                      int((home.alt - self.pos[2]) * 1000), 70 if fix == 3 else 9999,
                                      110 if fix == 3 else 9999, int(math.hypot(self.vel[0], self.vel[1]) * 100),
                                      int(math.degrees(math.atan2(self.vel[1], self.vel[0])) % 360 * 100), sats)
        elif name == "HOME_POSITION":
            if not self.ready:
                return
            self.mav.home_position_send(int(home.lat * 1e7), int(home.lon * 1e7), int(home.alt * 1000), 0, 0, 0,
                                        [1, 0, 0, 0], 0, 0, 0)
        elif name == "GPS_GLOBAL_ORIGIN":
            if not self.ready:
                return
            self.mav.gps_global_origin_send(int(home.lat * 1e7), int(home.lon * 1e7), int(home.alt * 1000))
        elif name == "EXTENDED_SYS_STATE":
            self.mav.extended_sys_state_send(M.MAV_VTOL_STATE_UNDEFINED, self._landed_state())
        elif name == "EKF_STATUS_REPORT":
            flags = M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT | M.EKF_POS_VERT_ABS
            if self.ready:
                flags |= (M.EKF_VELOCITY_HORIZ | M.EKF_POS_HORIZ_REL | M.EKF_POS_HORIZ_ABS | M.EKF_PRED_POS_HORIZ_REL
                          | M.EKF_PRED_POS_HORIZ_ABS | M.EKF_POS_VERT_AGL)
            var = 0.1 if self.ready else 1.5
            self.mav.ekf_status_report_send(flags, var, var, var, 0.05, 0.0)
        elif name == "SYSTEM_TIME":
            self.mav.system_time_send(int(time.time() * 1e6), ms)

    def _stream(self, now: float) -> None:
        if now - self.last_hb >= 1.0:
            self.last_hb = now
            self._heartbeat()
        for mid, interval in list(self.intervals.items()):
            due = self.next_send.get(mid, now)
            if now >= due:
                self._send_telemetry(TELEMETRY_BY_ID[mid])
                self.next_send[mid] = max(due + interval, now - interval)

    def _log_truth(self, now: float, force: bool = False) -> None:
        if self.truth is None or (now - self.last_truth < 0.1 and not force):
            return
        self.last_truth = now
        lat, lon = self.ne_to_geo(self.pos[0], self.pos[1])
        p, v = self.pos, self.vel
        self.truth.write(f"{time.time():.3f},{p[0]:.3f},{p[1]:.3f},{p[2]:.3f},{v[0]:.3f},{v[1]:.3f},{v[2]:.3f},"
                         f"{lat:.8f},{lon:.8f},{self.home.alt - p[2]:.3f},{MODE_NAMES.get(self.mode, self.mode)},"
                         f"{int(self.armed)},{int(self.landed)}\n")

    # ---------------------------------------------------------------- main loop
    _steps = 0
    _sim_s = 0.0

    def step(self, dt: float) -> None:
        self._steps += 1
        self._sim_s += dt
        now = self.now()
        self._receive()
        self._apply_due_faults()
        self._physics(now, dt)
        self._housekeeping(now, dt)
        self._flush_queue()
        self._stream(now)
        self._log_truth(now)

    def run(self, rate_hz: float = 50.0, announce=None) -> None:
        dt = 1.0 / rate_hz
        parent = os.getppid()
        next_t = self._run_started = time.monotonic()
        while True:
            self.step(dt * self.speedup)
            if announce and not self.ready_announced and self.ready:
                self.ready_announced = True
                announce()
            if self.detached_at is not None:
                # a detached vehicle ends once it is down, or after DETACHED_MAX_S whatever happens
                if (not self.armed and self.landed) or self.now() - self.detached_at > DETACHED_MAX_S:
                    return
            elif os.getppid() != parent:  # launcher gone: never outlive it
                return
            next_t += dt
            delay = next_t - time.monotonic()
            if delay > 0:
                select.select([self.sock] + ([self.ctrl] if self.ctrl else []), [], [], delay)
                # sleep out the rest of the tick so physics stays at its rate
                rest = next_t - time.monotonic()
                if rest > 0:
                    time.sleep(rest)
            else:
                next_t = time.monotonic()

    def close(self) -> None:
        self._log_truth(self.now(), force=True)  # the last state (e.g. the disarm that ended the run)
        self.sock.close()
        if self.ctrl:
            self.ctrl.close()
        if self.truth:
            self.truth.close()


DETACHED_MAX_S = 600.0  # s a detached vehicle lives at most (never an orphan for ever)


def _quiet_stdio() -> None:
    """Point stdout/stderr at /dev/null (the pipe to a launcher that is going away would break)."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
    except OSError:
        pass


def _die_with_parent() -> None:
    """Linux: get SIGTERM when the launching process dies (no orphaned vehicles, ever)."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.vehicle", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sysid", type=int, required=True)
    ap.add_argument("--home", required=True, help="LAT,LON,ALT,HEADING (deg, deg, m AMSL, deg)")
    ap.add_argument("--gcs-port", type=int, required=True, help="UDP port on 127.0.0.1 the GCS listens on")
    ap.add_argument("--gcs-host", default="127.0.0.1")
    ap.add_argument("--firmware", choices=("4x", "solo"), default="4x")
    ap.add_argument("--gcs-sysid", type=int, default=255, help="initial MAV_GCS_SYSID / SYSID_MYGCS")
    ap.add_argument("--ready-delay", type=float, default=5.0, help="s from boot to GPS/EKF ready (real: ~42 s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--wind", default="0,0", help="SPEED,TOWARD_DEG (m/s, deg)")
    ap.add_argument("--gps-noise", type=float, default=0.15, help="1-sigma GPS error, m")
    ap.add_argument("--control-port", type=int, default=None, help="UDP control socket on 127.0.0.1")
    ap.add_argument("--truth-log", default=None, help="CSV file of the true state at 10 Hz")
    ap.add_argument("--inject", action="append", default=[], help="fault spec (T from launch); repeatable")
    ap.add_argument("--param", action="append", default=[], help="NAME=VALUE parameter override; repeatable")
    args = ap.parse_args(argv)
    _die_with_parent()
    try:
        lat, lon, alt, hdg = (float(x) for x in args.home.split(","))
        ws, wd = (float(x) for x in args.wind.split(","))
        faults = [parse_fault(s) for s in args.inject]
    except (ValueError, FaultSpecError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    v = SimVehicle(sysid=args.sysid, home=Home(lat, lon, alt, hdg), gcs_addr=(args.gcs_host, args.gcs_port),
                   firmware=args.firmware, gcs_sysid=args.gcs_sysid, ready_delay=args.ready_delay, seed=args.seed,
                   wind=(ws, wd), gps_noise=args.gps_noise, control_port=args.control_port, truth_log=args.truth_log,
                   faults=[f for f in faults if f.sysid == args.sysid])
    for item in args.param:
        name, _, value = item.partition("=")
        if name not in v.params:
            print(f"error: unknown parameter {name!r}", file=sys.stderr)
            return 2
        v.params[name] = (float(value), v.params[name][1])
    print(f"vehicle {args.sysid} up: MAVLink to udp {args.gcs_host}:{args.gcs_port}", flush=True)

    import signal

    def _stop(*_):
        if v.detached_at is not None and v.armed:
            return  # detached and in the air: land on its own failsafe first (run() ends it then)
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, _stop)
    try:
        v.run(announce=lambda: print(f"vehicle {args.sysid} READY", flush=True))
    except (KeyboardInterrupt, SystemExit):
        pass
    finally:
        v.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
