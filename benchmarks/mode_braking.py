"""Where a vehicle flying at speed comes to rest when a pilot switches it to BRAKE or LOITER.

    python benchmarks/mode_braking.py [--speed 3] [--ardupilot BIN]

One vehicle (the simulated ArduCopter of sitl/, or with ``--ardupilot`` a real ArduCopter SITL
instance) takes off to 5 m in GUIDED and flies north on velocity setpoints, ramping at 1 m/s^2
to ``--speed``; 5 s later it is switched to the mode, as a pilot's switch would.  Printed for
each mode, from LOCAL_POSITION_NED over pymavlink (metres north of the switch, NED): how far on
it went at most, where it came to rest 8 s later, and so how far it came back.  ArduCopter 4.7
(ModeBrake, AC_Loiter) starts the mode's target where the vehicle is, moving as it moves, and
brings the target's velocity to zero: the vehicle comes to rest on along its way and stays.
The switch point is the last position heard before the switch (20 Hz), so the figures carry up
to about 0.15 m of that sampling at 3 m/s (3.01 or 3.14 m for the same simulated LOITER, run to
run).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink import mavutil  # noqa: E402

from wire.ardupilot import MODE_NUMBERS, VELOCITY_ONLY_MASK  # noqa: E402

MODES = ("BRAKE", "LOITER")


def _fleet(binary: str | None, tmp: Path):
    from sitl.fleet import ArduPilotFleet, SimFleet, VehicleSpec, free_udp_ports

    (port,) = free_udp_ports(1)
    spec = VehicleSpec(sysid=1, home=(-33.8758, 151.1915, 20.0, 0.0), gcs_port=port, slot=0,
                       truth_log=str(tmp / "truth-1.csv"))
    if binary:
        return ArduPilotFleet([spec], binary=binary, fs_gcs_enable=0), port
    return SimFleet([spec], ready_delay=1.0), port


def _wait(m, what: str, cond, timeout: float):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = m.recv_match(blocking=True, timeout=0.5)
        if msg is not None and cond(msg):
            return msg
    raise SystemExit(f"timed out waiting for {what}")


def _command(m, cmd: int, *params: float) -> None:
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    m.mav.command_long_send(1, 1, cmd, 0, *p)


def fly(mode: str, speed: float, binary: str | None) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="mode-braking-"))
    fleet, port = _fleet(binary, tmp)
    with fleet:
        if fleet.wait_ready(30):
            raise SystemExit("the vehicle did not start")
        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        _wait(m, "a heartbeat", lambda x: x.get_type() == "HEARTBEAT" and x.get_srcSystem() == 1, 60)
        m.target_system, m.target_component = 1, 1
        _command(m, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 50_000)  # LOCAL_POSITION_NED at 20 Hz
        beat = time.monotonic()

        def tick() -> None:
            nonlocal beat
            if time.monotonic() - beat > 0.5:
                m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                beat = time.monotonic()

        m.set_mode(MODE_NUMBERS["GUIDED"])
        deadline = time.monotonic() + 120  # a cold SITL's EKF takes about 40 s before it arms
        armed = False
        while not armed and time.monotonic() < deadline:
            tick()
            m.set_mode(MODE_NUMBERS["GUIDED"])
            _command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            armed = bool(hb and hb.get_srcSystem() == 1 and hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if not armed:
            raise SystemExit("did not arm")
        _command(m, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
        _wait(m, "5 m", lambda x: (tick(), x.get_type() == "LOCAL_POSITION_NED" and -x.z > 4.7)[1], 40)
        t0 = time.monotonic()
        ramp = speed / 1.0
        last = None
        while (t := time.monotonic() - t0) < ramp + 5.0:
            tick()
            m.mav.set_position_target_local_ned_send(0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY_MASK,
                                                     0, 0, 0, min(t, ramp), 0, 0, 0, 0, 0, 0, 0)
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                msg = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.05)
                if msg is not None:
                    last = msg
        m.set_mode(MODE_NUMBERS[mode])
        at_switch = last
        north = []
        end = time.monotonic() + 8.0
        while time.monotonic() < end:
            tick()
            msg = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
            if msg is not None:
                north.append(msg.x - at_switch.x)
    return {"speed": at_switch.vx, "furthest_m": max(north), "rest_m": north[-1]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speed", type=float, default=3.0, help="m/s")
    ap.add_argument("--ardupilot", help="a real arducopter SITL binary instead of the simulated vehicle")
    args = ap.parse_args()
    who = "ArduCopter SITL" if args.ardupilot else "simulated vehicle"
    for mode in MODES:
        r = fly(mode, args.speed, args.ardupilot)
        print(f"{who}, {mode} at {r['speed']:.2f} m/s: went on {r['furthest_m']:.2f} m, at rest "
              f"{r['rest_m']:.2f} m past the switch (came back {r['furthest_m'] - r['rest_m']:.2f} m)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
