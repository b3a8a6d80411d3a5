"""The whole flight on real ArduCopter SITL (skips, saying why, without the binary).

``formation-gcs sitl --ardupilot`` starts three real arducopter instances at the start slots and
``formation-gcs run --fleet`` flies the mission on them: preflight sets the proven return
parameters under the firmware's own names, the transition's t1–t4 come within a second of the
plan, the vehicles' own messages and mode names reach the logs, and everyone comes home.
"""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys

import pytest

from .return_flights import ROOT
from .sitl_cli import sitl_cli
from .test_flight_report import check_tlogs

MISSION = str(ROOT / "missions" / "bridge-alignment.yaml")


@pytest.mark.slow
def test_alignment_mission_flies_on_real_arducopter_sitl(tmp_path):
    from sitl.fleet import find_arducopter

    binary = find_arducopter()
    if binary is None:
        pytest.skip("no ArduPilot SITL: put arducopter on PATH or set ARDUPILOT_SITL to run this test")
    fleet_file = tmp_path / "fleet.yaml"
    with sitl_cli(MISSION, fleet_file, "--ardupilot", binary):
        assert fleet_file.exists(), "the SITL fleet never became ready"
        log = tmp_path / "log"
        run = subprocess.run([sys.executable, "-m", "gcs.cli", "run", MISSION, "--fleet", str(fleet_file),
                              "--log", str(log), "--preflight-wait", "120"], cwd=ROOT, capture_output=True,
                             text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    summary = json.loads((log / "summary.json").read_text())
    assert summary["outcome"] == "completed" and not summary["crashed"]
    for tr in summary["transitions"]:
        for key, planned in tr["planned"].items():
            assert abs(tr["actual"][key] - planned) < 1.0, (key, tr)
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    items = {(e["sysid"], e["name"]): e for e in events if e["kind"] == "preflight_item"}
    proof = summary["return_proof"]
    for sysid in (1, 2, 3):
        slot = sysid - 1
        assert items[(sysid, "param RTL_ALT")]["ok"]
        assert f"is {proof['rtl_heights_m'][slot] * 100:g}" in items[(sysid, "param RTL_ALT")]["reason"]
        assert f"is {proof['fs_gcs_timeouts_s'][slot]:g}" in items[(sysid, "param FS_GCS_TIMEOUT")]["reason"]
        # the fence the firmware holds (uploaded and read back), live
        assert items[(sysid, "fence polygon")]["ok"], items[(sysid, "fence polygon")]
        assert items[(sysid, "param FENCE_ENABLE")]["reason"] == "is 1"
        assert items[(sysid, "param FENCE_ALT_MAX")]["ok"]
        # ArduCopter lowers an RTL above FENCE_ALT_MAX - FENCE_MARGIN: the staggered heights must survive
        with open(log / f"telemetry-{sysid}.csv") as fh:
            rtl_up = [float(r["up"]) for r in csv.DictReader(fh) if r["mode"] == "RTL" and r["up"] not in ("", "nan")]
        assert max(rtl_up) > proof["rtl_heights_m"][slot] - 1.0, (sysid, max(rtl_up), proof["rtl_heights_m"])
    texts = [e["text"] for e in events if e["kind"] == "statustext"]
    assert any("Arming motors" in t or "ArduCopter" in t for t in texts), texts[:20]
    with open(log / "telemetry-1.csv") as fh:
        modes = {row["mode"] for row in csv.DictReader(fh)}
    assert {"GUIDED", "RTL"} <= modes, modes
    assert summary["vehicles"] == {"1": "landed, disarmed", "2": "landed, disarmed", "3": "landed, disarmed"}
    check_tlogs(log)  # the real firmware's traffic, both ways, in each vehicle's .tlog
    # the planned pictures, taken by the firmware's own camera (CAM1_TYPE 1) and each confirmed by
    # its CAMERA_FEEDBACK; the feedback's heading is the firmware's, toward the picture's surface
    photos = summary["photos"]
    assert photos["planned"] >= 10 and photos["confirmed"] == photos["planned"] and photos["missing"] == 0, photos
    with open(log / "photos.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == photos["planned"] and len({(r["vehicle"], r["img_idx"]) for r in rows}) == len(rows)
    worst = max(abs((float(r["yaw_deg"]) - float(r["planned_yaw_deg"]) + 180.0) % 360.0 - 180.0) for r in rows)
    assert worst <= 5.0, worst  # 1.8 deg on 2026-12-23 (0.25 s lead); 15.3 deg without it
    # the gimbal: preflight pointed each at -30 deg and the firmware reported it there
    # (GIMBAL_DEVICE_ATTITUDE_STATUS, asked by SET_MESSAGE_INTERVAL); at every picture it
    # reported the pitch asked, within the 3 deg preflight allows (a servo mount reports its angle to
    # the body, half a second old at worst: the GCS adds the vehicle's pitch then)
    for sysid in (1, 2, 3):
        g = items[(sysid, "gimbal answers")]
        assert g["ok"] and abs(float(re.search(r"reports (-?[\d.]+) deg", g["reason"])[1]) + 30.0) <= 3.0, g
    assert photos["gimbal"]["reported"] == photos["confirmed"] and photos["gimbal"]["worst_error_deg"] <= 3.0, photos
    assert all(r["gimbal_pitch_reported_deg"] != "" for r in rows)


SHIPPED = ["bridge-alignment", "bridge-rotation", "bridge-shrink", "bridge-two-gaps", "bridge-three-gaps"]


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_mission_completes_and_ends_disarmed_on_real_sitl_in_wind(name, tmp_path):
    """Issue 31: in 6 m/s wind (turbulence 2) on real arducopter every shipped mission completes
    and every vehicle ends on the ground disarmed, by the firmware's own word (its last
    heartbeat in the telemetry CSV), and the run exits 0.  Before the wind profile stopped at
    the ground (sitl/conditions.py) the three-gap mission left all three armed in RTL."""
    from sitl.fleet import find_arducopter

    binary = find_arducopter()
    if binary is None:
        pytest.skip("no ArduPilot SITL: put arducopter on PATH or set ARDUPILOT_SITL to run this test")
    mission = str(ROOT / "missions" / f"{name}.yaml")
    fleet_file, log = tmp_path / "fleet.yaml", tmp_path / "log"
    with sitl_cli(mission, fleet_file, "--ardupilot", binary, "--wind", "6@200,turb=2"):
        assert fleet_file.exists(), "the SITL fleet never became ready"
        run = subprocess.run([sys.executable, "-m", "gcs.cli", "run", mission, "--fleet", str(fleet_file),
                              "--log", str(log), "--preflight-wait", "120", "--quiet"], cwd=ROOT,
                             capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    summary = json.loads((log / "summary.json").read_text())
    assert summary["outcome"] == "completed" and not summary["crashed"] and summary["left_armed"] == {}
    assert all(v.startswith("landed, disarmed") for v in summary["vehicles"].values()), summary["vehicles"]
    for sysid in (1, 2, 3):
        with open(log / f"telemetry-{sysid}.csv") as fh:
            last = [r for r in csv.DictReader(fh) if r["armed"] in ("True", "False")][-1]
        assert last["armed"] == "False" and last["landed"] == "ON_GROUND", (sysid, last)
    from planning.mission_files import load_mission

    assert summary["min_separation_m"] >= 2 * load_mission(mission).constraints.r_q


@pytest.mark.slow
def test_solo_shaped_sitl_fleet_all_system_id_1_on_mavlink1_flies_the_alignment_mission(tmp_path):
    """``sitl --ardupilot --firmware solo``: three real arducopter instances, every one system id
    1 with its telemetry port on MAVLink 1 (SERIAL0_PROTOCOL 1), flown as one fleet through the
    link adapter.  ArduCopter 4.7 takes a fence only through the mission protocol, which MAVLink 1
    cannot carry, so this flight has the on-board fence off (preflight refuses it by name
    otherwise: test_solo_links); the GCS's own geofence rule still watches."""
    import yaml

    from sitl.fleet import find_arducopter

    from .gcs_helpers import assert_only_mavlink1_to_the_vehicles

    binary = find_arducopter()
    if binary is None:
        pytest.skip("no ArduPilot SITL: put arducopter on PATH or set ARDUPILOT_SITL to run this test")
    mission = yaml.safe_load((ROOT / "missions" / "bridge-alignment.yaml").read_text())
    mission["site"] = str(ROOT / "missions" / mission["site"])
    mission.setdefault("execution", {}).setdefault("fence", {})["enabled"] = False
    path = tmp_path / "solo-alignment.yaml"
    path.write_text(yaml.safe_dump(mission))
    fleet_file = tmp_path / "fleet.yaml"
    with sitl_cli(str(path), fleet_file, "--ardupilot", binary, "--firmware", "solo"):
        assert fleet_file.exists(), "the SITL fleet never became ready"
        listed = yaml.safe_load(fleet_file.read_text())["vehicles"]
        assert [v["sysid"] for v in listed] == [1, 1, 1] and {v["mavlink"] for v in listed} == {1}, listed
        log = tmp_path / "log"
        run = subprocess.run([sys.executable, "-m", "gcs.cli", "run", str(path), "--fleet", str(fleet_file),
                              "--log", str(log), "--preflight-wait", "120"], cwd=ROOT, capture_output=True,
                             text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    summary = json.loads((log / "summary.json").read_text())
    assert summary["outcome"] == "completed" and not summary["crashed"]
    for tr in summary["transitions"]:
        for key, planned in tr["planned"].items():
            assert abs(tr["actual"][key] - planned) < 1.0, (key, tr)
    links = summary["links"]
    assert [links[k]["wire_sysid"] for k in sorted(links)] == [1, 1, 1]
    assert all(links[k]["mavlink_heard"] == 1 and links[k]["autopilot"]["firmware"].startswith("ArduCopter 4.7")
               for k in links), links
    assert summary["vehicles"] == {"1": "landed, disarmed", "2": "landed, disarmed", "3": "landed, disarmed"}
    assert_only_mavlink1_to_the_vehicles(log, 3)
    # 4.7 reports its gimbal only in GIMBAL_DEVICE_ATTITUDE_STATUS, whose id (285) MAVLink 1 cannot
    # carry: preflight says the pointing cannot be confirmed, and passes (the pictures still are)
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    notes = [e for e in events if e["kind"] == "preflight_item" and e["name"] == "gimbal answers"]
    assert len(notes) == 3 and all(e["ok"] and "pitch is not reported" in e["reason"] for e in notes), notes
    assert summary["photos"]["confirmed"] == summary["photos"]["planned"] and summary["photos"]["gimbal"]["reported"] == 0


@pytest.mark.slow
def test_the_days_wind_is_ardupilot_sitls_own_parameters(tmp_path):
    """``sitl --ardupilot --wind`` writes SIM_WIND_* into each instance's parameter file, and the
    running firmware reports them back (PARAM_VALUE) after boot."""
    import re
    from pathlib import Path

    import yaml
    from pymavlink import mavutil

    from sitl.fleet import find_arducopter

    binary = find_arducopter()
    if binary is None:
        pytest.skip("no ArduPilot SITL: put arducopter on PATH or set ARDUPILOT_SITL to run this test")
    fleet_file = tmp_path / "fleet.yaml"
    want = {"SIM_WIND_SPD": 5.0, "SIM_WIND_DIR": 270.0, "SIM_WIND_T": 0.0, "SIM_WIND_T_ALT": 1.0,
            "SIM_GPS1_ACC": 1.2}
    with sitl_cli(MISSION, fleet_file, "--ardupilot", binary, "--wind", "5@270,gust=8", "--gnss", "standalone") as p:
        assert fleet_file.exists(), "the SITL fleet never became ready"
        lines = []
        while not lines or "fleet file written" not in lines[-1]:
            lines.append(p.stdout.readline())
            assert lines[-1], "".join(lines)
        said = next(ln for ln in lines if ln.startswith("ArduPilot SITL conditions:"))
        assert "SIM_WIND_SPD 5, SIM_WIND_DIR 270" in said
        assert any("no discrete gusts" in ln for ln in lines)
        folder = Path(re.search(r"parameter files (\S+)/vehicle-N", said).group(1))
        turb = None
        for n in (1, 2, 3):
            text = (folder / f"vehicle-{n}" / "formation.parm").read_text()
            for name, value in want.items():
                assert f"{name} {value:g}\n" in text, (n, name, text)
            turb = float(re.search(r"SIM_WIND_TURB (\S+)", text).group(1))
        assert turb is not None and turb > 1.5  # the gusts folded into the turbulence
        port = int(yaml.safe_load(fleet_file.read_text())["vehicles"][0]["url"].rsplit(":", 1)[1])
        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
        try:
            assert m.wait_heartbeat(timeout=60) is not None
            got = {}
            for name in [*want, "SIM_WIND_TURB"]:
                for _ in range(5):
                    m.mav.param_request_read_send(m.target_system, m.target_component, name.encode(), -1)
                    msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
                    while msg is not None and msg.param_id != name:
                        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
                    if msg is not None:
                        got[name] = msg.param_value
                        break
        finally:
            m.close()
    for name, value in want.items():
        assert got.get(name) == pytest.approx(value, abs=1e-3), (name, got)
    assert got["SIM_WIND_TURB"] == pytest.approx(turb, abs=1e-3)


@pytest.mark.slow
async def test_real_arducopter_takes_the_key_and_then_refuses_unsigned_commands(planned, tmp_path):
    """Three real arducopter instances with their GCS link on SERIAL2 (MAVLink channel 1, as a
    telemetry radio is: ArduPilot takes unsigned frames on channel 0 whatever the key).  Vehicles
    1 and 2 get keys: preflight installs them with SETUP_SIGNING and the firmware then signs its
    frames.  An unsigned force-arm to each (sent from the adapter's own socket: a SITL
    ``udpclient`` link takes frames from no other address) arms only the vehicle without a key."""
    import asyncio
    import os

    import yaml

    from gcs.link.fleet_file import load_fleet
    from gcs.sim.fleet_launch import build_specs, start_slot_homes
    from gcs.runs.mission_run import FlightSession
    from gcs.flight.preflight import run_preflight
    from pymavlink.dialects.v20 import ardupilotmega as M
    from sitl.fleet import ArduPilotFleet, find_arducopter

    binary = find_arducopter()
    if binary is None:
        pytest.skip("no ArduPilot SITL: put arducopter on PATH or set ARDUPILOT_SITL to run this test")
    os.environ.setdefault("MAVLINK20", "1")
    mp = planned("bridge-alignment")
    fleet = ArduPilotFleet(build_specs(start_slot_homes(mp.mission, mp=mp)), binary=binary, telemetry_serial=2)
    with fleet:
        d = fleet.fleet_dict()
        for v in d["vehicles"][:2]:
            v["key"] = f"keys/{v['name']}.key"
        fleet_file = tmp_path / "fleet.yaml"
        fleet_file.write_text(yaml.safe_dump(d))
        made = subprocess.run([sys.executable, "-m", "gcs.cli", "keys", "new", "--fleet", str(fleet_file)],
                              capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert made.returncode == 0, made.stderr
        cfg = load_fleet(fleet_file)
        async with FlightSession(mp, cfg, tmp_path / "log") as ex:
            report = await run_preflight(ex.link, mp, wait_s=120.0)
            items = {(i.vehicle.split(" ")[0], i.name): i for i in report.items}
            for name in (d["vehicles"][0]["name"], d["vehicles"][1]["name"]):
                assert items[(name, "signing")].ok, [str(i) for i in report.items if i.name == "signing"]
            health = ex.link.link_health()
            assert [health[v["name"]]["signing"] for v in d["vehicles"]] == ["signed both ways", "signed both ways",
                                                                              None], health
            mav = M.MAVLink(None, srcSystem=cfg.gcs_sysid, srcComponent=190)
            for leg in ex.link.relay.legs:
                arm = mav.command_long_encode(leg.wire_sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196,
                                              0, 0, 0, 0, 0).pack(mav)
                for _ in range(3):
                    leg.vehicle_sock.sendto(arm, leg.vehicle_addr)
            await asyncio.sleep(3.0)
            armed = {st.name: st.armed for st in ex.link.by_slot()}
            third = d["vehicles"][2]["name"]
            if armed[third]:
                await ex.link.command(ex.link.by_slot()[2].sysid, "disarm", lambda v: v.action.disarm())
    assert armed == {d["vehicles"][0]["name"]: False, d["vehicles"][1]["name"]: False, third: True}, armed
