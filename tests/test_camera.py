"""The cameras in flight (gcs.flight.camera): pictures triggered when the mission clock reaches them, the
gimbal pitched ahead of them, every CAMERA_FEEDBACK matched to its trigger in order, a late or
absent one counted missing, nothing after an abort, and the photo log.  The vehicles are
stand-ins that record the COMMAND_LONGs the runner sends; the flights that take the pictures
for real are in test_flight_report.py (the main job) and test_returns.py (an abort)."""

from __future__ import annotations

import asyncio
import csv
import json
from types import SimpleNamespace

import pytest

from gcs.flight.camera import CONFIRM_S, DO_DIGICAM_CONTROL, DO_MOUNT_CONTROL, POINT_LEAD_S, TRIGGER_LEAD_S, CameraRunner
from gcs.link.vehicle_state import VehicleState


class Vehicle:
    """What CameraRunner uses of a VehicleLink: its slot, ids, label and command_long."""

    def __init__(self, slot: int):
        self.cfg = SimpleNamespace(slot=slot)
        self.sysid = slot + 1
        self.state = VehicleState(sysid=slot + 1, name=f"sim-{slot + 1}", slot=slot, display=f"sim-{slot + 1}")
        self.sent: list[tuple[int, tuple]] = []

    async def command_long(self, command: int, *params: float) -> None:
        self.sent.append((command, params))


async def _settle() -> None:
    for _ in range(3):
        await asyncio.sleep(0)


async def test_pictures_follow_the_clock_and_the_gimbal_goes_first(planned, tmp_path):
    mp = planned("bridge-rotation")
    events = []
    cam = CameraRunner(mp.capture, lambda kind, **f: events.append((kind, f)))
    vs = [Vehicle(n) for n in range(3)]
    shots = {n: mp.capture.for_uav(n + 1) for n in range(3)}
    first = min(s.t for s in mp.capture.shots)
    # before the lead time nothing is sent; a slowed clock (small steps) triggers each picture once
    cam.on_clock(first - POINT_LEAD_S - 0.1, vs)
    await _settle()
    assert all(not v.sent for v in vs)
    clock = first - POINT_LEAD_S - 0.1
    while clock < mp.trajectories.t[-1]:
        clock += 0.02
        cam.on_clock(clock, vs)
    await _settle()
    for n, v in enumerate(vs):
        triggers = [p for c, p in v.sent if c == DO_DIGICAM_CONTROL]
        assert len(triggers) == len(shots[n]) and all(p[4] == 1.0 for p in triggers)
        mounts = [p for c, p in v.sent if c == DO_MOUNT_CONTROL]
        if shots[n]:
            assert mounts and mounts[0][0] == pytest.approx(shots[n][0].pitch_deg) and mounts[0][6] == 2.0
            assert v.sent[0][0] == DO_MOUNT_CONTROL  # pitched before its first picture
    for p in cam.photos:  # in the tick that reached it, TRIGGER_LEAD_S early
        assert p.shot.t - TRIGGER_LEAD_S <= p.clock < p.shot.t - TRIGGER_LEAD_S + 0.02 + 1e-9
    assert len(cam.photos) == len(mp.capture.shots)
    await cam.close(wait_s=0.0)


async def test_feedback_confirms_in_order_late_ones_are_missing_and_an_abort_stops(planned, tmp_path):
    mp = planned("bridge-rotation")
    cam = CameraRunner(mp.capture, lambda kind, **f: None)
    uav = next(n for n in range(3) if len(mp.capture.for_uav(n + 1)) >= 3)
    v = Vehicle(uav)
    s1, s2, s3 = mp.capture.for_uav(uav + 1)[:3]
    cam.on_clock(s1.t - 0.75 * TRIGGER_LEAD_S, [v], rate=0.5)  # a clock at half rate leads by half
    assert not cam.photos
    cam.on_clock(s1.t - 0.25 * TRIGGER_LEAD_S, [v], rate=0.5)
    assert len(cam.photos) == 1
    cam.on_clock(s2.t, [v])
    p1, p2 = cam.photos
    cam._confirm(v.sysid, {"img_idx": 1, "lat": -338758000, "lng": 1511913000, "alt_msl": 12.0, "alt_rel": 10.0,
                           "roll": 0.0, "pitch": 0.0, "yaw": 120.0}, p1.triggered_t + 0.1)
    assert p1.confirmed and not p2.confirmed
    # p2's feedback never comes; one arriving after CONFIRM_S belongs to a later picture, not to it
    cam.on_clock(s3.t, [v])
    p3 = cam.photos[2]
    p3.triggered_t = p2.triggered_t + CONFIRM_S + 0.5
    cam._confirm(v.sysid, {"img_idx": 2}, p2.triggered_t + CONFIRM_S + 0.6)
    assert not p2.confirmed and p3.confirmed
    cam._confirm(v.sysid, {"img_idx": 3}, p3.triggered_t + 0.2)  # nothing of ours waits: unplanned
    assert cam.unplanned == {v.sysid: 1}
    cam.stop("abort (operator)")
    cam.on_clock(mp.trajectories.t[-1], [v])
    assert len(cam.photos) == 3  # nothing after the abort
    s = cam.summary()
    assert (s["triggered"], s["confirmed"], s["missing"], s["stopped"]) == (3, 2, 1, True)
    # the TUI timeline's line for the surface (gcs.tui.view): confirmed, taken of planned, stopped
    from gcs.tui.view import picture_lines

    assert picture_lines(cam) == [f"pictures of surface 1: 2 confirmed, 3 taken of {len(mp.capture.shots)} planned"
                                  " (camera stopped)"]
    assert s["surfaces"]["1"]["planned"] == len(mp.capture.shots) and s["surfaces"]["1"]["confirmed"] == 2
    await cam.write(tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "photos.csv", newline="")))
    assert [r["confirmed"] for r in rows] == ["1", "0", "1"] and rows[0]["lat"] == "-33.87580000"
    assert rows[0]["planned_standoff_m"] == f"{s1.standoff_m:.3f}" and rows[1]["confirmed_t"] == ""
    geo = json.loads((tmp_path / "photos.geojson").read_text())
    assert [f["geometry"]["coordinates"][:2] for f in geo["features"]] == [[151.1913, -33.8758]]  # p3 has no position


async def test_a_plan_without_pictures_sends_nothing_and_writes_no_photo_log(planned, tmp_path):
    cam = CameraRunner(None, lambda kind, **f: None)
    v = Vehicle(0)
    assert not cam.active
    cam.start([v])
    cam.on_clock(30.0, [v])
    await cam.write(tmp_path)
    assert not v.sent and not (tmp_path / "photos.csv").exists()
    assert cam.summary()["planned"] == 0
