"""How the simulated ArduCopter flies: each mode's position/velocity target, ArduCopter's
position controller (a shaped reference limited by WPNAV_ACCEL and PSC_JERK_XY, tracked through a
velocity loop), thrust and tilt limits, the response lag, drag in the wind, and touchdown.
Frames NED about home, metres, m/s, m/s^2.  A mixin of :class:`sitl.vehicle.SimVehicle`."""

from __future__ import annotations

import math

from .modes import BRAKE, GUIDED, LAND, LOITER, POSHOLD, RTL

G = 9.80665
SHAPE_TAU_S = 0.1  # s: how fast the shaped reference's velocity follows its demand (_shaped_reference)
REF_P = 0.5         # 1/s: position gain of the reference's square-root controller (PSC_POSXY_P)
TRACK_P = 1.0       # 1/s: how hard the vehicle tracks the shaped reference
ACCEL_FF_S = 0.3    # s: the reference acceleration fed forward into the velocity demand
BRAKE_DECEL = 7.5   # m/s^2: ArduCopter's BRAKE_MODE_DECEL_RATE (750 cm/s^2)
YAW_LAG_S = 0.25    # s: how far the heading lags its slewed target; ArduCopter 4.7 SITL, photographing
                    # the alignment's pier (turns of 20-55 deg/s), was 0.24-0.28 s behind (errors 6-15 deg)


def sqrt_controller(error: float, p: float, accel: float) -> float:
    """ArduPilot's sqrt_controller: linear (p x error) near the target, the square-root law that
    brakes at ``accel`` farther out.  Non-negative for a non-negative error (m -> m/s)."""
    if accel <= 0 or p <= 0:
        return p * error
    linear = accel / (p * p)
    if error > linear:
        return math.sqrt(2.0 * accel * (error - linear / 2.0))
    return p * error


class FlightControl:
    """Mode targets, position controller, physics (mixin)."""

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
            if self.target_kind == "brake":
                self._braked_target(dt)
            return self.target_pos, list(self.target_vel), wp_speed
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
        wn, we = self.wind.sample(now, dt)
        self.wind_now = (wn, we)  # for the truth log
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
        if not landing and tpos is not None and self.mode not in (LOITER, BRAKE, POSHOLD):
            v_cmd[0], v_cmd[1] = self._shaped_reference(tpos, tvel, est_p, est_v, hmax, dt)
        elif not landing and tpos is not None:
            # the braked target is already the firmware's shaped trajectory: tracked as it is
            self._ref = None
            v_cmd[0], v_cmd[1] = (tvel[i] + TRACK_P * (tpos[i] - est_p[i]) for i in range(2))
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
        if self.mode == GUIDED:
            if self.target_yaw is not None and not self.landed:
                # the yaw target slewed at ATC_SLEW_YAW, and the heading following it YAW_LAG_S behind
                step = math.radians(self.param("ATC_SLEW_YAW") / 100.0) * dt
                ref = self.yaw_ref
                turn = (self.target_yaw - ref + math.pi) % (2 * math.pi) - math.pi
                self.yaw_ref = (ref + max(-step, min(step, turn))) % (2 * math.pi)
                lag = (self.yaw_ref - self.yaw + math.pi) % (2 * math.pi) - math.pi
                self.yaw = (self.yaw + lag * min(1.0, dt / YAW_LAG_S)) % (2 * math.pi)
            else:
                self.yaw_ref = self.yaw
        elif math.hypot(self.vel[0], self.vel[1]) > 0.2:
            self.yaw = self.yaw_ref = math.atan2(self.vel[1], self.vel[0])

    def _braked_target(self, dt: float) -> None:
        """LOITER, POSHOLD and BRAKE as ArduCopter 4.7 enters them moving: the position target
        starts where the vehicle is, with its velocity (sitl.protocol), and that velocity is
        brought to zero while the target moves on with it; when it is zero the target holds.

        BRAKE (ModeBrake: ``input_vel_accel_NE`` toward zero): AP_Math's velocity shaping, a
        square-root controller of gain PSC_JERK_XY / BRAKE_MODE_DECEL_RATE limited to that rate
        (7.5 m/s²), the deceleration built up at PSC_JERK_XY.  LOITER (and POSHOLD, taken as
        LOITER) with the sticks centred (AC_Loiter::calc_desired_velocity): a drag of (tilt limit x
        speed / LOIT_SPEED) plus a braking that builds up at LOIT_BRK_JERK to LOIT_BRK_ACCEL, shaped
        by a square-root controller of gain PSC_VELXY_P / 2.  Measured from 3 m/s
        (``benchmarks/mode_braking.py``): BRAKE goes on 5.0 m (ArduCopter 4.7 SITL 5.2 m), LOITER
        3.1 m and rests 2.6 m on (SITL 3.2 and 3.1 m).  Horizontal, NED, m/s, m/s^2; ``dt`` s."""
        tv = self.target_vel
        speed = math.hypot(tv[0], tv[1])
        if speed < 1e-3:
            self.target_vel = [0.0, 0.0, 0.0]
            self.target_kind = "hold"
            return
        if self.mode == BRAKE:
            a_max, jerk = BRAKE_DECEL, self.param("PSC_JERK_XY")
            want, drag = min(sqrt_controller(speed, jerk / a_max, jerk), a_max), 0.0
        else:
            a_max, jerk = self.param("LOIT_BRK_ACCEL") / 100.0, self.param("LOIT_BRK_JERK") / 100.0
            want = min(sqrt_controller(speed, 0.5 * self.param("PSC_VELXY_P"), jerk), a_max)
            a_tilt = G * math.tan(math.radians(self.param("ANGLE_MAX") / 100.0))
            drag = a_tilt * speed / max(self.param("LOIT_SPEED") / 100.0, 0.2)
        self.brake_accel += max(-jerk * dt, min(jerk * dt, want - self.brake_accel))
        slower = max(speed - (drag + self.brake_accel) * dt, 0.0)
        self.target_vel = [tv[0] * slower / speed, tv[1] * slower / speed, 0.0]
        for i in range(2):
            self.target_pos[i] += self.target_vel[i] * dt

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
