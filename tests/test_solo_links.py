"""Three Solos as they come (issue 25): every vehicle system id 1, MAVLink 1 on its link.

The link adapter (gcs.link_adapter) on its own over UDP loopback, the fleet file's refusals
through the CLI, and a whole flight of a Solo-shaped simulated fleet judged on ground truth with
its wire captured (the tlogs hold what crossed each vehicle's link)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as v2

from gcs.link_adapter import LinkAdapter
from wire.reframe import MAGIC_V1, MAGIC_V2

from .gcs_helpers import SIM_FAST
from .truth import common_grid, load_truth, min_separation, obstacle_intrusions

ROOT = Path(__file__).resolve().parents[1]


def _recv_all(sock: socket.socket, seconds: float) -> list[bytes]:
    out, deadline = [], time.monotonic() + seconds
    sock.settimeout(0.05)
    while time.monotonic() < deadline:
        try:
            out.append(sock.recvfrom(65535)[0])
        except socket.timeout:
            continue
    return out


def test_the_adapter_gives_a_sysid_1_mavlink1_vehicle_its_fleet_id_and_speaks_it_only_mavlink1(tmp_path):
    """Toward MAVSDK the vehicle (own id 1, MAVLink 1) is system 3 in MAVLink 2; toward the
    vehicle a command for system 3 arrives as MAVLink 1 for system 1; a message MAVLink 1 cannot
    carry is dropped, counted and named; the tlog holds the wire."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    events = []
    adapter = LinkAdapter(tmp_path, on_event=lambda kind, f: events.append((kind, f)))
    url = adapter.add("solo-3", 3, f"udpout://127.0.0.1:{vehicle.getsockname()[1]}", wire_sysid=1, mavlink="1")
    adapter.start()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    to_adapter = ("127.0.0.1", int(url.rsplit(":", 1)[1]))
    solo = v2.MAVLink(None, srcSystem=1, srcComponent=1)
    mavsdk = v2.MAVLink(None, srcSystem=245, srcComponent=190)
    try:
        # MAVSDK speaks first (udpout): its heartbeat, a command for system 3, and a fence count
        # (MISSION_COUNT with mission_type 1: an extension MAVLink 1 lacks)
        gcs.sendto(mavsdk.heartbeat_encode(6, 8, 0, 0, 4).pack(mavsdk)
                   + mavsdk.command_long_encode(3, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mavsdk)
                   + mavsdk.mission_count_encode(3, 1, 4, 1).pack(mavsdk), to_adapter)
        got = _recv_all(vehicle, 0.5)
        # the vehicle answers in MAVLink 1: a heartbeat and GPS_RAW_INT (no h_acc in MAVLink 1)
        hb = solo.heartbeat_encode(2, 3, 81, 0, 3).pack(solo, force_mavlink1=True)
        assert hb[0] == MAGIC_V1
        vehicle.sendto(hb, to_adapter_vehicle := ("127.0.0.1", adapter.legs[0].vehicle_sock.getsockname()[1]))
        at_gcs = _recv_all(gcs, 0.5)
        del to_adapter_vehicle
    finally:
        stats = adapter.stop()
        gcs.close()
        vehicle.close()
    frames = b"".join(got)
    parser = mavutil.mavlink.MAVLink(None)
    to_vehicle = parser.parse_buffer(frames) or []
    assert [m.get_type() for m in to_vehicle] == ["HEARTBEAT", "COMMAND_LONG"]
    assert all(m.get_msgbuf()[0] == MAGIC_V1 for m in to_vehicle)  # nothing but MAVLink 1
    assert to_vehicle[1].target_system == 1 and to_vehicle[1].command == 400
    assert to_vehicle[1].get_srcSystem() == 245
    mine = mavutil.mavlink.MAVLink(None).parse_buffer(b"".join(at_gcs)) or []
    assert [m.get_type() for m in mine] == ["HEARTBEAT"]
    assert mine[0].get_srcSystem() == 3 and mine[0].get_msgbuf()[0] == MAGIC_V2
    assert stats["solo-3"]["dropped"] == {"MISSION_COUNT": 1}
    dropped = [f for k, f in events if k == "link_dropped"]
    assert len(dropped) == 1 and "mission_type" in dropped[0]["reason"] and dropped[0]["vehicle"] == "solo-3"
    conn = mavutil.mavlink_connection(str(tmp_path / "vehicle-3.tlog"))
    logged = []
    while (m := conn.recv_match()) is not None:
        logged.append(m)
    assert [m.get_type() for m in logged] == ["HEARTBEAT", "COMMAND_LONG", "HEARTBEAT"]
    assert all(m.get_msgbuf()[0] == MAGIC_V1 for m in logged)  # the wire, as it crossed


