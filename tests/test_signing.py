"""Signed links (issue 25, item 6): ``keys new`` makes owner-only keys, preflight installs them
with SETUP_SIGNING, the link adapter signs everything and, once the vehicle signs, drops what is
not signed.  A stranger in another process, on the vehicles' own ports, commands only the
vehicle that is not signed; the simulated vehicles check signatures with pymavlink's signing, as
ArduPilot does with the MAVLink C library's."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from gcs.link.fleet_file import load_fleet
from gcs.sim.fleet_launch import build_specs, start_slot_homes
from gcs.runs.mission_run import FlightSession
from gcs.flight.preflight import run_preflight
from sitl.fleet import SimFleet

from .cli_in_process import cli

ROOT = Path(__file__).resolve().parents[1]

# The stranger: unsigned MAVLink 2 from system 255 (the GCS's own id), as anyone on the Wi-Fi
# could send: force-arm and LOITER to each vehicle address given, a spoofed heartbeat of the
# vehicle's id to the GCS's port.  Prints the address it sent from.
STRANGER = r"""
import os, socket, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as M
gcs_port, targets = int(sys.argv[1]), [(a.rsplit(":", 1)[0], int(a.rsplit(":", 1)[1]), int(s))
                                       for a, s in (x.split("/") for x in sys.argv[2:])]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(f"127.0.0.1:{s.getsockname()[1]}", flush=True)
mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
for _ in range(5):
    for host, port, sysid in targets:
        s.sendto(mav.command_long_encode(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0).pack(mav),
                 (host, port))
        s.sendto(mav.set_mode_encode(sysid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5).pack(mav), (host, port))
    spoof = M.MAVLink(None, srcSystem=1, srcComponent=1)
    s.sendto(spoof.heartbeat_encode(2, 3, 0, 0, 4).pack(spoof), ("127.0.0.1", gcs_port))
    time.sleep(0.2)
