"""Preflight against the simulated fleet: named refusals, unknown systems, Solo parameter names."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

from gcs.link.fleet_file import parse_fleet
from gcs.sim.fleet_launch import build_specs, start_slot_homes
from gcs.runs.mission_run import FlightSession, fly
from sitl.fleet import SimFleet

from .cli_in_process import cli


async def test_preflight_refuses_missing_vehicle_by_name_and_ignores_unknown_sysid(planned, tmp_path):
    mp = planned("bridge-alignment")
    specs = build_specs(start_slot_homes(mp.mission, mp=mp))
    specs[2].mav_sysid, specs[2].name = 7, "stray-7"  # the third link carries a vehicle the fleet file does not list
    fleet = SimFleet(specs, firmware="solo", ready_delay=1.0)
    with fleet:
        assert fleet.wait_ready(20) == []
        d = fleet.fleet_dict()
        d["vehicles"][2].update(sysid=3, name="solo-3")
        cfg = parse_fleet(d)
        async with FlightSession(mp, cfg, tmp_path / "log") as ex:
            res = await fly(ex, preflight_wait=4.0)
            states = {s: (st.armed, st.mode) for s, st in ex.link.states.items()}
    assert res.outcome == "refused" and res.exit_code == 5
    report = ex.preflight_report
    bad = [str(i) for i in report.failures]
    assert any("solo-3" in b and "connected" in b and "not heard" in b for b in bad), bad
    # the first two are stock Solos, both system id 1 on their own links: told apart, both fine
    by_name = {v.name: v for v in cfg.vehicles}
    assert by_name["sim-1"].wire_sysid == by_name["sim-2"].wire_sysid == 1
    ids = (by_name["sim-1"].sysid, by_name["sim-2"].sysid)
    assert all(i.ok for i in report.items if i.sysid in ids), bad
    # old firmware: the GCS system id lives in SYSID_MYGCS; it was found and checked on both vehicles
    names = {(i.sysid, i.name) for i in report.items}
    assert all((i, "param SYSID_MYGCS") in names for i in ids)
    events = [json.loads(x) for x in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    # the stray (system 7 on solo-3's link) is named with the link it came on, and never reached MAVSDK
    assert any(e["kind"] == "unknown_system" and e["sysid"] == 7 and e.get("vehicle") == "solo-3" for e in events)
    assert not any(e["kind"] == "command" and e["command"] == "arm" for e in events), "armed after a refusal"
    assert all(states[i][0] is False for i in ids)


def test_run_cli_bad_inputs_exit_2(tmp_path, mission_path):
    bad_fleet = tmp_path / "fleet.yaml"
    bad_fleet.write_text("vehicles:\n  - {name: a, sysid: 1, url: 'nowhere', slot: 0}\n")
    p = cli("run", mission_path("bridge-alignment"), "--fleet", bad_fleet)
    assert p.returncode == 2 and "vehicles.0.url" in p.stderr and "Traceback" not in p.stderr
    p = cli("run", mission_path("bridge-alignment"), "--sim", "--inject", "teleport:1@3")
    assert p.returncode == 2 and "unknown kind" in p.stderr
    p = cli("run", tmp_path / "nope.yaml", "--sim")
    assert p.returncode == 2 and "Traceback" not in p.stderr


def test_bad_inputs_are_one_line_exit_2_before_anything_starts(tmp_path, mission_path):
    """Binary mission/fleet files, unwritable --log/--truth-dir, faults for absent vehicles, a
    two vehicles on one URL, ``mavlink: 3``, an interface this machine lacks: exit 2, one line
    naming the thing, no traceback, no vehicle started."""
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(128, 256)) * 4)
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    dup = tmp_path / "dup.yaml"
    dup.write_text("vehicles:\n  - {name: a, sysid: 1, url: 'udpin://0.0.0.0:14551', slot: 0}\n"
                   "  - {name: b, sysid: 1, url: 'udpin://0.0.0.0:14551', slot: 1}\n")
    v3 = tmp_path / "v3.yaml"
    v3.write_text("vehicles:\n  - {name: a, sysid: 1, url: 'udpin://0.0.0.0:14551', slot: 0, mavlink: 3}\n")
    no_if = tmp_path / "no-if.yaml"
    no_if.write_text("vehicles:\n  - {name: a, sysid: 1, url: 'udpin://0.0.0.0:14551', slot: 0, interface: wlx-nope}\n")
    m = str(mission_path("bridge-alignment"))
    cases = [
        (["run", str(binary), "--sim"], [str(binary), "invalid mission", "not a text file"]),
        (["run", m, "--fleet", str(binary)], [str(binary), "invalid fleet file", "not a text file"]),
        (["run", m, "--sim", "--log", str(a_file)], ["--log", str(a_file), "not a folder"]),
        (["run", m, "--sim", "--log", str(a_file / "sub")], ["--log", "cannot be written"]),
        (["run", m, "--sim", "--truth-dir", str(a_file / "t")], ["--truth-dir", "cannot be written"]),
        (["run", m, "--sim", "--inject", "link-drop:9@3+4"], ["no vehicle 9"]),
        (["sitl", m, "--inject", "gps-loss:4@3+4"], ["no vehicle 4"]),
        (["tui", m, "--sim", "--inject", "gps-loss:4@3+4"], ["no vehicle 4"]),  # a rehearsal's replay in the UI
        (["run", m, "--fleet", str(dup)], ["invalid fleet file", "two vehicles on the same url udpin://0.0.0.0:14551"]),
        (["run", m, "--fleet", str(v3)], ["invalid fleet file", "vehicles.0.mavlink: 3"]),
        (["run", m, "--fleet", str(no_if)], ["invalid fleet file", "vehicles.0.interface", "no network interface"]),
        (["plan", m, "--out", str(a_file)], ["--out", "not a folder"]),
    ]
    for k, (args, needles) in enumerate(cases):
        t0 = time.monotonic()
        if k == 0:  # a process of its own, as a user runs it
            p = subprocess.run([sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, timeout=60)
        else:
            p = cli(*args)
        assert p.returncode == 2, (args, p.stdout, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in p.stderr, (args, p.stderr)
        for needle in needles:
            assert needle in lines[0], (args, lines[0])
        assert "'vehicles'" not in lines[0] and "'name'" not in lines[0], "the error must not print the whole file"
        assert "planned" not in p.stdout and "vehicle sim-" not in p.stdout, "something started before the error"
        assert time.monotonic() - t0 < 20


def test_a_vehicle_port_held_by_another_program_is_one_line_exit_2(tmp_path):
    """MAVSDK cannot open a connection (its udpin port is taken): the vehicle and URL named, exit 2."""
    import socket

    import yaml

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        from sitl.fleet import free_udp_ports

        a, c = free_udp_ports(2)
        fleet = tmp_path / "fleet.yaml"
        fleet.write_text(yaml.safe_dump({"vehicles": [
            {"name": "solo-1", "sysid": 1, "url": f"udpin://127.0.0.1:{a}", "slot": 0},
            {"name": "solo-2", "sysid": 2, "url": f"udpin://127.0.0.1:{port}", "slot": 1},
            {"name": "solo-3", "sysid": 3, "url": f"udpin://127.0.0.1:{c}", "slot": 2}]}))
        p = subprocess.run([sys.executable, "-m", "gcs.cli", "run", "missions/bridge-alignment.yaml", "--fleet",
                            str(fleet)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert f"error: solo-2 (sysid 2): cannot open udpin://127.0.0.1:{port}" in p.stderr
    assert "another program holds that port" in p.stderr


def test_fleet_ports_are_drawn_below_the_kernels_ephemeral_range():
    """Ports the kernel hands any client socket (port 0) are never a fleet's: several fleets
    starting at once (a rehearsal) once drew a port a vehicle's client socket then held."""
    from pathlib import Path

    from sitl.fleet import PORT_RANGE, free_udp_ports

    low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    ports = free_udp_ports(60)
    assert len(set(ports)) == 60 and all(PORT_RANGE[0] <= p < min(PORT_RANGE[1], low) for p in ports)


