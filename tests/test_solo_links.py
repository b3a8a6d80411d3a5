"""Three Solos as they come (issue 25): every vehicle system id 1, MAVLink 1 on its link.

The link adapter (gcs.link.link_adapter) on its own over UDP loopback, the fleet file's refusals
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

from gcs.link.fleet_file import parse_fleet
from gcs.sim.fleet_launch import build_specs, start_slot_homes
from gcs.link.link_adapter import LinkAdapter
from gcs.runs.mission_run import FlightSession, fly
from sitl.fleet import SimFleet
from wire.reframe import MAGIC_V1, MAGIC_V2

from .cli_in_process import cli
from .gcs_helpers import assert_only_mavlink1_to_the_vehicles, clock_diagnosis, fly_sim, judge_completed
from .load import slowdown
from .test_flight_report import judge_the_pictures_on_truth
from .truth import common_grid, sim_stalled_s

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
    carry is dropped, counted and named; the adapter's own round-trip probe (TIMESYNC, MAVLink 1)
    is answered and measured, and its answer not passed to MAVSDK; the tlog holds the wire."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    events = []
    adapter = LinkAdapter(tmp_path, on_event=lambda kind, f: events.append((kind, f)))
    url = adapter.add("solo-3", 3, f"udpout://127.0.0.1:{vehicle.getsockname()[1]}", wire_sysid=1, mavlink="1")
    adapter.start()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # plays MAVSDK: udpin on the port the adapter gave it
    gcs.bind(("127.0.0.1", int(url.rsplit(":", 1)[1])))
    to_adapter = adapter.legs[0].gcs_sock.getsockname()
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
        probes = [m for d in _recv_all(vehicle, 1.5) for m in (v2.MAVLink(None).parse_buffer(d) or [])]
        assert probes and all(m.get_type() == "TIMESYNC" and m.tc1 == 0 and m.get_msgbuf()[0] == MAGIC_V1
                              for m in probes), probes
        vehicle.sendto(solo.timesync_encode(123456789, probes[-1].ts1).pack(solo, force_mavlink1=True),
                       to_adapter_vehicle)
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
    assert stats["solo-3"]["rtt_samples"] == 1 and 0 < stats["solo-3"]["rtt_ms"] < 1500
    dropped = [f for k, f in events if k == "link_dropped"]
    assert len(dropped) == 1 and "mission_type" in dropped[0]["reason"] and dropped[0]["vehicle"] == "solo-3"
    conn = mavutil.mavlink_connection(str(tmp_path / "vehicle-3.tlog"))
    logged = []
    while (m := conn.recv_match()) is not None:
        logged.append(m)
    assert [m.get_type() for m in logged if m.get_type() != "TIMESYNC"] == ["HEARTBEAT", "COMMAND_LONG", "HEARTBEAT"]
    assert all(m.get_msgbuf()[0] == MAGIC_V1 for m in logged)  # the wire, as it crossed


def test_auto_follows_what_the_vehicle_sends(tmp_path):
    """``mavlink: auto``: MAVLink 1 until the vehicle is heard, then what its frames say."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    adapter = LinkAdapter(None)
    url = adapter.add("v", 2, f"udpout://127.0.0.1:{vehicle.getsockname()[1]}", mavlink="auto")
    adapter.start()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # plays MAVSDK: udpin on the port the adapter gave it
    gcs.bind(("127.0.0.1", int(url.rsplit(":", 1)[1])))
    to_adapter = adapter.legs[0].gcs_sock.getsockname()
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
    assert [b[0] for b in before] == [MAGIC_V1] and {b[0] for b in after} == {MAGIC_V2}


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
    args = ["run", str(ROOT / "missions" / "bridge-alignment.yaml"), "--fleet", str(_fleet_file(tmp_path, **second))]
    if "url" in second:  # a process of its own, as a user runs it; the others in this one
        p = subprocess.run([sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, timeout=120,
                           cwd=ROOT)
    else:
        p = cli(*args)
    assert p.returncode == 2, p.stdout + p.stderr
    err = [line for line in (p.stdout + p.stderr).splitlines() if line.strip()]
    assert len(err) == 1 and says in err[0], err


def test_three_vehicles_on_system_id_1_are_one_fleet_of_three(tmp_path):
    from gcs.link.fleet_file import load_fleet

    cfg = load_fleet(_fleet_file(tmp_path))
    assert [v.wire_sysid for v in cfg.vehicles] == [1, 1, 1]
    assert sorted(v.sysid for v in cfg.vehicles) == [1, 2, 3]  # fleet-unique inside the GCS
    assert cfg.shares_sysids
    assert cfg.vehicles[1].label == "solo-2 (sysid 1 at udpin://127.0.0.1:14562)"


async def _starve_once(ex) -> None:
    """Hold the GCS's event loop 0.45 s (a blocking call, as a starved process is), 10 s into
    the mission clock."""
    import asyncio

    deadline = time.monotonic() + 120.0
    while ex.clock < 10.0 and time.monotonic() < deadline:
        await asyncio.sleep(0.05)
    time.sleep(0.45)


# through MAVSDK, the link adapter and UDP (the real path) for the alignment (with its stall) and
# the two gaps (a turn, then a shrink); on simulated time for the rest, whose subject there is the
# GCS flying Solo-shaped vehicles (the old firmware's parameters and fence, MAVLink 1 frames, no
# h_acc), which a fast run flies unchanged: the adapter's wire is the same whatever the mission
SOLO_FLIGHTS = [("bridge-alignment", False), ("bridge-rotation", True), ("bridge-shrink", True),
                ("bridge-two-gaps", False), ("bridge-three-gaps", True), ("bridge-deck", True)]


@pytest.mark.slow
@pytest.mark.parametrize("name, fast", SOLO_FLIGHTS, ids=[f"{n}-{'fast' if f else 'mavsdk'}" for n, f in SOLO_FLIGHTS])
async def test_a_solo_fleet_flies_every_shipped_mission_with_only_mavlink1_on_its_wire(name, fast, planned, tmp_path):
    """Three simulated Solos (OpenSolo 4: ArduCopter 4.0, the old parameter names, all system id
    1, MAVLink 1, answering MAVLink 2 in MAVLink 2 as ArduPilot does) fly each shipped mission to
    completion with the on-board fence up through FENCE_POINT, judged on ground truth with
    t1..t4 within 0.1 s of plan (scaled by the machine's slowdown); the tlogs show not one
    MAVLink 2 frame crossed a vehicle's wire
    (so none ever switched to MAVLink 2; on simulated time, where there is no adapter and no
    tlog, each vehicle says so itself).  On the alignment the GCS's event loop is also
    starved once for 0.45 s, inside GUID_TIMEOUT (0.5 s): the vehicles' targets run on with the
    last velocity, the clock runs on with them, and the flight keeps the same bound."""
    mp = planned(name)
    flight = await fly_sim(mp, tmp_path, firmware="solo", end_action="land", fast=fast,
                           operator=_starve_once if name == "bridge-alignment" else None)
    if name == "bridge-alignment":
        # a clock that ran on by two ticks only would have lost 0.35 s of the 0.45 here
        assert flight.summary["stalled_s"] < 0.25, clock_diagnosis(flight.summary)
    # 0.1 s on a machine as fast as at the session's start, net of the seconds a starved process
    # lost: the GCS's beyond GUID_TIMEOUT (a late tick runs the clock on as far as the vehicles'
    # targets ran on, GUID_TIMEOUT at most, so it arrives late by the rest of the stall) and the
    # worst simulated vehicle's during the mission (its physics flew that much less, it fell
    # behind its setpoints and the clock waited for it at the next gate). Fresh-clone CIs on
    # 2026-12-23 saw t1 0.24, 0.83 and 2.74 s late, and t4 1.33 s late with GCS stalls of up to
    # 0.54 s, when a late tick still ran the clock on by two ticks only (the vehicles ahead of
    # their next setpoint, the clock slowed for them); a link that delays or drops setpoints
    # shows here, a loaded machine does not
    (start,) = flight.events_of("mission_start")
    (end,) = flight.events_of("complete")
    stalled = flight.summary["stalled_s"] + sim_stalled_s(flight.truth, start["t"], end["t"])
    assert stalled < 2.0, f"the flight's processes were stalled for {stalled:.2f} s: machine too loaded to judge"
    judge_completed(flight, mp, t_tol=0.1 * slowdown() + stalled)
    s = flight.summary
    if not fast:
        links = s["links"]
        assert sorted(int(k) for k in links) == [1, 2, 3]
        assert [links[k]["wire_sysid"] for k in sorted(links)] == [1, 1, 1]
        assert all(links[k]["mavlink_heard"] == 1 and links[k]["foreign"] == {} for k in links), links
        assert all(links[k]["autopilot"]["firmware"] == "ArduCopter 4.0.7" for k in links), links
    else:  # every vehicle still speaks MAVLink 1: not one MAVLink 2 frame reached it
        assert flight.wire == {n: {"mavlink": 1, "v2_heard": 0} for n in (1, 2, 3)}, flight.wire
    # the positioning judged h_acc from the fix, and said so (GPS_RAW_INT over MAVLink 1 has none)
    assert all(v["h_acc_judged_from_fix"] for v in s["positioning"]["vehicles"].values())
    judged = [e for e in flight.events_of("preflight_item") if e["name"] == "positioning"]
    assert judged and all("h_acc not reported (MAVLink 1 link has no h_acc)" in e["reason"] for e in judged), judged
    # the fence went up by FENCE_POINT on each, was read back point by point, and was enabled
    fence = [e for e in flight.events_of("preflight_item") if e["name"] == "fence polygon"]
    assert len(fence) == 3 and all(e["ok"] and "by FENCE_POINT + FENCE_TOTAL" in e["reason"] for e in fence), fence
    enabled = [e for e in flight.events_of("preflight_item") if e["name"] == "param FENCE_ENABLE"]
    assert len(enabled) == 3 and all(e["ok"] and e["reason"] == "is 1" for e in enabled), enabled
    if not fast:
        assert_only_mavlink1_to_the_vehicles(tmp_path / "log", 3)
    # every mission's pictures, over MAVLink 1: each triggered and confirmed by CAMERA_FEEDBACK and
    # judged on the true pose it was taken from, coverage within 5 points of the plan's
    judge_the_pictures_on_truth(tmp_path / "log", tmp_path / "truth", mp)
    kinds = {e["kind"] for e in flight.events}
    assert {"preflight", "phase", "command", "mission_start", "complete", "down"} <= kinds
    assert ("transition" in kinds) == bool(mp.trajectories.transitions)  # the deck's has none
    if name == "bridge-three-gaps":
        # three gaps, all three shapes, turns and a return west (this is its one complete flight)
        assert [t["gap"] for t in s["transitions"]] == ["4-5", "9-8", "2-1"]
        t0 = flight.events_of("mission_start")[0]["t"]
        grid, pos = common_grid(flight.truth)
        for tr in (t for t in mp.trajectories.transitions if t.shape.kind == "rotation"):
            # in the rotation the triangle stands up: UAV2/UAV3 at different heights while holding the shape
            hold = (grid - t0 > tr.t2 + 0.3) & (grid - t0 < tr.t3 - 0.1)
            assert hold.any()
            assert np.abs(pos[1, hold, 2] - pos[2, hold, 2]).min() > 3.0


@pytest.mark.slow
async def test_preflight_refuses_the_fence_of_a_47_vehicle_on_a_mavlink1_link_by_name(planned, tmp_path):
    """ArduCopter 4.7 takes a fence only through the mission protocol (FENCE_POINT is compiled
    out), which MAVLink 1 cannot carry: on such a link preflight refuses the fence by name, says
    what to do, and arms nothing; the vehicles on MAVLink 2 take it."""
    mp = planned("bridge-alignment")
    specs = build_specs(start_slot_homes(mp.mission, mp=mp))
    specs[0].mavlink = 1
    fleet = SimFleet(specs, firmware="4x", ready_delay=1.0)
    with fleet:
        assert fleet.wait_ready(20) == []
        cfg = parse_fleet(fleet.fleet_dict())
        async with FlightSession(mp, cfg, tmp_path / "log") as ex:
            res = await fly(ex, preflight_wait=4.0)
    assert res.outcome == "refused" and res.exit_code == 5
    bad = [str(i) for i in ex.preflight_report.failures]
    fence = [b for b in bad if "): fence polygon - " in b]
    assert len(fence) == 1 and "sim-1" in fence[0], bad
    assert ("ArduCopter 4.7.0 (dev) takes a fence only through the mission protocol, which a MAVLink 1 link cannot "
            "carry" in fence[0] and "execution.fence.enabled: false" in fence[0]), fence
    assert all(" at 0x" not in b for b in bad)
    ok = [i for i in ex.preflight_report.items if i.name == "fence polygon" and i.ok]
    assert len(ok) == 2 and all("by mission protocol" in i.reason for i in ok), ok
    events = [json.loads(x) for x in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    assert not [e for e in events if e["kind"] == "command" and e.get("command") in ("arm", "takeoff")]


def test_the_firmware_decides_how_the_fence_goes_up_and_which_parameter_names_it_has():
    """From AUTOPILOT_VERSION's fields: the stock Solo's 3.3 has no polygon fence, OpenSolo's 4.0
    takes FENCE_POINT over MAVLink 1 and the mission protocol over MAVLink 2, 4.7 only the
    mission protocol; the old parameter names until 4.7; a missing capability is named."""
    from gcs.link.autopilot import Autopilot
    from gcs.link.fence_point import fence_points

    def ap(major, minor, patch=0, caps=0b1_1111_1111):
        return Autopilot.from_message({"flight_sw_version": (major << 24) | (minor << 16) | (patch << 8) | 255,
                                       "capabilities": caps})

    stock, opensolo, new = ap(3, 3), ap(4, 0, 7), ap(4, 7)
    assert stock.firmware == "ArduCopter 3.3.0" and opensolo.firmware == "ArduCopter 4.0.7"
    assert stock.fence_protocol(True)[0] is None and "has no polygon fence" in stock.fence_protocol(True)[1]
    assert ap(3, 5).fence_protocol(True)[0] == ap(3, 5).fence_protocol(False)[0] == "fence_point"
    assert opensolo.fence_protocol(True)[0] == "fence_point" and opensolo.fence_protocol(False)[0] == "mission"
    assert new.fence_protocol(False)[0] == "mission"
    via, why = new.fence_protocol(True)
    assert via is None and "a MAVLink 1 link cannot carry (mission_type)" in why
    assert (stock.param_generation, opensolo.param_generation, new.param_generation) == ("solo", "solo", "4x")
    assert Autopilot().fence_protocol(True)[0] is None and Autopilot().fence_protocol(False)[0] == "mission"
    assert ap(4, 0, caps=0).missing() == ["SET_POSITION_TARGET_LOCAL_NED"] and opensolo.missing() == []
    assert "SET_POSITION_TARGET_LOCAL_NED" in opensolo.describe()
    # FENCE_POINT items: the return point, the vertices, the first vertex again
    square = [(-35.0, 149.0), (-35.0, 149.001), (-35.001, 149.001), (-35.001, 149.0)]
    pts = fence_points(square)
    assert len(pts) == 6 and pts[1:-1] == square and pts[-1] == square[0]
    assert pts[0] == pytest.approx((-35.0005, 149.0005))
    with pytest.raises(ValueError, match="at least 3 vertices"):
        fence_points(square[:2])


def test_a_second_sender_claiming_the_vehicles_id_does_not_take_its_link(tmp_path):
    """udpin: the vehicle is where its own frames come from.  Another address sending frames with
    its system id while it is alive (a stranger spoofing it, another fleet's vehicle) is not
    passed to MAVSDK, does not receive the GCS's commands, and is named (``link_impostor``)."""
    events = []
    adapter = LinkAdapter(None, on_event=lambda kind, f: events.append((kind, f)))
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    url = adapter.add("solo-1", 1, f"udpin://127.0.0.1:{port}", mavlink="2")
    adapter.start()
    real, impostor, gcs = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3))
    for s in (real, impostor):
        s.bind(("127.0.0.1", 0))
    gcs.bind(("127.0.0.1", int(url.rsplit(":", 1)[1])))  # plays MAVSDK: udpin on the port the adapter gave it
    impostor_at = f"127.0.0.1:{impostor.getsockname()[1]}"
    to_adapter = adapter.legs[0].gcs_sock.getsockname()
    mav, mavsdk = v2.MAVLink(None, srcSystem=1, srcComponent=1), v2.MAVLink(None, srcSystem=245, srcComponent=190)
    try:
        gcs.sendto(mavsdk.heartbeat_encode(6, 8, 0, 0, 4).pack(mavsdk), to_adapter)  # MAVSDK is heard first
        time.sleep(0.2)
        real.sendto(mav.heartbeat_encode(2, 3, 81, 0, 3).pack(mav), ("127.0.0.1", port))
        time.sleep(0.2)
        impostor.sendto(mav.heartbeat_encode(2, 3, 209, 4, 3).pack(mav), ("127.0.0.1", port))
        at_gcs = _recv_all(gcs, 0.4)
        gcs.sendto(mavsdk.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(mavsdk), to_adapter)
        to_real, to_impostor = _recv_all(real, 0.4), _recv_all(impostor, 0.4)
    finally:
        stats = adapter.stop()
        for s in (real, impostor, gcs):
            s.close()
    heard = [m for d in at_gcs for m in (v2.MAVLink(None).parse_buffer(d) or [])]
    assert [m.base_mode for m in heard if m.get_type() == "HEARTBEAT"] == [81], heard  # the real one only
    commands = [m for d in to_real for m in (v2.MAVLink(None).parse_buffer(d) or []) if m.get_type() == "COMMAND_LONG"]
    assert len(commands) == 1 and to_impostor == []
    named = [f for k, f in events if k == "link_impostor"]
    assert len(named) == 1 and named[0]["vehicle"] == "solo-1" and named[0]["source"] == impostor_at, events
    assert stats["solo-1"]["impostors"] == {impostor_at: 1}
