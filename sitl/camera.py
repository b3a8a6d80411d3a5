"""The simulated vehicle's camera and gimbal, as ArduCopter's AP_Camera and AP_Mount answer them.

* MAV_CMD_DO_MOUNT_CONTROL (205): param1 the pitch (deg, up positive), param7 the mount mode
  (2, MAVLINK_TARGETING).  The gimbal pitch slews there at :data:`GIMBAL_RATE_DEG_S`, clamped to
  the mount's pitch range (the Solo gimbal's and ArduPilot's defaults: -90 to 0 deg).  A Solo
  gimbal (OpenSolo's MNT_TYPE 2) and a servo mount (MNT1_TYPE 1 on 4.x) answer alike; with no
  mount configured the command fails (MAV_RESULT_FAILED), as AP_Mount answers without a backend.
* MAV_CMD_DO_DIGICAM_CONTROL (203): param5 = 1 takes a picture (on a Solo, CAM_TRIGG_TYPE 2 is
  the GoPro in its gimbal; on 4.x CAM1_TYPE); the picture is answered by CAMERA_FEEDBACK: its
  number (img_idx, from 1), where the vehicle believed it was (its position estimate, so the
  GNSS error is in it, as on the aircraft), its attitude, and the GPS time (Unix epoch µs), as
  AP_Camera_Backend fills them for a camera without a feedback pin.  With no camera configured the command is
  accepted and nothing happens (AP_Camera without a backend): no picture, no feedback.

The truth CSV gets a row at every picture, so a flight's pictures are judged on the vehicle's
true pose at the moment each was taken (:mod:`sitl.truth_log`: ``images``, ``gimbal_pitch_deg``).
A mixin of :class:`sitl.vehicle.SimVehicle`; frames NED about home, degrees.
"""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from .geodesy import ne_to_geo  # noqa: E402

GIMBAL_RATE_DEG_S = 90.0  # deg/s the simulated gimbal pitches at (a brushless gimbal: a fast, smooth slew)
DO_MOUNT_CONTROL = 205
DO_DIGICAM_CONTROL = 203


class CameraGimbal:
    """The camera and gimbal (mixin)."""

    gimbal_pitch = 0.0         # deg, the gimbal's true pitch (0 level, -90 straight down)
    gimbal_target = 0.0        # deg, where it was told to point
    images = 0                 # pictures taken since boot

    def _mount_type(self) -> float:
        return self.param("MNT_TYPE") if self.firmware == "solo" else self.param("MNT1_TYPE")

    def _camera_type(self) -> float:
        return self.param("CAM_TRIGG_TYPE") if self.firmware == "solo" else self.param("CAM1_TYPE")

    def _pitch_range(self) -> tuple[float, float]:
        if self.firmware == "solo":
            return self.param("MNT_ANGMIN_TIL") / 100.0, self.param("MNT_ANGMAX_TIL") / 100.0
        return self.param("MNT1_PITCH_MIN"), self.param("MNT1_PITCH_MAX")

    def _camera_command(self, cmd: int, p: list[float]) -> int | None:
        """The MAV_RESULT of a camera or mount command, or None if ``cmd`` is neither."""
        M = mavlink
        if cmd == DO_MOUNT_CONTROL:
            if not self._mount_type():
                return M.MAV_RESULT_FAILED
            lo, hi = self._pitch_range()
            self.gimbal_target = min(max(float(p[0]), lo), hi)
            return M.MAV_RESULT_ACCEPTED
        if cmd == DO_DIGICAM_CONTROL:
            if self._camera_type() and int(round(p[4])) == 1:
                self._take_picture()
            return M.MAV_RESULT_ACCEPTED
        return None

    def _gimbal_step(self, dt: float) -> None:
        step = GIMBAL_RATE_DEG_S * dt
        self.gimbal_pitch += max(-step, min(step, self.gimbal_target - self.gimbal_pitch))

    def _take_picture(self) -> None:
        self.images += 1
        now = self.now()
        self._log_truth(now, force=True)  # the true pose of this picture
        est = self.estimate()[0]
        lat, lon = ne_to_geo(self.home, est[0], est[1])
        alt_rel = -est[2]
        roll, pitch = self._tilt()
        self.mav.camera_feedback_send(int(time.time() * 1e6), 0, 0, self.images, int(lat * 1e7), int(lon * 1e7),
                                      float(self.home.alt + alt_rel), float(alt_rel), math.degrees(roll),
                                      math.degrees(pitch), float(math.degrees(self.yaw) % 360.0), 0.0, 0)
