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

With a scene (:mod:`sitl.scene`) and an image folder, every picture is also a real file, as the
GoPro writes it to its card: ``GOPR0001.JPG``, ... the scene rendered from the camera's true pose
(:mod:`sitl.render`; the vehicle's true position and heading, the gimbal's true pitch), with the
EXIF a GoPro writes (make, model, focal length, and the capture time by the camera's own clock,
``camera_clock_offset_s`` ahead of UTC: a GoPro has no GPS, and its clock is whatever it was
set to).  Rendering and writing run on a thread of their own, off the physics loop.

The truth CSV gets a row at every picture, so a flight's pictures are judged on the vehicle's
true pose at the moment each was taken (:mod:`sitl.truth_log`: ``images``, ``gimbal_pitch_deg``).
A mixin of :class:`sitl.vehicle.SimVehicle`; frames NED about home, degrees.
"""

from __future__ import annotations

import math
import os
import queue
import threading
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from wire.ardupilot import param_name  # noqa: E402

from .geodesy import ne_to_geo  # noqa: E402

GIMBAL_RATE_DEG_S = 90.0  # deg/s the simulated gimbal pitches at (a brushless gimbal: a fast, smooth slew)
DO_MOUNT_CONTROL = 205
DO_DIGICAM_CONTROL = 203


class CameraGimbal:
    """The camera and gimbal (mixin).  :meth:`open_card` gives it a scene and a folder to write
    its pictures to."""

    gimbal_pitch = 0.0         # deg, the gimbal's true pitch (0 level, -90 straight down)
    gimbal_target = 0.0        # deg, where it was told to point
    images = 0                 # pictures taken since boot
    card: "ImageCard | None" = None

    def open_card(self, scene_path: str, folder: str, clock_offset_s: float = 0.0) -> None:
        from .scene import Scene
        self.card = ImageCard(Scene.read(scene_path), Path(folder), clock_offset_s)

    def _mount_type(self) -> float:
        return self.param(param_name("mount_type", self.firmware))

    def _camera_type(self) -> float:
        return self.param(param_name("camera_type", self.firmware))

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

    def _gimbal_report(self, name: str) -> None:
        """The gimbal's attitude, as the firmware reports it when asked: MOUNT_STATUS (pitch in
        centidegrees) on OpenSolo 4.0 and 3.x; GIMBAL_DEVICE_ATTITUDE_STATUS (a quaternion, yaw
        in the vehicle's frame) on 4.3 and later, which a MAVLink 1 link cannot carry (its id is
        above 255); from a servo mount (MNT1_TYPE 1) the servo's angle relative to the body, as
        AP_Mount_Servo reports it.  Nothing without a mount configured, or from the other generation's message."""
        if not self._mount_type():
            return
        M = mavlink
        if name == "MOUNT_STATUS" and self.firmware == "solo":
            self.mav.mount_status_send(0, 0, int(round(self.gimbal_pitch * 100)), 0, 0, M.MAV_MOUNT_MODE_MAVLINK_TARGETING)
        elif name == "GIMBAL_DEVICE_ATTITUDE_STATUS" and self.firmware != "solo" and not self.wire_v1:
            pitch = self.gimbal_pitch
            if int(self._mount_type()) == 1:  # a servo mount reports its demand relative to the body
                pitch -= math.degrees(self._tilt()[1])
            half = math.radians(pitch) / 2                   # roll 0, yaw 0 (vehicle frame): about y only
            q = [math.cos(half), 0.0, math.sin(half), 0.0]
            flags = M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
            nan = float("nan")
            self.mav.gimbal_device_attitude_status_send(0, 0, int(self.now() * 1000) & 0xFFFFFFFF, flags, q,
                                                        nan, nan, nan, 0, nan, nan, 1)

    def true_geodetic(self) -> tuple[float, float, float]:
        """The vehicle's true (lat, lon deg, alt m AMSL)."""
        lat, lon = ne_to_geo(self.home, self.pos[0], self.pos[1])
        return lat, lon, self.home.alt - self.pos[2]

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
        if self.card is not None:
            self.card.take(self.images, self.true_geodetic(), math.degrees(self.yaw) % 360.0, self.gimbal_pitch,
                           self.epoch())
        self.mav.camera_feedback_send(int(self.epoch() * 1e6), 0, 0, self.images, int(lat * 1e7), int(lon * 1e7),
                                      float(self.home.alt + alt_rel), float(alt_rel), math.degrees(roll),
                                      math.degrees(pitch), float(math.degrees(self.yaw) % 360.0), 0.0, 0)


