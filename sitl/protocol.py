"""What the simulated ArduCopter does with the MAVLink it receives: commands (arm, take-off,
modes, message intervals, reboot), parameters, GUIDED position/velocity targets with
ArduCopter's type masks (ignored outside GUIDED), GPS_RTCM_DATA corrections for the GNSS
receiver, and the launcher's control socket.  A mixin of :class:`sitl.vehicle.SimVehicle`, whose
state it reads and sets; frames NED about home, metres, m/s."""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from .geodesy import geo_to_ne  # noqa: E402
from .modes import (ARMABLE, AUTO, BRAKE, CIRCLE, ACRO, GUIDED, LAND, LOITER, MODE_NAMES, POSHOLD,  # noqa: E402
                    RTL, SMART_RTL)
from .params import REAL32, gcs_sysid_param  # noqa: E402
from .telemetry import TELEMETRY, TELEMETRY_BY_ID, STREAM_GROUPS  # noqa: E402

_DEBUG = bool(os.environ.get("SITL_DEBUG"))

# type masks (yaw / yaw-rate bits removed) that ArduCopter accepts
MASK_POS, MASK_VEL, MASK_POSVEL, MASK_PVA = 0x1F8, 0x1C7, 0x1C0, 0x000
YAW_BITS = 0xC00
YAW_IGNORE = 0x400  # type mask bit: the target's yaw field is not to be used


def _target_yaw(m) -> float | None:
    """The heading (rad) a SET_POSITION_TARGET_* asks for, or None where its mask ignores it."""
    return None if m.type_mask & YAW_IGNORE else float(m.yaw)
FORCE_BIT = 0x200


