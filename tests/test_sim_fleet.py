"""The simulated fleet against the real mavsdk 4.x client over 127.0.0.1 (issue: sim fleet)."""

from __future__ import annotations

import ast
import asyncio
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode

from sitl.faults import FaultSpecError, parse_fault

from .sim_helpers import connect, make_fleet, read_truth, wait_for
from .sitl_cli import sitl_cli



async def _rates(v, hz=10.0):
    await v.telemetry.set_rate_position(hz)
    await v.telemetry.set_rate_position_velocity_ned(hz)
    await v.telemetry.set_rate_battery(2.0)
    await v.telemetry.set_rate_gps_info(2.0)
    await v.telemetry.set_rate_landed_state(2.0)
    await v.telemetry.set_rate_health(2.0)


async def _takeoff(v, alt=5.0):
    await v.action.arm()
    await v.action.set_takeoff_altitude(alt)
    await v.action.takeoff()

    async def up():
        return (await v.telemetry.position()).relative_altitude_m > alt - 0.3
    assert await wait_for(up, 15), f"vehicle {v.sysid} did not reach {alt} m"


def test_fault_spec_syntax():
    f = parse_fault("gust:1@20+3,mps=6,dir=90")
    assert (f.kind, f.sysid, f.at_s, f.duration_s, f.params) == ("gust", 1, 20.0, 3.0, {"mps": 6.0, "dir": 90.0})
    assert parse_fault(f.to_spec()) == f
    assert parse_fault("packet-loss:1@0+60,pct=20").params["pct"] == 20.0
    for bad, why in [("link-drop:2@30", "needs a duration"), ("motor-failure:2@40+3", "takes no duration"),
                     ("teleport:1@3", "unknown kind"), ("gust:1@2+3,speed=5", "no option"), ("link-drop@3", "expected")]:
        with pytest.raises(FaultSpecError, match=why):
            parse_fault(bad)


@pytest.mark.slow
async def test_discovery_health_arm_takeoff_track_hold_rtl_land(tmp_path):
    fleet = make_fleet(3, tmp_path)
    with fleet:
        assert fleet.wait_ready(20) == []
        m, vs = await connect(fleet)
        try:
            assert sorted(vs) == [1, 2, 3]
            for v in vs.values():
                await _rates(v)
            # the firmware answers parameters under its own names, integers as integers
            assert await vs[2].param.get_param_int("MAV_SYSID") == 2
            assert await vs[1].param.get_param_float("GUID_TIMEOUT") == pytest.approx(3.0)

            async def healthy():
                h = await vs[1].telemetry.health()
                return h.is_global_position_ok and h.is_home_position_ok and h.is_armable
            assert await wait_for(healthy, 10), await vs[1].telemetry.health()

            # takeoff is refused while disarmed (ActionError), as ArduCopter does
            with pytest.raises(Exception):
                await vs[3].action.takeoff()

            v = vs[1]
            await vs[1].param.set_param_int("LAND_SPEED", 150)
            await vs[1].param.set_param_int("RTL_ALT", 700)
            await asyncio.gather(_takeoff(vs[1]), _takeoff(vs[2]))
            # a 30 m line north at 3 m/s with 1 m/s^2 ramps, position+velocity at 20 Hz
            p0 = await v.telemetry.position_velocity_ned()
            n0, e0 = p0.position.north_m, p0.position.east_m
            await v.offboard.set_position_velocity_ned(PositionNedYaw(n0, e0, -5, 0), VelocityNedYaw(0, 0, 0, 0))
            await v.offboard.start()
            assert await wait_for(lambda: _mode_is(v, FlightMode.OFFBOARD), 5)
            sent = []
            dt, vmax, acc, length = 0.05, 3.0, 1.0, 30.0
            t_ramp = vmax / acc
            total = 2 * t_ramp + (length - vmax * t_ramp) / vmax
            t_start = time.time()
            while (t := time.time() - t_start) <= total + 1:
                if t < t_ramp:
                    s, sp = 0.5 * acc * t * t, acc * t
                elif t < total - t_ramp:
                    s, sp = 0.5 * acc * t_ramp ** 2 + vmax * (t - t_ramp), vmax
                elif t < total:
                    r = total - t
                    s, sp = length - 0.5 * acc * r * r, acc * r
                else:
                    s, sp = length, 0.0
                # facing east along the line north (a camera aimed sideways): the heading slews there
                await v.offboard.set_position_velocity_ned(PositionNedYaw(n0 + s, e0, -5, 90),
                                                           VelocityNedYaw(sp, 0, 0, 90))
                sent.append((time.time(), s, sp))
                await asyncio.sleep(dt)
            # setpoints stop: the vehicle stops and holds (GUID_TIMEOUT zeroes velocity, position held)
            await asyncio.sleep(5.0)
            held_at = time.time()
            await asyncio.sleep(2.0)
            await v.action.return_to_launch()
            await vs[2].action.land()

            async def both_down():
                return not await vs[1].telemetry.armed() and not await vs[2].telemetry.armed()
            assert await wait_for(both_down, 60), "RTL/LAND did not end disarmed"
        finally:
            m.destroy()
        truth = read_truth(fleet.specs[0].truth_log)
    tt = np.array([r["t"] for r in truth])
    north = np.array([r["north"] for r in truth])
    east = np.array([r["east"] for r in truth])
    # tracking on ground truth during the constant-speed part (after 1 s of settling)
    ts = np.array([x[0] for x in sent])
    ss = np.array([x[1] for x in sent])
    steady = (ts > t_start + t_ramp + 1.0) & (ts < t_start + total - t_ramp)
    err = np.abs(np.interp(ts[steady], tt, north) - (n0 + ss[steady]))
    assert steady.sum() > 60
    assert err.max() < 0.5, f"tracking error {err.max():.2f} m"
    # the commanded heading, on truth: from north (the first setpoint's) to east, slewed at
    # ATC_SLEW_YAW (60 deg/s) and followed 0.25 s behind, as the firmware's heading follows its
    # target: a quarter turn in about 1.5 s, then held along the line
    yaw = np.array([r["yaw_deg"] for r in truth])
    before = float(np.interp(t_start - 0.2, tt, yaw))
    assert min(before, 360.0 - before) < 2.0, before
    turning = (tt > t_start + 0.5) & (tt < t_start + 1.5)
    rates = np.diff(yaw[turning]) / np.diff(tt[turning])
    assert 50.0 < np.median(rates[rates > 1.0]) <= 61.0, rates
    line = (tt > t_start + 2.5) & (tt < t_start + total)
    assert np.abs(yaw[line] - 90.0).max() < 1.0, yaw[line]
    # holding after the stream stopped: near the end of the line and not drifting
    hold = (tt > held_at) & (tt < held_at + 2.0)
    assert abs(np.mean(north[hold]) - (n0 + length)) < 1.0
    assert np.ptp(north[hold]) < 0.3 and np.ptp(east[hold]) < 0.3
    # RTL climbed to RTL_ALT (7 m), came home and landed there, disarmed
    assert max(-r["down"] for r in truth if r["mode"] == "RTL") > 6.5
    assert truth[-1]["landed"] == 1 and truth[-1]["armed"] == 0
    assert math.hypot(truth[-1]["north"], truth[-1]["east"]) < 1.5
    truth2 = read_truth(fleet.specs[1].truth_log)
    assert truth2[-1]["landed"] == 1 and truth2[-1]["armed"] == 0 and truth2[-1]["mode"] == "LAND"


