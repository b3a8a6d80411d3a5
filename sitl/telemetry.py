"""What the simulated ArduCopter sends: HEARTBEAT (ArduCopter's custom modes), and the telemetry
streams a GCS asks for (none until asked, as ArduPilot: REQUEST_DATA_STREAM groups or
SET_MESSAGE_INTERVAL per message).  Positions are what the EKF believes (truth + GNSS error);
GPS_RAW_INT carries the receiver's fix type, h_acc and v_acc.  A mixin of
:class:`sitl.vehicle.SimVehicle`."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from .flight_control import G  # noqa: E402
from .gnss import NO_FIX  # noqa: E402
from .geodesy import ne_to_geo  # noqa: E402
from .modes import GUIDED, LAND, RTL  # noqa: E402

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
    "GPS_RAW_INT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "EXTENDED_SYS_STATE", "SYSTEM_TIME", "EKF_STATUS_REPORT",
    "MOUNT_STATUS", "GIMBAL_DEVICE_ATTITUDE_STATUS")}
TELEMETRY_BY_ID = {v: k for k, v in TELEMETRY.items()}


class Telemetry:
    """Heartbeat and streams (mixin)."""

    def _tilt(self) -> tuple[float, float]:
        """Roll and pitch (rad) the vehicle leans at to make its last commanded acceleration."""
        a = getattr(self, "_last_acc", [0.0, 0.0, 0.0])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        fwd, right = a[0] * c + a[1] * s, -a[0] * s + a[1] * c
        return math.atan2(right, G), -math.atan2(fwd, G)

    def _landed_state(self) -> int:
        if self.landed and self.land_complete:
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
        if name in ("MOUNT_STATUS", "GIMBAL_DEVICE_ATTITUDE_STATUS"):
            self._gimbal_report(name)  # sitl.camera
            return
        ms = int(self.now() * 1000) & 0xFFFFFFFF
        est_p, est_v = self.estimate()
        lat, lon = ne_to_geo(self.home, est_p[0], est_p[1])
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
            roll, pitch = self._tilt()
            self.mav.attitude_send(ms, roll, pitch, math.atan2(math.sin(self.yaw), math.cos(self.yaw)), 0.0, 0.0, 0.0)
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
            if self.fence_params().enabled:
                present |= S.MAV_SYS_STATUS_GEOFENCE
            health = present
            if self.fence.breaches:
                health &= ~S.MAV_SYS_STATUS_GEOFENCE
            if not self.ready:
                health &= ~(S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_PREARM_CHECK)
            if self.motor_failed:
                health &= ~S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            pct = self.battery.pct()
            self.mav.sys_status_send(present, present, health, 200, int(self.battery.voltage() * 1000),
                                     1800 if self.armed else 50, int(pct), 0, 0, 0, 0, 0, 0)
            self._fence_status()  # ArduPilot sends FENCE_STATUS in the same (extended status) stream
        elif name == "BATTERY_STATUS":
            cells = [int(self.battery.voltage() / 4 * 1000)] * 4 + [65535] * 6
            self.mav.battery_status_send(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 3000, cells,
                                         1800 if self.armed else 50, int(self.battery.used_mah), -1, int(self.battery.pct()))
        elif name == "GPS_RAW_INT":
            # what the receiver reports: its fix (none before the boot delay or while lost), its
            # position (truth + error), and its 1-sigma accuracy in mm
            g = self.gnss
            fix, sats = (g.fix_type, g.accuracy.sats) if self.ready else ((NO_FIX, 0) if self.gps_lost else (0, 0))
            err = g.error()
            glat, glon = ne_to_geo(self.home, self.pos[0] + err[0], self.pos[1] + err[1])
            h_acc, v_acc = (int(g.h_acc * 1000), int(g.v_acc * 1000)) if fix >= 3 else (99999, 99999)
            eph = int(min(g.h_acc / 1.5, 99.99) * 100) if fix >= 3 else 9999  # HDOP-like, cm
            self.mav.gps_raw_int_send(int(self.now() * 1e6), fix, int(glat * 1e7), int(glon * 1e7),
                                      int((home.alt - self.pos[2] - err[2]) * 1000), eph, eph * 2 if fix >= 3 else 9999,
                                      int(math.hypot(self.vel[0], self.vel[1]) * 100),
                                      int(math.degrees(math.atan2(self.vel[1], self.vel[0])) % 360 * 100), sats,
                                      h_acc=h_acc, v_acc=v_acc, vel_acc=100, hdg_acc=0)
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
            # ArduPilot's EKF3 reports normalised innovation test ratios (1.0 = at the gate); the
            # GPS position ratio grows while the receiver's error scale is still settling after a
            # change of fix, and is large without a fix
            if self.ready:
                g = self.gnss
                settling = abs(g.scale_h - g.accuracy.sigma_h) / max(g.accuracy.sigma_h, 0.05)
                pos_var = min(1.5, 0.05 + 0.1 * settling + 0.05 * g.h_acc)
            else:
                pos_var = 1.5
            self.mav.ekf_status_report_send(flags, 0.1, pos_var, pos_var, 0.05, 0.0)
        elif name == "SYSTEM_TIME":
            self.mav.system_time_send(int(self.epoch() * 1e6), ms)

    def _stream(self, now: float) -> None:
        if now - self.last_hb >= 1.0:
            self.last_hb = now
            self._heartbeat()
        for mid, interval in list(self.intervals.items()):
            due = self.next_send.get(mid, now)
            if now >= due:
                self._send_telemetry(TELEMETRY_BY_ID[mid])
                self.next_send[mid] = max(due + interval, now - interval)