class MavlinkProtocol:
    """Handlers of the messages a GCS sends (mixin)."""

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
            self._gcs_mode(int(m.custom_mode))
        elif t.startswith("MISSION_") and self._fence_message(t, m):
            pass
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
                if name in self.refused_params or f"{name}={value:g}" in self.refused_params:
                    self.statustext(f"Param write denied ({name})", 4)  # GCS_Param: denied, the old value sent back
                else:
                    self.params[name] = (value, kind)
                    if name == "FENCE_TOTAL":
                        self._fence_points_changed()
                    if self.onboard is not None:  # ArduPilot logs every parameter change
                        self.onboard.write("PARM", self._time_us(), name, value)
                names = sorted(self.params)
                self._param_value(name, names.index(name), len(names))
        elif t == "SETUP_SIGNING":
            self._setup_signing(m)
        elif t in ("FENCE_POINT", "FENCE_FETCH_POINT"):
            self._fence_point_message(t, m)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._set_target_local(m)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            self._set_target_global(m)
        elif t == "GPS_RTCM_DATA":
            buf = self.rtcm_in.add(int(m.flags), bytes(m.data[:m.len]))
            if buf is not None:
                self.gnss.feed_rtcm(buf)
        elif t == "TIMESYNC":
            if m.tc1 == 0:
                self.mav.timesync_send(int(self.clock() * 1e9), m.ts1)
        elif t in ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE"):
            self._log_protocol(t, m)
        elif t == "REQUEST_DATA_STREAM":
            names = STREAM_GROUPS.get(m.req_stream_id, ())
            for n in names:
                mid = TELEMETRY[n]
                if m.start_stop and m.req_message_rate > 0:
                    self.intervals[mid] = 1.0 / m.req_message_rate
                else:
                    self.intervals.pop(mid, None)

    _log_sending = None  # the LOG_REQUEST_DATA under way: [log id, file, next offset, end offset]

    def _log_protocol(self, t: str, m) -> None:
        """MAVLink's log protocol over the on-board DataFlash logs, as ArduPilot's AP_Logger: a
        LOG_ENTRY per log for a list request; a data request (count bytes from ofs, or to the
        end) replaces the one under way and is sent from the vehicle's loop by
        :meth:`_log_send_step`; LOG_REQUEST_END stops it; erase keeps the log being written."""
        store = self.log_store
        if store is None:
            return
        if t == "LOG_REQUEST_LIST":
            logs = store.logs()
            for p in logs:
                n = int(p.stem)
                if m.start <= n <= m.end:
                    self.mav.log_entry_send(n, len(logs), int(logs[-1].stem) if logs else 0,
                                            int(p.stat().st_mtime), p.stat().st_size)
            if not logs:
                self.mav.log_entry_send(0, 0, 0, 0, 0)
        elif t == "LOG_REQUEST_DATA":
            p = store.entry(int(m.id))
            self._log_sending = None if p is None else [
                int(m.id), p, int(m.ofs), min(p.stat().st_size, int(m.ofs) + int(m.count))]
        elif t == "LOG_REQUEST_END":
            self._log_sending = None
        elif t == "LOG_ERASE":
            for p in store.logs():
                if self.onboard is None or p != self.onboard.path:
                    p.unlink()

    def _log_send_step(self) -> None:
        """Up to SIM_LOG_SENDS LOG_DATA pieces (90 bytes each) of the data request under way, once
        a loop, as AP_Logger's handle_log_sending does (40 a loop in ArduPilot's SITL, 1 on a
        telemetry link without flow control; 40 at the 50-Hz loop is 180 kB/s, 1 is 4.5 kB/s).
        Nothing is sent while armed ("might be flying", as AP_Logger).  A request at or past the
        end is answered with one empty piece."""
        job = self._log_sending
        if job is None or self.armed:
            return
        log_id, path, ofs, end = job
        with open(path, "rb") as fh:
            fh.seek(ofs)
            data = fh.read(max(0, min(end - ofs, 90 * int(self.param("SIM_LOG_SENDS")))))
        if not data:
            self.mav.log_data_send(log_id, ofs, 0, bytes(90))
            self._log_sending = None
            return
        for k in range(0, len(data), 90):
            piece = data[k:k + 90]
            self.mav.log_data_send(log_id, ofs + k, len(piece), piece.ljust(90, b"\x00"))
        job[2] = ofs + len(data)
        if job[2] >= end:
            self._log_sending = None

    def _param_value(self, name: str, index: int, count: int) -> None:
        value, kind = self.params[name]
        self.mav.param_value_send(name.encode(), float(value), kind, count, index)

    def _command(self, cmd: int, p: list[float]) -> None:
        M = mavlink
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                self._ack(cmd, self._arm(force=int(p[1]) == 21196))
            else:
                if (self.landed and self.land_complete) or int(p[1]) == 21196:
                    self.armed = False
                    self.statustext("Disarming motors")
                    self._ack(cmd, M.MAV_RESULT_ACCEPTED)
                else:
                    self._ack(cmd, M.MAV_RESULT_FAILED)
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            if not self.armed or self.mode != GUIDED or not self.landed:
                self._ack(cmd, M.MAV_RESULT_FAILED)
            else:
                self._take_off(float(p[6]))
                self._ack(cmd, M.MAV_RESULT_ACCEPTED)
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            ok = self._gcs_mode(int(p[1]))
            self._ack(cmd, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED)
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._ack(cmd, M.MAV_RESULT_ACCEPTED if self._gcs_mode(RTL) else M.MAV_RESULT_FAILED)
        elif cmd == M.MAV_CMD_NAV_LAND:
            self._ack(cmd, M.MAV_RESULT_ACCEPTED if self._gcs_mode(LAND) else M.MAV_RESULT_FAILED)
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
        elif (result := self._camera_command(cmd, p)) is not None:  # sitl.camera: the gimbal and the camera
            self._ack(cmd, result)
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
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION)
        if not self.wire_v1:  # ArduPilot says MAVLINK2 per port: only where the port speaks it
            caps |= M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        # a Solo: OpenSolo 4 (ArduCopter 4.0.7, official); otherwise ArduCopter 4.7.0-dev
        version = (4 << 24) | (0 << 16) | (7 << 8) | 255 if self.firmware == "solo" else (4 << 24) | (7 << 16) | (0 << 8) | 0
        self.mav.autopilot_version_send(caps, version, 0, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8, 0x1209, 0x5740,
                                        0x5349_4D00 + self.vehicle, b"\0" * 18)

    def _take_off(self, alt: float) -> None:
        """Climb straight up to ``alt`` m above home (at least 1 m), as GUIDED's takeoff does."""
        alt = max(alt, 1.0)
        self.takeoff_alt = alt
        self.landed = False
        self.target_pos = [self.pos[0], self.pos[1], -alt]
        self.target_vel = [0.0, 0.0, 0.0]
        self.target_kind = "takeoff"
        self.target_time = self.now()

    def _arm(self, force: bool) -> int:
        M = mavlink
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not force:
            if not self.ready:
                self.statustext("PreArm: GPS 1: Bad fix" if self.gps_lost else "PreArm: EKF attitude is bad", 3)
                return M.MAV_RESULT_FAILED
            if self.mode not in ARMABLE:
                self.statustext("Arm: Mode not armable", 3)
                return M.MAV_RESULT_FAILED
            if self.crashed or self.motor_failed:
                self.statustext("PreArm: Motors: check failed", 3)
                return M.MAV_RESULT_FAILED
        self.armed = True
        self.armed_idle_since = self.now()
        self.start_air()
        self.statustext("Arming motors")
        return M.MAV_RESULT_ACCEPTED

    def _gcs_mode(self, mode: int) -> bool:
        """A mode change the GCS asks for; a vehicle in a flyaway (fault) does not take it (one
        following a rogue client's setpoints does)."""
        if self.flyaway is not None and not self.flyaway_takes_modes:
            return False
        return self._set_mode(mode)

    def _set_mode(self, mode: int) -> bool:
        if mode not in MODE_NAMES or mode in (AUTO, CIRCLE, ACRO):
            return False
        if mode in (GUIDED, LOITER, RTL, BRAKE, POSHOLD, SMART_RTL) and not self.ready and self.armed:
            return False
        if mode == SMART_RTL:
            mode = RTL
        if mode == self.mode and mode in (LOITER, BRAKE, POSHOLD):
            return True  # ArduCopter does not start a mode again that it is already in
        self.mode = mode
        self.target_yaw = None  # a new mode starts from the heading the vehicle has
        if mode in (LOITER, BRAKE, POSHOLD):
            # ArduCopter starts the position target where the vehicle is, moving as it moves, and
            # brings the target's velocity to zero (sitl.flight_control.FlightControl._braked_target):
            # the vehicle comes to rest on along its way and stays there, it does not come back
            est_p, est_v = self.estimate()
            self.target_pos = list(est_p)
            self.target_vel = [est_v[0], est_v[1], 0.0]
            self.target_kind = "brake"
            self.brake_accel = 0.0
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
        self._apply_target(kind, pos, [m.vx, m.vy, m.vz], yaw=_target_yaw(m))

    def _set_target_global(self, m) -> None:
        if self.mode != GUIDED or self.landed and self.takeoff_alt is None:
            return
        kind = self._accept_target(m.type_mask)
        F = mavlink
        if kind is None or m.coordinate_frame not in (F.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, F.MAV_FRAME_GLOBAL_INT,
                                                       F.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            return
        n, e = geo_to_ne(self.home, m.lat_int / 1e7, m.lon_int / 1e7)
        alt = m.alt if m.coordinate_frame != F.MAV_FRAME_GLOBAL_INT else m.alt - self.home.alt
        self._apply_target(kind, [n, e, -alt], [m.vx, m.vy, m.vz], yaw=_target_yaw(m))

    def _apply_target(self, kind: str, pos: list[float], vel: list[float], *, own: bool = False,
                      yaw: float | None = None) -> None:
        """A GUIDED target (NED m, m/s); ``yaw`` the heading it asks for (rad from north,
        clockwise), None where its type mask ignores the yaw (the vehicle keeps its heading)."""
        if not own:
            if self.flyaway is not None:
                return  # the flyaway fault: it follows its wrong setpoint, not the GCS's
            if kind != "vel" and not self.fence.allows(pos, self.fence_params()):
                return  # ArduCopter's GUIDED refuses a destination outside the fence
        if kind == "vel":
            self.target_pos = None
        else:
            self.target_pos = [float(v) for v in pos]
        self.target_vel = [float(v) for v in vel] if kind != "pos" else [0.0, 0.0, 0.0]
        self.target_kind = kind
        self.target_time = self.now()
        self.target_yaw = yaw

    def _ack(self, cmd: int, result: int) -> None:
        self.mav.command_ack_send(cmd, result)