async def _mode_is(v, mode):
    return await v.telemetry.flight_mode() == mode


async def test_faults_have_ardupilot_effects(tmp_path):
    """GCS failsafe RTL after FS_GCS_TIMEOUT (link drop), pilot mode change, GPS loss -> LAND,
    motor failure -> falls, low battery, gust -> pushed off, packet loss / latency keep the link."""
    fleet = make_fleet(4, tmp_path)
    with fleet:
        assert fleet.wait_ready(20) == []
        m, vs = await connect(fleet)
        try:
            for v in vs.values():
                await _rates(v)
            await vs[1].param.set_param_int("FS_GCS_ENABLE", 1)
            await vs[1].param.set_param_float("FS_GCS_TIMEOUT", 2.0)
            await asyncio.gather(*(_takeoff(v) for v in vs.values()))
            t_drop = time.time()
            assert fleet.control(1, "inject link-drop:1@0+5").startswith("ok")
            assert fleet.control(2, "inject mode-change:2@0").startswith("ok")
            assert fleet.control(3, "inject gps-loss:3@0+30").startswith("ok")
            assert fleet.control(4, "inject low-battery:4@0,pct=12").startswith("ok")
            assert await wait_for(lambda: _mode_is(vs[2], FlightMode.HOLD), 5), await vs[2].telemetry.flight_mode()

            async def low():
                return (await vs[4].telemetry.battery()).remaining_percent <= 12.5
            assert await wait_for(low, 5)
            # after the link returns the vehicle stays in its failsafe mode (RTL)
            assert await wait_for(lambda: _mode_is(vs[1], FlightMode.RETURN_TO_LAUNCH), 10)
            assert await wait_for(lambda: _mode_is(vs[3], FlightMode.LAND), 5)
            # a gust on vehicle 4 pushes it east, then a motor failure drops it
            p = await vs[4].telemetry.position_velocity_ned()
            e_before = p.position.east_m
            assert fleet.control(4, "inject gust:4@0+3,mps=10,dir=90").startswith("ok")
            await asyncio.sleep(2.0)
            assert (await vs[4].telemetry.position_velocity_ned()).position.east_m - e_before > 0.3
            assert fleet.control(4, "inject packet-loss:4@0+3,pct=30").startswith("ok")
            assert fleet.control(4, "inject latency:4@0+3,ms=200").startswith("ok")
            await asyncio.sleep(3.5)
            assert await vs[4].system.is_connected()
            assert fleet.control(4, "inject motor-failure:4@0").startswith("ok")
            await asyncio.sleep(3.0)
            assert fleet.control(9 - 8, "ping") == "pong"
            assert "error" in fleet.control(4, "inject nonsense")
        finally:
            m.destroy()
    t1 = read_truth(fleet.specs[0].truth_log)
    rtl = [r["t"] for r in t1 if r["mode"] == "RTL"]
    # FS_GCS_TIMEOUT (2 s) counts from the last heartbeat heard, which may be up to 1 s before the drop
    assert rtl and 0.9 <= rtl[0] - t_drop <= 3.5, "GCS failsafe should fire about FS_GCS_TIMEOUT after the drop"
    t4 = read_truth(fleet.specs[3].truth_log)
    assert t4[-1]["down"] == 0.0 and t4[-1]["armed"] == 0  # fell and disarmed


