"""The cameras in flight: each vehicle's gimbal pitched and its camera triggered at its planned
pictures (:mod:`planning.capture`) on the mission clock, every picture confirmed by the
autopilot's CAMERA_FEEDBACK or counted missing, and the photo log.

ArduCopter, every version the fleet flies (3.x, OpenSolo 4.0, 4.7):

* MAV_CMD_DO_MOUNT_CONTROL (205) points the mount: param1 the pitch (deg, up positive), param7
  the mount mode (2, MAVLINK_TARGETING).  Sent :data:`POINT_LEAD_S` (plan seconds) before a
  picture whose pitch differs from the last one asked by more than :data:`PITCH_STEP_DEG`.
* MAV_CMD_DO_DIGICAM_CONTROL (203), param5 = 1, takes a picture through the camera backend (on a
  Solo, CAM_TRIGG_TYPE 2 turns it into the GoPro's shutter).  The autopilot answers each picture
  with CAMERA_FEEDBACK (img_idx counting them, its position estimate and attitude then).

A picture is triggered in the setpoint tick whose clock first reaches its planned time less
:data:`TRIGGER_LEAD_S` (in plan time at the clock's rate), so the pictures follow the plan when
the clock slows or holds (and the heading the setpoints carry,
:mod:`planning.headings`, is the picture's then).  Feedback is matched to the vehicle's triggers
in order; a trigger unanswered for :data:`CONFIRM_S` is missing.  An abort stops the triggering
and keeps everything taken.  Times are Unix epoch seconds, positions WGS-84 and metres above home.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import aiofiles

from planning.capture import CapturePlan, Shot, achieved_coverage
from planning.mission import Mission

from . import flight_time

if TYPE_CHECKING:  # the link itself (and MAVSDK) only where a flight opens one
    from ..link.vehicle_core import VehicleCore


DO_MOUNT_CONTROL = 205
DO_DIGICAM_CONTROL = 203
MOUNT_MODE_MAVLINK_TARGETING = 2
POINT_LEAD_S = 1.0     # plan s: the gimbal is pitched this long before a picture that needs a new pitch
PITCH_STEP_DEG = 0.5   # deg: a smaller change of pitch is not sent
GIMBAL_FRESH_S = 1.5  # s: a gimbal report older than this at a picture's confirmation is not its pitch
CONFIRM_S = 2.0        # s: a picture not confirmed by CAMERA_FEEDBACK this long after its trigger is missing
TRIGGER_LEAD_S = 0.05  # s: a picture is triggered this early: half a 20 Hz tick (the nearest tick, not the
                       # next) and about as much again from a tick's clock to the shutter.  Without it the
                       # simulated main job's pictures were taken 0.09 s of travel late (0.27 m at 3 m/s)
                       # and covered pier 1 at 82 % against the plan's 88 %; with it, within a point


@dataclass
class Photo:
    """One planned picture in flight: when it was triggered and what the autopilot said of it."""

    shot: Shot
    sysid: int
    label: str
    triggered_t: float                 # epoch s the trigger was sent
    clock: float                       # mission clock then, s
    pitch_asked_deg: float | None      # the gimbal pitch last asked of this vehicle
    confirmed_t: float | None = None   # epoch s its CAMERA_FEEDBACK arrived
    feedback: dict = field(default_factory=dict)
    fix_type: int = -1                 # the vehicle's GPS_RAW_INT fix at the trigger (3 3-D, 5 RTK float, 6 fixed)
    h_acc_m: float = float("nan")      # its reported horizontal accuracy then (m; from the fix over MAVLink 1)
    gimbal_reported_deg: float | None = None  # the gimbal's reported pitch at the confirmation (None: no report)

    @property
    def confirmed(self) -> bool:
        return self.confirmed_t is not None

    def row(self) -> dict:
        fb, s = self.feedback, self.shot
        return {"triggered_t": f"{self.triggered_t:.3f}", "clock_s": f"{self.clock:.3f}", "vehicle": self.sysid,
                "uav": s.uav, "number": s.number, "surface": s.surface, "planned_t": f"{s.t:.3f}",
                "confirmed": int(self.confirmed),
                "confirmed_t": "" if self.confirmed_t is None else f"{self.confirmed_t:.3f}",
                "img_idx": fb.get("img_idx", ""),
                "lat": "" if "lat" not in fb else f"{fb['lat'] / 1e7:.8f}",
                "lon": "" if "lng" not in fb else f"{fb['lng'] / 1e7:.8f}",
                "alt_rel_m": "" if "alt_rel" not in fb else f"{fb['alt_rel']:.3f}",
                "alt_msl_m": "" if "alt_msl" not in fb else f"{fb['alt_msl']:.3f}",
                "fix_type": self.fix_type, "h_acc_m": "" if self.h_acc_m != self.h_acc_m else f"{self.h_acc_m:.3f}",
                "roll_deg": fb.get("roll", ""), "pitch_deg": fb.get("pitch", ""), "yaw_deg": fb.get("yaw", ""),
                "gimbal_pitch_asked_deg": "" if self.pitch_asked_deg is None else f"{self.pitch_asked_deg:.2f}",
                "gimbal_pitch_reported_deg": "" if self.gimbal_reported_deg is None else f"{self.gimbal_reported_deg:.2f}",
                "planned_yaw_deg": f"{s.yaw_deg:.2f}", "planned_pitch_deg": f"{s.pitch_deg:.2f}",
                "planned_standoff_m": f"{s.standoff_m:.3f}", "planned_gsd_mm": f"{s.gsd_mm:.3f}",
                "planned_incidence_deg": f"{s.incidence_deg:.2f}",
                "planned_east": f"{s.pos[0]:.3f}", "planned_north": f"{s.pos[1]:.3f}", "planned_up": f"{s.pos[2]:.3f}"}


def pictures_from_feedback(mission: Mission, items) -> dict[int, list]:
    """``items`` of (surface index in the capture plan, latitude deg, longitude deg, metres above
    home, heading deg, gimbal pitch deg), as the vehicles reported their pictures -> the
    pictures of each surface as :func:`planning.capture.achieved_coverage` takes them (ENU m)."""
    out: dict[int, list] = {}
    for target, lat, lon, alt_rel, yaw, pitch in items:
        e, n, _ = mission.frame.to_enu(lat, lon)
        out.setdefault(int(target), []).append(((float(e), float(n), float(alt_rel)), float(yaw), float(pitch)))
    return out


COLUMNS = list(Photo(Shot(1, 1, 0.0, (0.0, 0.0, 0.0), 0.0, 0.0, "", 0, 0.0, 0.0, 0.0, 0.0), 1, "", 0.0, 0.0,
                     None).row())


class CameraRunner:
    """Points and triggers the cameras of a flight's vehicles from the capture plan.

    ``log(kind, **fields)`` logs an event.  :meth:`on_clock` is called every setpoint tick with
    the vehicles under control; :meth:`start` opens each vehicle's CAMERA_FEEDBACK listener.
    With ``mission``, :meth:`summary` also gives each surface's coverage by the confirmed pictures,
    from where their vehicles said they were and faced (CAMERA_FEEDBACK) and the pitch asked."""

    def __init__(self, capture: CapturePlan | None, log: Callable[..., None], mission: Mission | None = None):
        self.capture = capture
        self.mission = mission
        self._coverage: tuple[int, list[float]] | None = None  # (confirmed pictures, coverage) last computed
        self._log = log
        shots = list(capture.shots) if capture is not None else []
        self._by_uav: dict[int, list[Shot]] = {}
        for s in sorted(shots, key=lambda s: (s.uav, s.t)):
            self._by_uav.setdefault(s.uav, []).append(s)
        self._next: dict[int, int] = {u: 0 for u in self._by_uav}
        self._left: dict[str, int] = {}                # surface -> pictures of it not yet triggered
        for s in shots:
            self._left[s.surface] = self._left.get(s.surface, 0) + 1
        self._pitch: dict[int, float] = {}            # sysid -> the pitch last asked
        self.photos: list[Photo] = []
        self._pending: dict[int, list[Photo]] = {}   # sysid -> triggered, not yet answered, in order
        self.unplanned: dict[int, int] = {}           # sysid -> feedback with no trigger of ours waiting
        self.send_failures = 0
        self.stopped = False
        self._tasks: set[asyncio.Task] = set()
        self._listeners: list[asyncio.Task] = []

    @property
    def active(self) -> bool:
        return bool(self._by_uav)

    def start(self, vehicles: list[VehicleCore]) -> None:
        """Listen for every vehicle's CAMERA_FEEDBACK (from now until :meth:`close`)."""
        if not self.active or self._listeners:
            return
        for v in vehicles:
            if v.cfg.slot + 1 in self._by_uav:
                self._listeners.append(asyncio.create_task(self._listen(v), name=f"camera-feedback-{v.sysid}"))

    async def _listen(self, v: VehicleCore) -> None:
        async with v.receive_direct("CAMERA_FEEDBACK") as queue:
            while True:
                fb = await queue.get()
                st = v.state
                fresh = flight_time.now() - st.last_gimbal <= GIMBAL_FRESH_S
                self._confirm(v.sysid, fb, flight_time.epoch(), st.gimbal_pitch_deg if fresh else None)

    def _confirm(self, sysid: int, fb: dict, now: float, gimbal_deg: float | None = None) -> None:
        waiting = self._pending.get(sysid, [])
        while waiting and now - waiting[0].triggered_t > CONFIRM_S:
            waiting.pop(0)  # too late to be this one's: missing
        if not waiting:
            self.unplanned[sysid] = self.unplanned.get(sysid, 0) + 1
            return
        photo = waiting.pop(0)
        photo.confirmed_t, photo.feedback, photo.gimbal_reported_deg = now, dict(fb), gimbal_deg

    def on_clock(self, clock: float, vehicles: list[VehicleCore], rate: float = 1.0) -> None:
        """Pitch ahead of time and trigger every picture whose planned time the clock reached,
        :data:`TRIGGER_LEAD_S` early (``rate``: the clock's rate factor, plan s per wall s)."""
        due = clock + TRIGGER_LEAD_S * rate
        if self.stopped:
            return
        for v in vehicles:
            uav = v.cfg.slot + 1
            shots = self._by_uav.get(uav)
            if not shots:
                continue
            i = self._next[uav]
            if i < len(shots):
                pitch = shots[i].pitch_deg
                asked = self._pitch.get(v.sysid)
                if clock >= shots[i].t - POINT_LEAD_S and (asked is None or abs(pitch - asked) > PITCH_STEP_DEG):
                    self._pitch[v.sysid] = pitch
                    self._spawn(self._send(v, DO_MOUNT_CONTROL, pitch, 0.0, 0.0, 0.0, 0.0, 0.0,
                                           float(MOUNT_MODE_MAVLINK_TARGETING)))
            while i < len(shots) and shots[i].t <= due:
                photo = Photo(shots[i], v.sysid, v.state.label, flight_time.epoch(), clock, self._pitch.get(v.sysid),
                              fix_type=v.state.fix_type, h_acc_m=v.state.h_acc)
                self.photos.append(photo)
                self._pending.setdefault(v.sysid, []).append(photo)
                self._spawn(self._send(v, DO_DIGICAM_CONTROL, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0))
                self._left[shots[i].surface] -= 1
                if not self._left[shots[i].surface]:
                    self._spawn(self._surface_done(shots[i].surface))
                i += 1
            self._next[uav] = i

    async def _surface_done(self, surface: str) -> None:
        """Once the surface's last picture is answered (or given up on): the ``pictures_done`` event."""
        deadline = flight_time.now() + CONFIRM_S
        while flight_time.now() < deadline and any(p.shot.surface == surface for w in self._pending.values() for p in w):
            await asyncio.sleep(0.05)
        self._log("pictures_done", surface=surface, **self.per_surface()[surface])

    def stop(self, why: str) -> None:
        """No more pictures (an abort): what was taken is kept."""
        if not self.stopped and self.active:
            self.stopped = True
            self._log("camera_stopped", why=why, triggered=len(self.photos))

    async def _send(self, v: VehicleCore, command: int, *params: float) -> None:
        try:
            await v.command_long(command, *params)
        except Exception as e:  # a failed send is a missing picture, never a failed flight
            self.send_failures += 1
            self._log("camera_send_failed", sysid=v.sysid, command=command, error=str(e) or type(e).__name__)

    def _spawn(self, coro) -> None:
        task = asyncio.create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def close(self, wait_s: float = CONFIRM_S) -> None:
        """Give the last triggers their confirmation time, then stop listening."""
        deadline = flight_time.now() + wait_s
        while any(self._pending.values()) and flight_time.now() < deadline:
            await asyncio.sleep(0.05)
        for t in [*self._tasks, *self._listeners]:
            t.cancel()
        for t in [*self._tasks, *self._listeners]:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await asyncio.wait_for(t, 1.0)
        self._listeners = []

    def achieved(self) -> list[float] | None:
        """Coverage (0..1) of each of the capture plan's surfaces by the confirmed pictures, as
        their vehicles reported them (None without the mission)."""
        if self.mission is None or self.capture is None:
            return None
        done = [p for p in self.photos if p.confirmed and {"lat", "lng", "alt_rel", "yaw"} <= set(p.feedback)]
        if self._coverage is None or self._coverage[0] != len(done):
            pictures = pictures_from_feedback(self.mission, [
                (p.shot.target, p.feedback["lat"] / 1e7, p.feedback["lng"] / 1e7, p.feedback["alt_rel"],
                 p.feedback["yaw"], p.pitch_asked_deg if p.pitch_asked_deg is not None else p.shot.pitch_deg)
                for p in done])
            self._coverage = (len(done), achieved_coverage(self.mission, self.capture, pictures))
        return self._coverage[1]

    def per_surface(self) -> dict[str, dict]:
        """surface label -> pictures planned, triggered and confirmed; coverage planned and, with
        the mission, achieved by the confirmed pictures."""
        out: dict[str, dict] = {}
        for s in (self.capture.shots if self.capture is not None else []):
            out.setdefault(s.surface, {"planned": 0, "triggered": 0, "confirmed": 0})["planned"] += 1
        for p in self.photos:
            d = out[p.shot.surface]
            d["triggered"] += 1
            d["confirmed"] += int(p.confirmed)
        achieved = self.achieved()
        for j, sc in enumerate(self.capture.surfaces if self.capture is not None else []):
            d = out.setdefault(sc.surface, {"planned": 0, "triggered": 0, "confirmed": 0})
            d["coverage_planned"] = round(sc.coverage, 4)
            if achieved is not None:
                d["coverage_achieved"] = round(achieved[j], 4)
        return out

    def summary(self) -> dict:
        planned = len(self.capture.shots) if self.capture is not None else 0
        return {"planned": planned, "triggered": len(self.photos),
                "confirmed": sum(p.confirmed for p in self.photos),
                "missing": sum(not p.confirmed for p in self.photos), "stopped": self.stopped,
                "unplanned_feedback": {str(k): n for k, n in self.unplanned.items()},
                "send_failures": self.send_failures, "surfaces": self.per_surface(), "gimbal": self.gimbal_summary()}

    def gimbal_summary(self) -> dict:
        """How the gimbals' reported pitch agreed with the pitch asked, over the confirmed pictures
        with a report: how many had one, and the worst difference (deg; None without any)."""
        diffs = [abs(p.gimbal_reported_deg - p.pitch_asked_deg) for p in self.photos
                 if p.gimbal_reported_deg is not None and p.pitch_asked_deg is not None]
        return {"reported": len(diffs), "worst_error_deg": round(max(diffs), 2) if diffs else None}

    async def write(self, folder: Path) -> None:
        """``photos.csv`` (a row a triggered picture) and ``photos.geojson`` (a point a confirmed
        one, where its vehicle said it was) in the flight log."""
        if not self.active:
            return
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        for p in self.photos:
            w.writerow(p.row())
        feats = [{"type": "Feature",
                  "geometry": {"type": "Point", "coordinates": [p.feedback["lng"] / 1e7, p.feedback["lat"] / 1e7,
                                                                 round(float(p.feedback["alt_msl"]), 3)]},
                  "properties": {k: v for k, v in p.row().items() if not k.startswith(("lat", "lon"))}}
                 for p in self.photos if p.confirmed and "lat" in p.feedback and "lng" in p.feedback]
        async with aiofiles.open(folder / "photos.csv", "w") as f:
            await f.write(buf.getvalue())
        async with aiofiles.open(folder / "photos.geojson", "w") as f:
            await f.write(json.dumps({"type": "FeatureCollection", "features": feats}, indent=1) + "\n")


__all__ = ["CameraRunner", "Photo", "COLUMNS", "pictures_from_feedback"]