def test_auto_follows_what_the_vehicle_sends(tmp_path):
    """``mavlink: auto``: MAVLink 1 until the vehicle is heard, then what its frames say."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    adapter = LinkAdapter(None)
    url = adapter.add("v", 2, f"udpout://127.0.0.1:{vehicle.getsockname()[1]}", mavlink="auto")
    adapter.start()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    to_adapter = ("127.0.0.1", int(url.rsplit(":", 1)[1]))
    mavsdk = v2.MAVLink(None, srcSystem=245, srcComponent=190)
    veh = v2.MAVLink(None, srcSystem=2, srcComponent=1)
    try:
        gcs.sendto(mavsdk.heartbeat_encode(6, 8, 0, 0, 4).pack(mavsdk), to_adapter)
        before = _recv_all(vehicle, 0.4)
        vehicle.sendto(veh.heartbeat_encode(2, 3, 81, 0, 3).pack(veh),
                       ("127.0.0.1", adapter.legs[0].vehicle_sock.getsockname()[1]))
        time.sleep(0.3)
        gcs.sendto(mavsdk.heartbeat_encode(6, 8, 0, 0, 4).pack(mavsdk), to_adapter)
        after = _recv_all(vehicle, 0.4)
    finally:
        adapter.stop()
        gcs.close()
        vehicle.close()
    assert [b[0] for b in before] == [MAGIC_V1] and [b[0] for b in after] == [MAGIC_V2]


def _fleet_file(tmp_path: Path, **second) -> Path:
    vehicles = [{"name": "solo-1", "sysid": 1, "url": "udpin://127.0.0.1:14561", "slot": 0},
                {"name": "solo-2", "sysid": 1, "url": "udpin://127.0.0.1:14562", "slot": 1, **second},
                {"name": "solo-3", "sysid": 1, "url": "udpin://127.0.0.1:14563", "slot": 2}]
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump({"vehicles": vehicles}))
    return path


@pytest.mark.parametrize("second, says", [
    ({"url": "udpin://127.0.0.1:14561"}, "two vehicles on the same url udpin://127.0.0.1:14561"),
    ({"interface": "wlxnothere0"}, "no network interface 'wlxnothere0'"),
    ({"mavlink": 3}, "vehicles.1.mavlink: 3: Input should be 1, 2 or 'auto'"),
])
def test_bad_fleet_files_are_one_line_and_exit_2_before_anything_starts(tmp_path, second, says):
    p = subprocess.run([sys.executable, "-m", "gcs.cli", "run", str(ROOT / "missions" / "bridge-alignment.yaml"),
                        "--fleet", str(_fleet_file(tmp_path, **second))], capture_output=True, text=True, timeout=120,
                       cwd=ROOT)
    assert p.returncode == 2, p.stdout + p.stderr
    err = [line for line in (p.stdout + p.stderr).splitlines() if line.strip()]
    assert len(err) == 1 and says in err[0], err


def test_three_vehicles_on_system_id_1_are_one_fleet_of_three(tmp_path):
    from gcs.fleet_file import load_fleet

    cfg = load_fleet(_fleet_file(tmp_path))
    assert [v.wire_sysid for v in cfg.vehicles] == [1, 1, 1]
    assert sorted(v.sysid for v in cfg.vehicles) == [1, 2, 3]  # fleet-unique inside the GCS
    assert cfg.shares_sysids
    assert cfg.vehicles[1].label == "solo-2 (sysid 1 at udpin://127.0.0.1:14562)"


@pytest.mark.slow
def test_a_solo_shaped_fleet_flies_the_alignment_mission_with_only_mavlink1_on_its_wire(tmp_path):
    """Three simulated Solos (ArduCopter 3.3's parameter names and version, all system id 1,
    MAVLink 1, answering MAVLink 2 in MAVLink 2 as the Solo's firmware does) fly the alignment
    mission to completion, judged on ground truth; the tlogs show not one MAVLink 2 frame went
    to a vehicle, and no vehicle ever switched to MAVLink 2.  The on-board fence cannot go up
    over MAVLink 1 (preflight refuses it by name, tested below), so this mission flies without
    it; the GCS's own geofence rule still watches."""
    mission = yaml.safe_load((ROOT / "missions" / "bridge-alignment.yaml").read_text())
    mission["site"] = str(ROOT / "missions" / mission["site"])
    mission.setdefault("execution", {}).setdefault("fence", {})["enabled"] = False
    path = tmp_path / "solo-alignment.yaml"
    path.write_text(yaml.safe_dump(mission))
    log, truth_dir = tmp_path / "log", tmp_path / "truth"
    cmd = [sys.executable, "-m", "gcs.cli", "run", str(path), "--sim", "--firmware", "solo", "--log", str(log),
           "--truth-dir", str(truth_dir), "--ready-delay", "1"] + [a for p in SIM_FAST for a in ("--sim-param", p)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=500, cwd=ROOT)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]
    summary = json.loads((log / "summary.json").read_text())
    assert summary["outcome"] == "completed"
    links = summary["links"]
    assert sorted(int(k) for k in links) == [1, 2, 3]
    assert [links[k]["wire_sysid"] for k in sorted(links)] == [1, 1, 1]
    assert all(links[k]["mavlink_heard"] == 1 and links[k]["packets_in"] > 500 for k in links), links
    # the positioning judged h_acc from the fix, and said so (GPS_RAW_INT over MAVLink 1 has none)
    assert all(v["h_acc_judged_from_fix"] for v in summary["positioning"]["vehicles"].values())
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    judged = [e for e in events if e["kind"] == "preflight_item" and e["name"] == "positioning"]
    assert judged and all("h_acc not reported (MAVLink 1 link has no h_acc)" in e["reason"] for e in judged), judged
    # the wire: nothing but MAVLink 1 each way
    for n in (1, 2, 3):
        conn = mavutil.mavlink_connection(str(log / f"vehicle-{n}.tlog"))
        kinds = {1: 0, 2: 0}
        sources = set()
        while (m := conn.recv_match()) is not None:
            kinds[1 if m.get_msgbuf()[0] == MAGIC_V1 else 2] += 1
            sources.add(m.get_srcSystem())
        assert kinds[2] == 0 and kinds[1] > 1000, (n, kinds)
        assert 1 in sources and n not in sources - {1}  # on the wire the vehicle is system 1
    assert "MAVLink 2 heard" not in p.stdout + p.stderr
    # ground truth: separation, clearance, every vehicle down and disarmed
    mp_frame = None
    from planning.mission import load_mission

    m = load_mission(path)
    mp_frame = m.frame
    truths = [load_truth(truth_dir / f"truth-{n}.csv", mp_frame) for n in (1, 2, 3)]
    for n, tr in enumerate(truths):
        assert tr["landed"][-1] == 1 and tr["armed"][-1] == 0, f"UAV{n + 1} did not end landed and disarmed"
    _, pos = common_grid(truths)
    assert min_separation(pos) >= 2 * m.constraints.r_q
    assert obstacle_intrusions(pos, m.site(), m.constraints.r_q) == []
    (tr,) = summary["transitions"]
    for k, planned in tr["planned"].items():
        assert abs(tr["actual"][k] - planned) <= 0.1, (k, planned, tr["actual"][k])
    assert np.isfinite(summary["min_separation_m"])