async def _count_positions(v, seconds: float) -> int:
    got = []

    async def take():
        async for p in v.telemetry.subscribe_position():
            if not math.isnan(p.latitude_deg):
                got.append(p)
    task = asyncio.create_task(take())
    await asyncio.sleep(seconds)
    task.cancel()
    return len(got)


async def test_streams_off_until_requested_and_forgotten_after_reboot(tmp_path):
    fleet = make_fleet(1, tmp_path)
    with fleet:
        assert fleet.wait_ready(20) == []
        m, vs = await connect(fleet)
        try:
            v = vs[1]
            assert await _count_positions(v, 1.5) == 0
            await v.telemetry.set_rate_position(10)
            assert await _count_positions(v, 1.5) >= 10
            await v.action.reboot()
            await asyncio.sleep(1.5)
            assert await _count_positions(v, 1.5) == 0, "a rebooted vehicle must forget requested stream rates"
            await v.telemetry.set_rate_position(10)
            assert await _count_positions(v, 1.5) >= 10
        finally:
            m.destroy()


def test_solo_parameter_names(tmp_path):
    from sitl.params import default_params
    solo, new = default_params("solo", 2), default_params("4x", 2)
    assert "SYSID_THISMAV" in solo and "SYSID_MYGCS" in solo and "SR0_POSITION" in solo and "MAV_SYSID" not in solo
    assert "MAV_SYSID" in new and "MAV_GCS_SYSID" in new and "MAV1_POSITION" in new and "SYSID_THISMAV" not in new


def test_launcher_leaves_no_orphans_when_killed(tmp_path, mission_path):
    fleet_file = tmp_path / "fleet.yaml"
    # the launcher plans and proves the return first (9 s on an idle machine; CI on a loaded one
    # took over 30 s): sitl_cli waits for it, and stops it if an assertion below fails
    with sitl_cli(mission_path("bridge-alignment"), fleet_file, "--ready-delay", "0.5") as p:
        assert fleet_file.exists(), p.stdout.read() if p.poll() is not None else "no fleet file"
        import yaml
        data = yaml.safe_load(fleet_file.read_text())
        assert [v["sysid"] for v in data["vehicles"]] == [1, 2, 3]
        assert all(v["url"].startswith("udpin://127.0.0.1:") for v in data["vehicles"])
        kids = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True, text=True).stdout.split()
        assert len(kids) == 3
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        deadline = time.monotonic() + 5
        alive = kids
        while alive and time.monotonic() < deadline:
            alive = [k for k in kids if os.path.exists(f"/proc/{k}") and "Z" not in open(f"/proc/{k}/stat").read().split()[2]]
            time.sleep(0.1)
        assert not alive, f"orphaned vehicles: {alive}"


def test_a_vehicle_that_ignores_sigterm_is_killed_and_named(tmp_path, caplog):
    """``stop`` never waits on a simulated process for ever: one that outlives its SIGTERM is
    killed after the timeout, and the warning names it (the shutdown tests require its absence)."""
    fleet = make_fleet(2, tmp_path)
    stubborn = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"
    for sysid in (1, 2):
        code = stubborn if sysid == 2 else "import time; time.sleep(60)"
        fleet.procs[sysid] = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                                              start_new_session=True)
    assert fleet.procs[2].stdout.readline() == "up\n"  # its SIGTERM is ignored from here on
    t0 = time.monotonic()
    with caplog.at_level("WARNING", logger="sitl.fleet"):
        fleet.stop(timeout=0.5)
    assert time.monotonic() - t0 < 10.0
    assert fleet.procs[1].returncode == -signal.SIGTERM and fleet.procs[2].returncode == -signal.SIGKILL
    assert [r.getMessage() for r in caplog.records] == [
        "simulated vehicle 2 did not end on SIGTERM within 0.5 s: killed"]


