"""The simulated ArduCopter's automatic decisions: disarm after touchdown or idling, the GCS
failsafe (only heartbeats from the configured GCS system id count), the EKF failsafe on GPS
loss, and the battery failsafes.  A mixin of :class:`sitl.vehicle.SimVehicle`."""

from __future__ import annotations

from .battery import DISARMED_A, HOVER_A, IDLE_ARMED_A
from .modes import BRAKE, LAND, RTL

# BATT_FS_LOW_ACT / BATT_FS_CRT_ACT -> the mode ArduCopter's do_failsafe_action picks (no SmartRTL
# path here, so SmartRTL falls back as the firmware's does: 3 to RTL, 4 to LAND); 5 TERMINATE
BATTERY_MODES = {1: LAND, 2: RTL, 3: RTL, 4: LAND, 6: RTL, 7: BRAKE}


class Failsafes:
    """Housekeeping each tick (mixin)."""

    def _housekeeping(self, now: float, dt: float) -> None:
        # take-off finished -> flying; touchdown in LAND/RTL -> disarm after a short delay
        if self.landed and self.armed and self.land_detector == "normal":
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
            self._set_mode(BRAKE if fs == 7 else LAND if fs in (4, 5) else RTL)  # 7: "Brake or Land"
        # EKF failsafe on GPS loss: LAND (FS_EKF_ACTION 1)
        if self.gps_lost and self.armed and not self.landed and not self.ekf_failsafe and int(self.param("FS_EKF_ACTION")):
            self.ekf_failsafe = True
            self.statustext("EKF Failsafe", 2)
            self._set_mode(LAND)
        if not self.gps_lost and self.ekf_failsafe and self.landed:
            self.ekf_failsafe = False
        # battery: about 18 A hovering, 2 A idle
        current = HOVER_A if self.armed and not self.landed else (IDLE_ARMED_A if self.armed else DISARMED_A)
        self.battery.drain(current, dt)
        pct = self.battery.pct()
        for level, act_param, text in ((25.0, "BATT_FS_LOW_ACT", "Battery 1 is low"),
                                       (10.0, "BATT_FS_CRT_ACT", "Battery 1 is critical")):
            if pct <= level and level not in self.batt_warned:
                self.batt_warned.add(level)
                self.statustext(text, 2)
                act = int(self.param(act_param))
                if act and self.armed and self.landed:
                    self.armed = False  # ArduCopter disarms on a battery failsafe on the ground
                    self.statustext("Disarming motors")
                elif act == 5 and self.armed:
                    self.motor_failed = True  # TERMINATE: motors off in the air, it falls
                    self.statustext("Battery Failsafe - Terminating", 2)
                elif act in BATTERY_MODES and self.armed:
                    self._set_mode(BATTERY_MODES[act])