@pytest.mark.slow
def test_preflight_refuses_the_on_board_fence_over_mavlink1_by_name(tmp_path):
    """The shipped alignment mission (fence enabled) on Solo-shaped vehicles: refused before
    anything arms, each vehicle's fence item saying why and what to do; no object reprs."""
    log = tmp_path / "log"
    cmd = [sys.executable, "-m", "gcs.cli", "run", str(ROOT / "missions" / "bridge-alignment.yaml"), "--sim",
           "--firmware", "solo", "--log", str(log), "--ready-delay", "1"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=400, cwd=ROOT)
    assert p.returncode == 5, p.stdout[-3000:] + p.stderr[-2000:]
    red = [line for line in p.stdout.splitlines() if line.startswith("  preflight NO: ")]
    fence = [line for line in red if "): fence polygon - " in line]
    assert len(fence) == 3 and all("MAVLink 1 link" in line and "execution.fence.enabled: false" in line for line in fence)
    # nothing else is red: only the fence polygon and the FENCE_ENABLE it leaves unset, per vehicle
    assert len(red) == 6 and sum("param FENCE_ENABLE - not set" in line for line in red) == 3, red
    assert all(" at 0x" not in line for line in red)
    assert not [e for e in map(json.loads, (log / "events.jsonl").read_text().splitlines())
                if e["kind"] == "command" and e.get("command") in ("arm", "takeoff")]