def test_ardupilot_sitl_launch(tmp_path, mission_path):
    from sitl.fleet import find_arducopter
    binary = find_arducopter()
    if binary is None:
        pytest.skip("no ArduPilot SITL: put arducopter on PATH or set ARDUPILOT_SITL to run this test")
    from gcs.sim.fleet_launch import build_specs, start_slot_homes
    from planning.mission_files import load_mission
    from sitl.fleet import ArduPilotFleet
    specs = build_specs(start_slot_homes(load_mission(mission_path("bridge-alignment"))))
    fleet = ArduPilotFleet(specs, binary=binary)
    with fleet:
        assert fleet.wait_ready(30) == []
        assert not fleet.dead()


_DRAW = """
import sys
import sitl.fleet as f
f.PORT_RANGE = (32100, 32105)   # above the fleets' range, below the ephemeral one: only this test draws here
try:
    print(sorted(f.free_udp_ports(int(sys.argv[1]))), flush=True)
except OSError as exc:
    print("OSError", exc, flush=True)
"""


def _draw_elsewhere(n: int) -> str:
    """What another process on this machine draws from the test's five ports."""
    return subprocess.run([sys.executable, "-c", _DRAW, str(n)], capture_output=True, text=True, timeout=30,
                          cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__)))).stdout.strip()


def test_a_port_reserved_by_one_fleet_is_never_drawn_by_another(monkeypatch):
    """Two fleets starting at once on one machine never draw the same port (a CI run of parallel
    rehearsals once did: "Address already in use"), while the launcher or a vehicle passed the
    reservation lives; released, the ports can be drawn again."""
    import sitl.fleet as f

    monkeypatch.setattr(f, "PORT_RANGE", (32100, 32105))
    mine = f.free_udp_ports(3)
    try:
        assert _draw_elsewhere(3).startswith("OSError")           # two of the five are left
        theirs = ast.literal_eval(_draw_elsewhere(2))
        assert len(theirs) == 2 and not set(theirs) & set(mine)
        # a vehicle given the reservation keeps it after the launcher lets go (a detached vehicle
        # landing on its own still sends to its GCS port)
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"],
                                 pass_fds=f.reservation_fds(mine[:1]))
        try:
            f.release_ports(mine)
            got = ast.literal_eval(_draw_elsewhere(4))
            assert len(got) == 4 and mine[0] not in got
        finally:
            child.kill()
            child.wait(10)
        assert len(ast.literal_eval(_draw_elsewhere(5))) == 5      # all back
    finally:
        f.release_ports(mine)


def _string_constants(path) -> set[str]:
    """The string constants in a module's code (docstrings left out)."""
    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and id(n) not in docs}


def test_ardupilot_facts_live_once_and_are_pymavlinks():
    """Flight-mode numbers and the generation-dependent parameter names are written once, in
    wire/ardupilot.py (the modes are pymavlink's table); the GCS and the simulated vehicle both
    read them from there."""
    from pathlib import Path

    from pymavlink import mavutil

    from wire.ardupilot import COPTER_MODES
    from sitl.modes import MODE_NAMES
    from sitl.params import default_params
    from wire.ardupilot import PARAM_NAMES, param_name
    assert COPTER_MODES == mavutil.mode_mapping_acm
    assert all(mavutil.mode_mapping_acm[n] == name for n, name in MODE_NAMES.items())
    for gen in ("4x", "solo"):
        params = default_params(gen, 2)
        for key in ("sysid", "gcs_sysid", "camera_type", "mount_type"):
            assert param_name(key, gen) in params
            other = param_name(key, "solo" if gen == "4x" else "4x")
            assert other not in params, f"{gen} vehicle has the other generation's {other}"
    root = Path(__file__).resolve().parents[1]
    names = {n for by_gen in PARAM_NAMES.values() for n in by_gen.values()}
    for path in [*root.glob("gcs/**/*.py"), *root.glob("sitl/*.py")]:
        written = {s for s in _string_constants(path) if s.split() and s.split()[0] in names}
        assert not written, f"{path.relative_to(root)} spells {sorted(written)}: take it from wire.ardupilot"
        consts = _string_constants(path)
        assert not {"GUIDED", "LOITER", "BRAKE", "SMART_RTL", "STABILIZE"} <= consts or path.name == "modes.py", (
            f"{path.relative_to(root)} writes out a mode table")