class ImageCard:
    """The camera's memory card: renders and writes each picture on a thread of its own."""

    def __init__(self, scene, folder: Path, clock_offset_s: float = 0.0):
        self.scene, self.folder, self.clock_offset_s = scene, folder, clock_offset_s
        self.folder.mkdir(parents=True, exist_ok=True)
        self.jobs: queue.Queue = queue.Queue()
        self.written = 0
        self.thread = threading.Thread(target=self._run, name="image-card", daemon=True)
        self.thread.start()

    def take(self, number: int, geodetic: tuple[float, float, float], yaw_deg: float, pitch_deg: float,
             epoch: float) -> None:
        """Picture ``number`` (from 1), taken at Unix time ``epoch`` (s) from the true (lat, lon deg,
        alt m AMSL)."""
        self.jobs.put((number, epoch, geodetic, yaw_deg, pitch_deg))

    def _run(self) -> None:
        import pymap3d
        from .render import render
        while True:
            job = self.jobs.get()
            if job is None:
                return
            number, t, (lat, lon, alt), yaw, pitch = job
            try:
                pos = pymap3d.geodetic2enu(lat, lon, alt, *self.scene.origin)
                write_jpeg(self.folder / f"GOPR{number:04d}.JPG", render(self.scene, pos, yaw, pitch),
                           t + self.clock_offset_s, self.scene.camera)
                self.written += 1
            except Exception as exc:  # a picture that cannot be written is reported, not fatal to the flight
                print(f"camera: picture {number} not written: {exc}", flush=True)

    def close(self, timeout: float = 5.0) -> None:
        """Write what is queued (at most ``timeout`` s), then stop."""
        self.jobs.put(None)
        self.thread.join(timeout)


def write_jpeg(path: Path, image, camera_time: float, camera) -> None:
    """``image`` (H, W, 3 uint8) as a JPEG with a GoPro's EXIF: no position (it has no GPS), the
    capture time by its own clock (``camera_time``, epoch s, written as its UTC date and time with
    milliseconds in SubSecTimeOriginal)."""
    import piexif
    from PIL import Image
    when = datetime.fromtimestamp(camera_time, tz=timezone.utc)
    stamp = when.strftime("%Y:%m:%d %H:%M:%S").encode()
    h, w = image.shape[:2]
    exif = {"0th": {piexif.ImageIFD.Make: b"GoPro", piexif.ImageIFD.Model: b"HERO4 Black (simulated)",
                    piexif.ImageIFD.Software: b"formation-gcs sitl.render", piexif.ImageIFD.DateTime: stamp},
            "Exif": {piexif.ExifIFD.DateTimeOriginal: stamp, piexif.ExifIFD.DateTimeDigitized: stamp,
                     piexif.ExifIFD.SubSecTimeOriginal: f"{when.microsecond // 1000:03d}".encode(),
                     piexif.ExifIFD.FocalLength: (int(round(camera.focal_mm * 100)), 100),
                     piexif.ExifIFD.PixelXDimension: w, piexif.ExifIFD.PixelYDimension: h}}
    tmp = path.with_suffix(".part")
    Image.fromarray(image).save(tmp, "JPEG", quality=88, exif=piexif.dump(exif))
    tmp.replace(path)