def test_preflight_takes_the_plans_own_proof_only_for_the_plans_own_question(planned):
    """Preflight proves the return again with the fleet's speeds and batteries (1.3 s of CPU a
    flight); when those are the mission's assumptions and every battery reads the same, the
    question is the plan's own and the answer the plan's proof, which the same function gives
    afresh.  A speed that differs, batteries that differ, or trajectories moved by a nanometre
    are a new question."""
    import copy
    from dataclasses import replace

    from planning.return_proof import ReturnParams, choose_return

    mp = planned("bridge-rotation")
    own = ReturnParams.from_mission(mp.mission)
    level = {0: 87.0, 1: 87.0, 2: 87.0}
    assert mp.plan_proof_answers(own, level) and mp.plan_proof_answers(own, {})
    assert choose_return(mp.trajectories, mp.mission, own, level) == mp.return_proof
    assert not mp.plan_proof_answers(replace(own, climb=own.climb * 0.8), level)
    assert not mp.plan_proof_answers(own, {0: 100.0, 1: 60.0, 2: 100.0})
    moved = copy.copy(mp.trajectories)
    moved.pos = mp.trajectories.pos + 1e-9
    assert not replace(mp, trajectories=moved).plan_proof_answers(own, level)
    signed = copy.copy(mp.trajectories)  # a zero velocity (the start's) turned to -0.0: equal, not the same bits
    signed.vel = mp.trajectories.vel.copy()
    k = np.flatnonzero(signed.vel == 0.0)[0]
    signed.vel.flat[k] = -0.0
    assert not replace(mp, trajectories=signed).plan_proof_answers(own, level)
