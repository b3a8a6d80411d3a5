"""The simulated cameras' pictures and the photo log: rendering (what a camera at a pose sees),
matching files to logged pictures by capture time with the camera's clock unknown, and the
``photos tag`` command's refusals.  The end-to-end use (a flight's cards matched, tagged and on
the report's contact sheet) is in ``test_flight_report.py::test_report_of_the_main_job``."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.sim.fleet_launch import scene_of
from gcs.records.photo_match import match_times
from planning.mission_files import load_mission
from sitl.render import GROUND, SKY, render, render_seen, sky_fraction

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scene():
    return scene_of(load_mission(ROOT / "missions" / "bridge-rotation.yaml"))


def test_a_camera_facing_the_pier_sees_it_at_its_true_size(scene):
    """Pier 1 (radius 1 m at 85, 15) from 4 m north of its face, level, facing south: the pier
    fills the image's middle columns, as wide as the pinhole projects it (within 2 px)."""
    w, h = scene.camera.image_px
    img, seen = render_seen(scene, (85.0, 20.0, 11.0), 180.0, 0.0)
    assert img.shape == (h, w, 3) and seen.shape == (h, w)
    pier = [s.label for s in scene.solids].index("1")
    cols = np.flatnonzero(seen[h // 2] == pier)
    # the pier's silhouette: tangent rays from 5 m to the axis at 1 m radius
    half = math.tan(math.asin(1.0 / 5.0)) / scene.camera.half_tan[0] * w / 2
    assert abs((cols.max() - cols.min() + 1) - 2 * half) <= 2.0, (cols.min(), cols.max(), 2 * half)
    assert abs((cols.max() + cols.min()) / 2 - w / 2) <= 1.5
    assert np.array_equal(render(scene, (85.0, 20.0, 11.0), 180.0, 0.0), img)   # the same picture twice
    # the marks: the pier's pixels are not all one colour (lines every 0.5 m, figures every metre)
    assert len({tuple(px) for px in img[seen == pier]}) > 20
    assert sky_fraction(img) < 0.5 and (seen == SKY).mean() == pytest.approx(sky_fraction(img), abs=0.05)


def test_a_camera_aimed_wrong_sees_sky(scene):
    """West of pier 1 facing away from it, level: no pier, half sky; straight down: only ground."""
    pier = [s.label for s in scene.solids].index("1")
    img, seen = render_seen(scene, (75.0, 15.0, 11.0), 270.0, 0.0)
    assert not (seen == pier).any() and (seen == SKY).mean() > 0.45 and sky_fraction(img) > 0.3
    img, seen = render_seen(scene, (60.0, 20.0, 11.0), 0.0, -90.0)
    assert (seen == GROUND).all() and sky_fraction(img) == 0.0


def test_pictures_match_their_log_whatever_the_camera_clock():
    """Trigger times every 0.6-1.4 s; the camera's clock 3600.3 s ahead and its shutter 20-80 ms
    after the trigger; one logged picture the camera never took and one file the log never asked
    for: every other picture paired with its own trigger."""
    rng = np.random.default_rng(5)
    logs = list(np.cumsum(rng.uniform(0.6, 1.4, 30)) + 1.798e9)
    shutter = [t + 3600.3 + rng.uniform(0.02, 0.08) for t in logs]
    images = shutter[:10] + shutter[11:]                 # picture 10 never taken
    images = sorted(images + [shutter[20] + 0.3])        # and a stray one after picture 20
    m = match_times(images, logs, 0.35)
    truth_index = {round(s, 6): j for j, s in enumerate(shutter)}
    paired = {j for _, j in m.pairs}
    assert paired == set(range(30)) - {10}, sorted(set(range(30)) - paired)
    assert all(truth_index.get(round(images[i], 6)) == j for i, j in m.pairs)
    assert m.offset_s == pytest.approx(3600.35, abs=0.03) and m.worst_s < 0.05
    # the same pictures timed to the second only (a GoPro's EXIF): paired in order all the same
    whole = [float(math.floor(s)) for s in sorted(shutter[:10] + shutter[11:])]
    m1 = match_times(whole, logs, 1.1)
    assert len(m1.pairs) == 29 and [j for _, j in m1.pairs] == [j for j in range(30) if j != 10]
    with pytest.raises(ValueError, match="time order"):
        match_times([2.0, 1.0], logs, 0.35)


def test_photos_tag_refuses_what_it_cannot_match(tmp_path):
    """A folder that is no flight log, and a card folder named for no vehicle: one line, exit 2."""
    def tag(*args):
        return subprocess.run([sys.executable, "-m", "gcs.cli", "photos", "tag", *map(str, args)], cwd=ROOT,
                              capture_output=True, text=True, timeout=60)

    (tmp_path / "cards").mkdir()
    r = tag(tmp_path / "nowhere", tmp_path / "cards")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "no such folder" in r.stderr, r.stderr
    (tmp_path / "log").mkdir()
    r = tag(tmp_path / "log", tmp_path / "cards")
    assert r.returncode == 2 and "no photos.csv" in r.stderr, r.stderr


def test_sitl_cards_and_truth_go_where_the_caller_said(tmp_path):
    """``formation-gcs sitl --truth-dir T`` from the caller's own folder, T relative: the truth
    CSVs, the cameras' cards and the scene are under the caller's T (the vehicles run in the
    project's folder), and the fleet file names them there for ``run`` and ``report``."""
    import os
    import signal
    import time

    import yaml

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "gcs.cli", "sitl", str(ROOT / "missions" / "bridge-rotation.yaml"),
                          "--fleet-out", "fleet.yaml", "--truth-dir", "T", "--ready-delay", "1"], cwd=tmp_path,
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 180
        while not (tmp_path / "fleet.yaml").exists() and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.2)
        listed = yaml.safe_load((tmp_path / "fleet.yaml").read_text())["vehicles"]
    finally:
        p.send_signal(signal.SIGTERM)
        p.wait(30)
    for n, v in enumerate(listed, 1):
        assert Path(v["truth_log"]) == tmp_path / "T" / f"truth-{n}.csv" and Path(v["truth_log"]).is_file(), v
        assert Path(v["images"]) == tmp_path / "T" / f"camera-{n}" and Path(v["images"]).is_dir(), v
    assert (tmp_path / "T" / "scene.json").is_file() and not (ROOT / "T").exists()
