"""``formation-gcs report``: the paper's figures of a flight from its logs (issue 13, point 4), on
the README's main job flown on the simulated fleet, and on a rehearsal folder."""

from __future__ import annotations

import csv
import html.parser
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from .agreement import assert_agree, fast_twin, figures
from .gcs_helpers import SIM_FAST
from .load import slowdown_while

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ("plan_view.png", "view_3d.png", "distances.png", "tracking.png", "altitude.png")


class _Page(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs, self.cells = [], {}

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("src", "href"):
            if a.get(key):
                self.refs.append(a[key])
        if "data-key" in a:
            self.cells[a["data-key"]] = json.loads(a["data-value"]) if a["data-value"] else None


def check_report(folder: Path, summary: dict) -> _Page:
    """Every figure is there, the page refers only to files that exist, its numbers are summary.json's."""
    for name in FIGURES:
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    page = _Page()
    page.feed((folder / "report.html").read_text())
    assert page.refs and all((folder / ref).is_file() for ref in page.refs), page.refs
    assert set(FIGURES) <= set(page.refs)
    for key in ("outcome", "abort_reason", "min_separation_m", "max_pair_distance_m", "max_tracking_error_m",
                "setpoint_rate_hz", "setpoint_jitter_p99_ms", "plan_digest"):
        assert page.cells[key] == summary[key], key
    for i, tr in enumerate(summary["transitions"]):
        for k, v in tr["planned"].items():
            assert page.cells[f"transitions.{i}.planned.{k}"] == v
            assert page.cells[f"transitions.{i}.actual.{k}"] == tr["actual"].get(k)
    return page


TLOG_TYPES = {"HEARTBEAT", "GLOBAL_POSITION_INT", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG", "COMMAND_ACK"}


def check_tlogs(log: Path) -> None:
    """Each vehicle's .tlog opens with pymavlink and holds both directions in time order: the
    vehicle's telemetry (at least as many GLOBAL_POSITION_INT as the telemetry CSV has samples, less 5 %)
    and the GCS's setpoints, commands and their acknowledgements."""
    from pymavlink import mavutil

    summary = json.loads((log / "summary.json").read_text())
    for n in (1, 2, 3):
        conn = mavutil.mavlink_connection(str(log / f"vehicle-{n}.tlog"))
        counts: dict[str, int] = {}
        senders, last = set(), 0.0
        while (m := conn.recv_match()) is not None:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
            senders.add(m.get_srcSystem())
            assert m._timestamp >= last, "tlog not in time order"
            last = m._timestamp
        assert TLOG_TYPES <= set(counts), sorted(counts)
        assert senders == {n, 255}, senders  # the vehicle and this GCS (MAV_GCS_SYSID 255)
        with open(log / f"telemetry-{n}.csv") as fh:
            rows = sum(1 for _ in fh) - 1
        # the tlog holds every packet, the CSV a row each time the GCS's 10 Hz log loop runs (the
        # vehicles send 10 Hz too): a loaded machine delays that loop and the CSV comes up short
        # (6.5 % in one CI run), but the tlog never does, nor doubles anything
        assert 0.95 * rows <= counts["GLOBAL_POSITION_INT"] <= 1.25 * rows, (counts["GLOBAL_POSITION_INT"], rows)
        assert counts["SET_POSITION_TARGET_LOCAL_NED"] >= summary["setpoint_ticks"]  # every tick, and the holds


def judge_the_main_job_on_truth(log: Path, truth_dir: Path, mp) -> None:
    """The README's main job on ground truth (issue 26, item 5): the formation kept apart and
    clear of every surface, and truly held the rotated shape when the plan said it would.

    Bounds: true separation at least 2 r_Q, and no more below the plan's own minimum than twice the
    flight's largest tracking error (0.3 m at least);
    true clearance at least r_Q + the return margin; the shape (every vehicle within 0.5 m of its
    offset from the centroid in the held rotation) reached and left within 1.0 s of when the
    plan itself reaches and leaves it by the same measure, and held for all but 1.0 s of it."""
    from gcs.records.ground_truth import read_truth, shape_times, truth_figures

    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    start = next(e["t"] for e in events if e["kind"] == "mission_start")
    truths = [read_truth(truth_dir / f"truth-{k}.csv", k, mp.mission) for k in (1, 2, 3)]
    fig = truth_figures(truths, mp.mission)
    c = mp.mission.constraints
    # each vehicle of the closest pair off its track by at most the flight's largest tracking
    # error: the pair closes by at most twice that (0.3 m at least; a loaded CI: 3.31 m, 3.61 planned)
    tracking = json.loads((log / "summary.json").read_text())["max_tracking_error_m"]
    below = max(0.3, 2.0 * tracking)
    assert fig.min_separation_m >= 2 * c.r_q and fig.min_separation_m >= mp.check.min_separation_m - below, (fig, tracking)
    assert fig.min_clearance_m >= c.r_q + mp.mission.execution.return_margin, fig
    (tr,) = mp.trajectories.transitions
    st = shape_times(truths, mp.trajectories, tr, start)
    assert st.shape == "rotation" and st.true_best_m < 0.25, st
    assert tr.t1 < st.planned_reached_s <= tr.t2 and tr.t3 <= st.planned_left_s < tr.t4, (st, tr)
    assert abs(st.true_reached_s - st.planned_reached_s) <= 1.0, st
    assert abs(st.true_left_s - st.planned_left_s) <= 1.0, st
    assert st.true_left_s - st.true_reached_s >= st.planned_left_s - st.planned_reached_s - 1.0, st
    # every planned picture's heading, on truth: each UAV faced its shot's yaw (the Solo's camera
    # looks where the vehicle faces) when the mission clock reached the shot, within 10 deg
    # (the 20 Hz setpoints and a turn at 60 deg/s lag it by a few degrees)
    from .truth import heading_at, load_truth

    worst = 0.0
    for k in (1, 2, 3):
        shots = mp.capture.for_uav(k)
        tru = load_truth(truth_dir / f"truth-{k}.csv", mp.mission.frame)
        with open(log / f"telemetry-{k}.csv", newline="") as fh:
            rows = np.array([(float(r["t"]), float(r["mission_t"])) for r in csv.DictReader(fh) if r["mission_t"]])
        for shot in shots:
            # the epoch the clock read the shot's time, between the 10 Hz rows that bracket it (the
            # first row past it is up to 0.1 s late: 5 deg of a 55 deg/s turn)
            at = float(np.interp(shot.t, rows[:, 1], rows[:, 0]))
            err = abs((heading_at(tru, at) - shot.yaw_deg + 180.0) % 360.0 - 180.0)
            worst = max(worst, err)
            assert err <= 10.0, (k, shot.number, shot.t, shot.yaw_deg, heading_at(tru, at))
    assert sum(len(mp.capture.for_uav(k)) for k in (1, 2, 3)) >= 10  # pier 1's pictures were planned
    print("main job on truth:", fig.to_dict(), st.to_dict(), f"worst heading error {worst:.1f} deg")
    judge_the_pictures_on_truth(log, truth_dir, mp)


def judge_the_pictures_on_truth(log: Path, truth_dir: Path, mp) -> None:
    """Every planned picture taken and confirmed, and each one, at the true pose its camera had
    when it was taken (the simulator writes a truth row at every picture): standoff within
    [d_min, d_max], GSD at most gsd_max, the vehicle facing the picture's yaw and the gimbal at
    its pitch.  Standoff from the site's geometry here; GSD the plan's at its aim point, scaled
    by how much farther the vehicle truly was.

    The heading within 10 degrees, and beyond that only by what a measured lateness makes of the
    plan's own turn: the plan turns a UAV through its pictures at up to the yaw rate (55 deg/s in
    the three gaps), so a shot taken late by d s faces rate x d further on.  The lateness is
    measured, per picture: the clock past the picture's trigger time when it was triggered (a
    starved GCS ticks late), and the longer of the command's delivery beyond the Solo's shutter
    latency (0.1 s) and the seconds the vehicle's physics lost in the second before (a starved
    vehicle lags its heading).  CI on 7dd4d81 (a loaded machine) saw 14.3 degrees at 56 deg/s."""
    from gcs.flight.camera import TRIGGER_LEAD_S
    from planning.headings import uav_headings

    from .truth import load_truth, sim_stalled_s

    insp, site = mp.mission.inspection, mp.mission.site()
    with open(log / "photos.csv", newline="") as fh:
        photos = list(csv.DictReader(fh))
    planned = sorted((s.uav, s.number) for s in mp.capture.shots)
    assert sorted((int(p["uav"]), int(p["number"])) for p in photos) == planned  # every one triggered
    assert all(p["confirmed"] == "1" for p in photos), [p for p in photos if p["confirmed"] != "1"]
    geo = json.loads((log / "photos.geojson").read_text())
    assert len(geo["features"]) == len(planned)
    summary = json.loads((log / "summary.json").read_text())["photos"]
    assert summary["planned"] == summary["confirmed"] == len(planned) and summary["missing"] == 0, summary
    # each surface's band was announced done in flight, once, when its last picture was answered
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    done = [e for e in events if e["kind"] == "pictures_done"]
    assert sorted(e["surface"] for e in done) == sorted(summary["surfaces"]), done
    assert all(e["confirmed"] == e["planned"] and e["coverage_achieved"] is not None for e in done), done
    # every gimbal answered preflight's test pitch, and reported its pitch at every picture: the
    # asked one (MOUNT_STATUS on a Solo, GIMBAL_DEVICE_ATTITUDE_STATUS on 4.x)
    answers = [e for e in events if e["kind"] == "preflight_item" and e["name"] == "gimbal answers"]
    assert len(answers) == len({s.uav for s in mp.capture.shots}), answers
    assert all(e["ok"] and abs(float(re.search(r"reports (-?[\d.]+) deg", e["reason"])[1]) + 30.0) <= 3.0
               for e in answers), answers
    assert summary["gimbal"]["reported"] == len(planned) and summary["gimbal"]["worst_error_deg"] <= 2.0, summary
    assert all(p["gimbal_pitch_reported_deg"] != "" for p in photos)
    worst = {"standoff": (math.inf, -math.inf), "gsd": 0.0, "yaw": 0.0, "pitch": 0.0, "yaw_allowed": 10.0}
    traj = mp.trajectories
    headings = np.degrees(np.unwrap(np.radians(uav_headings(traj, mp.capture, insp.yaw_rate_deg_s)), axis=1))
    turn_rate = np.abs(np.gradient(headings, traj.t, axis=1))  # (N, T) deg per plan s
    photo_of = {(int(p["uav"]), int(p["number"])): p for p in photos}
    for k in (1, 2, 3):
        shots = mp.capture.for_uav(k)
        tru = load_truth(truth_dir / f"truth-{k}.csv", mp.mission.frame)
        taken = np.flatnonzero(np.diff(tru["images"]) > 0) + 1  # the row written at each picture
        assert tru["images"][-1] == len(shots) and len(taken) == len(shots), (k, tru["images"][-1], len(shots))
        for shot, row in zip(shots, taken):
            p = tru["enu"][row]
            solid = site.solids[mp.mission.obstacle_index(shot.surface)]
            d = float(solid.surface_distance(p[None, :])[0])
            gsd = shot.gsd_mm * (shot.range_m + d - shot.standoff_m) / shot.range_m
            yaw_err = abs((float(tru["yaw_deg"][row]) - shot.yaw_deg + 180.0) % 360.0 - 180.0)
            pitch_err = abs(float(tru["gimbal_pitch_deg"][row]) - shot.pitch_deg)
            assert insp.d_min <= d <= insp.d_max, (k, shot.number, d)
            assert gsd <= insp.gsd_max_mm, (k, shot.number, gsd)
            ph = photo_of[(k, shot.number)]
            clock_late = max(0.0, float(ph["clock_s"]) - (shot.t - TRIGGER_LEAD_S) - 0.05)  # beyond a 20 Hz tick
            taken_t, triggered_t = float(tru["t"][row]), float(ph["triggered_t"])
            late = clock_late + max(taken_t - triggered_t - 0.1, sim_stalled_s([tru], triggered_t - 1.0, taken_t), 0.0)
            i = int(np.searchsorted(traj.t, shot.t))
            rate = float(turn_rate[k - 1, max(0, i - 2):i + 3].max())  # the plan's turn around the shot
            yaw_allowed = 10.0 + rate * late
            assert yaw_err <= yaw_allowed and pitch_err <= 2.0, (k, shot.number, yaw_err, yaw_allowed, pitch_err)
            lo, hi = worst["standoff"]
            worst.update(standoff=(min(lo, d), max(hi, d)), gsd=max(worst["gsd"], gsd),
                         yaw=max(worst["yaw"], yaw_err), pitch=max(worst["pitch"], pitch_err),
                         yaw_allowed=max(worst["yaw_allowed"], yaw_allowed))
    # coverage achieved on the true pose of every picture: no more than 5 points below the plan's,
    # and the GCS's own figure (from what the vehicles reported, CAMERA_FEEDBACK) within 5 points
    # of it.  Above the plan is no defect: a Solo's pictures fall 35-100 ms late, and a picture
    # moved along its track may cover part of what the plan left uncovered (three gaps over a
    # Solo link: planned 0.854, true 0.908, reported 0.862 on surface 9, 2026-12-24)
    from planning.capture import achieved_coverage

    pictures: dict[int, list] = {}
    for k in (1, 2, 3):
        tru = load_truth(truth_dir / f"truth-{k}.csv", mp.mission.frame)
        taken = np.flatnonzero(np.diff(tru["images"]) > 0) + 1
        for shot, row in zip(mp.capture.for_uav(k), taken):
            pictures.setdefault(shot.target, []).append(
                (tru["enu"][row], float(tru["yaw_deg"][row]), float(tru["gimbal_pitch_deg"][row])))
    on_truth = achieved_coverage(mp.mission, mp.capture, pictures)
    for j, sc in enumerate(mp.capture.surfaces):
        reported = summary["surfaces"][sc.surface]["coverage_achieved"]
        assert on_truth[j] >= sc.coverage - 0.05 and abs(reported - on_truth[j]) <= 0.05, \
            (sc.surface, sc.coverage, reported, on_truth[j])
    print("pictures on truth:", len(planned), worst, "coverage planned/reported/true",
          [(round(sc.coverage, 3), summary["surfaces"][sc.surface]["coverage_achieved"], round(on_truth[j], 3))
           for j, sc in enumerate(mp.capture.surfaces)])


def check_the_cards(log: Path, tmp_path: Path, page, mp) -> None:
    """The simulated cameras' cards: a file a confirmed picture, each showing the surface it was
    aimed at (the renderer's view from the truth pose); the report's contact sheet of them; and
    ``photos tag`` on copies downloaded as from the aircraft, one camera's clock an hour and a bit
    out and timed to the second only, one file lost: every other file tagged with the position
    its vehicle reported (CAMERA_FEEDBACK, as in photos.csv), the lost one named, exit 4."""
    import shutil

    import piexif

    from gcs.records.photo_tags import read_gps

    n = len(mp.capture.shots)
    files = sorted(log.glob("camera-*/GOPR*.JPG"))
    assert len(files) == n, files
    assert page.cells["contact_sheet.1"] == n and "contact_sheet_1.jpg" in page.refs
    assert (log / "report" / "contact_sheet_1.jpg").read_bytes()[:3] == b"\xff\xd8\xff"
    from PIL import Image

    from sitl.render import sky_fraction

    for f in files:  # each picture shows its pier: mostly not sky, and concrete in its middle
        with Image.open(f) as im:
            img = np.asarray(im.convert("RGB"))
        mid = img[:, img.shape[1] // 2 - 5: img.shape[1] // 2 + 5].reshape(-1, 3).astype(int)
        grey = (mid.max(axis=1) - mid.min(axis=1) < 30).mean()
        assert sky_fraction(img) < 0.6 and grey > 0.6, (f, sky_fraction(img), grey)
    cards = tmp_path / "downloaded"
    for k in (1, 2, 3):
        shutil.copytree(log / f"camera-{k}", cards / f"sim-{k}")
    for f in (cards / "sim-2").glob("*.JPG"):  # its clock 1 h 0 min 7 s ahead, whole seconds
        exif = piexif.load(str(f))
        t = exif["Exif"][piexif.ExifIFD.DateTimeOriginal].decode()
        import datetime as dt

        when = dt.datetime.strptime(t, "%Y:%m:%d %H:%M:%S") + dt.timedelta(hours=1, seconds=7)
        exif["Exif"][piexif.ExifIFD.DateTimeOriginal] = when.strftime("%Y:%m:%d %H:%M:%S").encode()
        del exif["Exif"][piexif.ExifIFD.SubSecTimeOriginal]
        piexif.insert(piexif.dump(exif), str(f))
    lost = cards / "sim-3" / "GOPR0004.JPG"
    lost.unlink()
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "photos", "tag", str(log), str(cards)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 4, r.stdout + r.stderr
    assert "vehicle 3 " in r.stdout and "no file for picture 4 of UAV 3" in r.stdout, r.stdout
    (offset,) = re.findall(r"vehicle 2 .*camera clock ([+-][\d.]+) s", r.stdout)
    assert abs(float(offset) - 3607.0) <= 1.0, r.stdout   # whole seconds: the offset to within one
    with open(log / "photos.csv", newline="") as fh:
        rows = {(int(r["vehicle"]), int(r["img_idx"])): r for r in csv.DictReader(fh) if r["img_idx"]}
    tagged = 0
    for k in (1, 2, 3):
        for f in sorted((cards / f"sim-{k}").glob("*.JPG")):
            row = rows[(k, int(f.stem[4:]))]   # GOPRnnnn: the camera's own count, the feedback's img_idx
            lat, lon, alt = read_gps(f)
            assert abs(lat - float(row["lat"])) < 1e-7 and abs(lon - float(row["lon"])) < 1e-7, (f, lat, lon, row)
            assert alt == pytest.approx(float(row["alt_msl_m"]), abs=0.002)
            assert json.loads(piexif.load(str(f))["Exif"][piexif.ExifIFD.UserComment][8:])["picture"] == int(row["number"])
            tagged += 1
    assert tagged == n - 1
    with open(log / "images.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == n - 1


@pytest.mark.slow
def test_report_of_the_main_job(tmp_path, planned):
    log = tmp_path / "rotation-flight"
    flight = ["run", "missions/bridge-rotation.yaml", "--sim", "--ready-delay", "1",
              *[a for prm in SIM_FAST for a in ("--sim-param", prm)]]
    cmd = [sys.executable, "-m", "gcs.cli", *flight, "--log", str(log), "--truth-dir", str(tmp_path / "truth"),
           "--quiet", "--download-logs"]
    p, slow = slowdown_while(lambda: subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=400),
                             every_s=0.1)
    assert p.returncode == 0, p.stdout + p.stderr
    judge_the_main_job_on_truth(log, tmp_path / "truth", planned("bridge-rotation"))
    # the agreement's calm case (tests/agreement.py): the same flight on simulated time
    mission = ROOT / "missions" / "bridge-rotation.yaml"
    real = figures(log, tmp_path / "truth", mission, p.returncode, p.stdout + p.stderr)
    assert_agree("calm", real, fast_twin(flight, tmp_path / "fast", mission), ("completed", None))
    # the stream keeps its schedule over MAVSDK: the rate is 20 Hz, whole ticks are skipped
    # rarely, and 99 % of ticks come before the next was due (times how much slower the CPU ran
    # over the flight: a tick's lateness is its wake-up's wait for a core), far inside
    # GUID_TIMEOUT: a late tick runs the clock on as far as the vehicles' targets ran on, so
    # lateness within GUID_TIMEOUT costs the flight nothing, and the tick order is what is left
    # to keep (loaded fresh-clone CIs measured 13, 28 and 47 ms).  How small the jitter is on an
    # idle machine is a benchmark figure (benchmarks/gcs.py: about 2 ms), not a test's
    s = json.loads((log / "summary.json").read_text())
    assert abs(s["setpoint_rate_hz"] - 20.0) < 0.4, s["setpoint_rate_hz"]
    assert s["setpoint_ticks_skipped"] <= 0.02 * s["setpoint_ticks"], s
    assert s["setpoint_jitter_p99_ms"] < 1000.0 / 20.0 * slow, f"{s['setpoint_jitter_p99_ms']} ms, {slow:.1f}x"
    n = len(planned("bridge-rotation").capture.shots)
    assert f"pictures of surface 1: {n} confirmed of {n} planned, " in p.stdout, p.stdout
    planned_cover = next(c.coverage for c in planned("bridge-rotation").capture.surfaces if c.surface == "1")
    assert 0.8 < planned_cover < 0.95  # pier 1's face: all but its lowest and highest band
    assert f"% covered (planned {planned_cover:.0%})" in p.stdout, p.stdout
    # --download-logs: each vehicle's own log of the flight, after landing, that DFReader reads
    from pymavlink import DFReader

    for n in (1, 2, 3):
        (path,) = (log / "onboard" / f"sim-{n}").glob("*.BIN")
        assert f"on-board log of sim-{n}: {path}" in p.stdout
        r = DFReader.DFReader_binary(str(path))
        modes, arms = set(), []
        while (m := r.recv_msg()) is not None:
            if m.get_type() == "MODE":
                modes.add(m.ModeNum)
            elif m.get_type() == "ARM":
                arms.append(m.ArmState)
        assert {4, 6} <= modes and arms[-2:] == [1, 0], (modes, arms)  # GUIDED and RTL flown; armed, then disarmed
    check_tlogs(log)
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "report", str(log)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    summary = json.loads((log / "summary.json").read_text())
    page = check_report(log / "report", summary)
    text = (log / "report" / "report.html").read_text()
    assert "ground truth of the simulated vehicles" in text and "planned paths not drawn" not in text
    assert page.cells["transitions.0.planned.t1"] == pytest.approx(20.0, abs=1.5)  # the paper's timing
    # the pictures: pier 1's coverage planned and achieved (from photos.csv, as the GCS said in
    # flight), nothing to fly again above the 80 % target, and the bands as planned and as flown
    pier = summary["photos"]["surfaces"]["1"]
    assert page.cells["pictures.1.confirmed"] == page.cells["pictures.1.planned"] == pier["planned"]
    assert page.cells["pictures.1.coverage_planned"] == pier["coverage_planned"]
    assert page.cells["pictures.1.coverage_achieved"] == pytest.approx(pier["coverage_achieved"], abs=0.01)
    assert page.cells["pictures.1.fly_again"] is None
    assert (log / "report" / "coverage_flown.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "coverage_flown.png" in page.refs
    check_the_cards(log, tmp_path, page, planned("bridge-rotation"))
    # the same log with two thirds of the pictures unconfirmed: short of the target, and the report
    # says where to fly again
    import shutil

    thin = tmp_path / "thin-flight"
    shutil.copytree(log, thin, ignore=shutil.ignore_patterns("report", "onboard"))
    with open(thin / "photos.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows[len(rows) // 3:]:
        r["confirmed"], r["lat"], r["lon"] = "0", "", ""
    with open(thin / "photos.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    from gcs.records.flight_report import picture_coverage, read_log

    thin_log = read_log(thin)
    thin_log.plan = planned("bridge-rotation")  # the plan report would find by the digest (as above)
    (short,) = picture_coverage(thin_log)
    assert short["pictures_confirmed"] == len(rows) // 3 and short["coverage_planned"] == pier["coverage_planned"]
    assert short["coverage_achieved"] < 0.8 and short["fly_again"].startswith(("heights", "facing")), short
    # a log folder that is not one is one line, exit 2
    bad = subprocess.run([sys.executable, "-m", "gcs.cli", "report", str(tmp_path / "truth")], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "no summary.json" in bad.stderr and "Traceback" not in bad.stderr
