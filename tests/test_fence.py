"""The on-vehicle fence set by preflight (issue 13, point 1): the fence of a mission and the
checker's guarantee that the plan keeps FENCE_MARGIN inside it; the flyaway that only the
vehicle's own fence ends, judged on ground truth; a vehicle that refuses the fence refused at
preflight by name; the fence disabled at the end when the mission says so, seen in the
vehicles' own logs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink import DFReader

from gcs.plan.mission_plan import plan_mission
from planning.fence import default_alt_max, fence_for, inside_distance
from planning.mission_files import load_mission
from planning.problems import MissionError

from .gcs_helpers import SIM_FAST, mission_copy
from .test_flight_report import check_report
from .truth import load_truth

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


def _copy_mission(tmp_path: Path, name: str, **fence) -> Path:
    """The shipped mission with ``execution.fence`` changed, beside a copy of its site file."""
    return mission_copy(tmp_path, name, fence=fence)


def test_the_fence_of_a_mission(tmp_path):
    m = load_mission(MISSIONS / "bridge-rotation.yaml")
    f = fence_for(m)
    e0, e1, n0, n1 = m.workspace.bounds_enu()
    xy = f.polygon_enu
    assert len(xy) == 4 and len(f.polygon_geo) == 4
    assert np.isclose(xy[:, 0].min(), e0 + 2) and np.isclose(xy[:, 0].max(), e1 - 2)
    assert np.isclose(xy[:, 1].min(), n0 + 2) and np.isclose(xy[:, 1].max(), n1 - 2)
    # the staggered RTL heights are 20, 23, 26 m: FENCE_ALT_MAX - FENCE_MARGIN must stay above 26
    assert f.alt_max_m == default_alt_max(m) == 26 + 2 + 1
    assert dict(f.params()) == {"FENCE_TYPE": 5, "FENCE_ACTION": 1, "FENCE_ALT_MAX": 29, "FENCE_MARGIN": 2,
                                "FENCE_ENABLE": 1}
    assert [k for k, _ in f.params()][-1] == "FENCE_ENABLE"  # live only once the rest is in place
    # signed distance to the boundary, by hand: inside positive, outside negative
    d = inside_distance(f, np.array([12.0, e1 - 1.0, 60.0]), np.array([50.0, 50.0, n0 + 2.5]))
    assert np.allclose(d, [10.0, -1.0, 0.5])
    # the vertices go up as WGS-84 and come back where they were
    lat, lon = zip(*f.polygon_geo)
    e, n, _ = m.frame.to_enu(np.array(lat), np.array(lon), np.zeros(4))
    assert np.allclose(np.c_[e, n], xy, atol=0.02)
    assert fence_for(load_mission(_copy_mission(tmp_path, "bridge-rotation.yaml", enabled=False))) is None


@pytest.mark.parametrize("fence,field", [({"alt_max": 20.0}, "execution.fence.alt_max"),
                                         ({"alt_max": 27.5}, "execution.fence.alt_max"),  # 26 m RTL + 2 m margin
                                         ({"margin": 0.1}, "execution.fence.margin")])
def test_a_fence_that_cannot_be_set_is_refused_by_field(tmp_path, fence, field):
    with pytest.raises(MissionError) as err:
        load_mission(_copy_mission(tmp_path, "bridge-rotation.yaml", **fence))
    assert field in str(err.value)


def test_the_checker_keeps_the_plan_a_margin_inside_the_fence(tmp_path):
    mp = plan_mission(load_mission(MISSIONS / "bridge-alignment.yaml"))
    assert mp.feasible
    west = float(mp.trajectories.pos[..., 0].min())  # the plan's westmost point, ~10.8 m from the edge
    # fence 6 m inside the workspace: the plan must keep 12 m from its edge
    tight = plan_mission(load_mission(_copy_mission(tmp_path, "bridge-alignment.yaml", margin=6.0)))
    assert not tight.feasible and west < 12.0
    fences = [v for v in tight.check.violations if v.rule == "fence"]
    assert fences and all("FENCE_MARGIN" in v.message for v in fences)


def _truth(tmp_path: Path, mission) -> list[dict]:
    return [load_truth(tmp_path / "truth" / f"truth-{s}.csv", mission.frame) for s in (1, 2, 3)]


def _last_param(log: Path, name: str) -> float | None:
    r = DFReader.DFReader_binary(str(log))
    value = None
    while (msg := r.recv_match(type="PARM")) is not None:
        if msg.Name == name:
            value = msg.Value
    return value


@pytest.mark.slow
def test_a_flyaway_ends_on_the_vehicles_own_fence(tmp_path):
    """Vehicle 2 flies west at 4 m/s from mission t 5 s (toward the nearest edge of the workspace,
    so the flight stays short) and takes no GCS command: the GCS aborts and brings the others
    home; vehicle 2 breaches its fence and its own RTL brings it home."""
    mission = _copy_mission(tmp_path, "bridge-rotation.yaml", at_end="disable")
    m = load_mission(mission)
    log = tmp_path / "log"
    p = subprocess.run([sys.executable, "-m", "gcs.cli", "run", str(mission), "--sim", "--log", str(log),
                        "--truth-dir", str(tmp_path / "truth"), "--ready-delay", "1", "--quiet", "--download-logs",
                        "--inject", "flyaway:2@5,dir=270,mps=4",
                        *[a for prm in SIM_FAST for a in ("--sim-param", prm)]],
                       cwd=ROOT, capture_output=True, text=True, timeout=400)
    out = p.stdout + p.stderr
    assert p.returncode == 4, out  # aborted
    summary = json.loads((log / "summary.json").read_text())
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    # preflight set the fence on all three, and the events name it
    fence_events = {e["sysid"]: e for e in events if e["kind"] == "fence"}
    assert sorted(fence_events) == [1, 2, 3] and all(e["ok"] for e in fence_events.values())
    items = [e for e in events if e["kind"] == "preflight_item" and e["name"] == "fence polygon"]
    assert len(items) == 3 and all(i["ok"] for i in items)
    # the GCS saw vehicle 2 leave its setpoint and aborted; vehicle 2's own fence sent it home
    assert summary["abort_vehicles"] == [2], summary["abort_reason"]
    breaches = [b for b in summary["fence"]["breaches"] if not b["cleared"]]
    assert [b["sysid"] for b in breaches] == [2] and breaches[0]["mode_after"] == "RTL", breaches
    assert "its own fence" in summary["vehicles"]["2"] and "FENCE BREACH: sim-2" in p.stdout
    assert all(summary["vehicles"][s].startswith("landed, disarmed") for s in ("1", "2", "3")), summary["vehicles"]
    # on ground truth: all landed, none farther than the fence margin + 5 m beyond the workspace
    e0, e1, n0, n1 = m.workspace.bounds_enu()
    for s, tr in zip((1, 2, 3), _truth(tmp_path, m)):
        pos = tr["enu"]
        beyond = float(np.max(np.maximum.reduce([e0 - pos[:, 0], pos[:, 0] - e1, n0 - pos[:, 1], pos[:, 1] - n1])))
        print(f"vehicle {s}: {beyond:+.2f} m beyond the workspace at most, ends at {pos[-1].round(1)}")
        assert beyond <= m.execution.fence.margin + 5.0, (s, beyond)
        assert tr["landed"][-1] == 1 and tr["armed"][-1] == 0
        if s == 2:
            assert beyond > -m.execution.fence.margin - 0.5  # it did reach the fence
            assert "RTL" in set(tr["mode"][pos[:, 0] < e0 + 10])
    # the report of the flight says it too
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "report", str(log)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    page = check_report(log / "report", summary)
    assert page.cells["fence_breach.0"].startswith("sim-2 (sysid 2): Polygon fence breached, then RTL")
    # at_end: disable: each vehicle's own log has FENCE_ENABLE set back to 0 after landing
    assert set(summary["fence"]["at_end"].values()) == {"disabled and cleared"}, summary["fence"]["at_end"]
    for s in (1, 2, 3):
        logs = sorted((log / "onboard" / f"sim-{s}").glob("*.BIN"))
        assert logs, f"vehicle {s}: no on-board log downloaded"
        assert _last_param(logs[-1], "FENCE_ENABLE") == 0


def test_a_vehicle_that_refuses_the_fence_is_refused_by_name(tmp_path, bundle):
    log = tmp_path / "log"
    p = subprocess.run([sys.executable, "-m", "gcs.cli", "run", "--plan", str(bundle("bridge-rotation")), "--sim",
                        "--log", str(log), "--ready-delay", "1", "--quiet", "--preflight-wait", "10",
                        "--sim-refuse-param", "2:FENCE_ENABLE"],
                       cwd=ROOT, capture_output=True, text=True, timeout=200)
    assert p.returncode == 5, p.stdout + p.stderr  # refused at preflight
    assert "preflight NO: sim-2 (sysid 2): param FENCE_ENABLE - is 0, mission needs 1 (the write was not taken" \
        in p.stdout, p.stdout
    assert p.stdout.count("preflight NO") == 1, p.stdout  # the others hold theirs
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "statustext" and e["sysid"] == 2 and e["text"] == "Param write denied (FENCE_ENABLE)"
               for e in events)
    assert not any(e["kind"] == "command" and e["command"] == "arm" for e in events)