"""


def _keys_new(fleet_file: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs.cli", "keys", "new", "--fleet", str(fleet_file), *extra],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)


def test_keys_new_makes_owner_only_keys_and_the_fleet_file_refuses_bad_ones(tmp_path):
    fleet_file = tmp_path / "fleet.yaml"
    fleet_file.write_text(yaml.safe_dump({"vehicles": [
        {"name": "solo-1", "sysid": 1, "url": "udpin://127.0.0.1:14551", "slot": 0, "key": "keys/solo-1.key"},
        {"name": "solo-2", "sysid": 1, "url": "udpin://127.0.0.1:14552", "slot": 1}]}))
    p = _keys_new(fleet_file)
    assert p.returncode == 0, p.stderr
    k1, k2 = tmp_path / "keys" / "solo-1.key", tmp_path / "keys" / "solo-2.key"
    for k in (k1, k2):
        assert stat.S_IMODE(k.stat().st_mode) == 0o600 and len(bytes.fromhex(k.read_text().strip())) == 32
        assert k.read_text().strip() not in p.stdout + p.stderr, "a key was printed"
    assert k1.read_text() != k2.read_text()
    assert "add to solo-2 in" in p.stdout and "key: keys/solo-2.key" in p.stdout
    assert load_fleet(fleet_file).by_slot()[0].signing_key == bytes.fromhex(k1.read_text().strip())
    # a second run keeps the keys (one line, exit 2), --replace makes new ones
    before = k1.read_text()
    p = _keys_new(fleet_file)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "already there" in p.stderr
    assert k1.read_text() == before
    assert _keys_new(fleet_file, "--replace").returncode == 0 and k1.read_text() != before
    # bad keys: one line, exit 2, before anything starts
    mission = str(ROOT / "missions" / "bridge-alignment.yaml")

    def run_with(key: str):
        f = tmp_path / "bad.yaml"
        f.write_text(yaml.safe_dump({"vehicles": [
            {"name": "solo-1", "sysid": 1, "url": "udpin://127.0.0.1:14551", "slot": 0, "key": key}]}))
        return cli("run", mission, "--fleet", f)  # refused before anything starts: in this process

    os.chmod(k2, 0o644)
    (tmp_path / "keys" / "short.key").write_text("00ff\n")
    os.chmod(tmp_path / "keys" / "short.key", 0o600)
    for key, says in (("keys/missing.key", "no such key file"), ("keys/solo-2.key", "readable by others"),
                      ("keys/short.key", "not a key file")):
        p = run_with(key)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and "vehicles.0.key" in lines[0] and says in lines[0], p.stderr
        assert "Traceback" not in p.stderr and "planned" not in p.stdout


def _state(fleet: SimFleet, sysid: int) -> dict:
    return dict(kv.split("=", 1) for kv in fleet.control(sysid, "state").split())


@pytest.mark.slow
async def test_a_strangers_unsigned_commands_move_only_the_unsigned_vehicle(planned, tmp_path):
    """Vehicles 1 and 2 have keys, vehicle 3 none.  After preflight installed the keys, a
    stranger's unsigned force-arm and mode change reach all three vehicles' own ports: the two
    signed ones stay disarmed in their mode (their signature check refused it), the unsigned one
    arms and changes mode.  The stranger's spoofed heartbeat to the GCS's port is dropped by the
    adapter, counted and named with the stranger's address; no key is ever in a log."""
    mp = planned("bridge-alignment")
    specs = build_specs(start_slot_homes(mp.mission, mp=mp))
    fleet = SimFleet(specs, firmware="4x", ready_delay=1.0)
    with fleet:
        assert fleet.wait_ready(20) == []
        d = fleet.fleet_dict()
        for v in d["vehicles"][:2]:
            v["key"] = f"keys/{v['name']}.key"
        fleet_file = tmp_path / "fleet.yaml"
        fleet_file.write_text(yaml.safe_dump(d))
        assert _keys_new(fleet_file).returncode == 0
        cfg = load_fleet(fleet_file)
        log = tmp_path / "log"
        async with FlightSession(mp, cfg, log) as ex:
            report = await run_preflight(ex.link, mp, wait_s=20.0)
            items = {(i.vehicle.split(" ")[0], i.name): i for i in report.items}
            assert items[("sim-1", "signing")].ok and items[("sim-2", "signing")].ok, report.failures
            assert ("sim-3", "signing") not in items
            assert report.ok, [str(i) for i in report.failures]
            before = {n: _state(fleet, n) for n in (1, 2, 3)}
            assert [before[n]["signing"] for n in (1, 2, 3)] == ["1", "1", "0"]
            legs = {leg.name: leg for leg in ex.link.relay.legs}
            targets = [f"{legs[f'sim-{n}'].vehicle_addr[0]}:{legs[f'sim-{n}'].vehicle_addr[1]}/{n}" for n in (1, 2, 3)]
            gcs_port = int(cfg.by_slot()[0].url.rsplit(":", 1)[1])
            p = subprocess.run([sys.executable, "-c", STRANGER, str(gcs_port), *targets], capture_output=True,
                               text=True, timeout=30)
            assert p.returncode == 0, p.stderr
            stranger = p.stdout.strip()
            time.sleep(0.5)
            after = {n: _state(fleet, n) for n in (1, 2, 3)}
            health = ex.link.link_health()
    for n in (1, 2):  # signed: nothing changed, and the vehicle counted what it refused
        assert after[n]["armed"] == "0" and after[n]["mode"] == before[n]["mode"], (n, before[n], after[n])
        assert int(after[n]["sig_rejected"]) >= 10, after[n]
    assert after[3]["armed"] == "1" and after[3]["mode"] == "LOITER", after[3]  # unsigned: the stranger flies it
    assert health["sim-1"]["signing"] == "signed both ways" and health["sim-1"]["unsigned_dropped"] >= 5
    events = [json.loads(x) for x in (log / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "link_unsigned" and e["vehicle"] == "sim-1" and e["source"] == stranger for e in events)
    keys = [(tmp_path / "keys" / f"sim-{n}.key").read_text().strip() for n in (1, 2)]
    for f in log.iterdir():
        data = f.read_bytes()
        assert not any(k in data.decode("latin-1") or bytes.fromhex(k) in data for k in keys), f"a key is in {f.name}"
