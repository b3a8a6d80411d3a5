"""Simulated-fleet benchmark: CPU use of three simulated vehicles at real time, and the
real-time factor each achieves, while the real mavsdk client requests ArduPilot-like stream
rates (10 Hz position/velocity, 2 Hz battery/GPS/health) and streams 20 Hz position+velocity
setpoints to all three in GUIDED.

    python benchmarks/sitl.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw  # noqa: E402

from tests.sim_helpers import connect, make_fleet  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


async def main(seconds: float) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        fleet = make_fleet(3, Path(tmp))
        with fleet:
            assert fleet.wait_ready(20) == [], "vehicles not ready"
            m, vs = await connect(fleet)
            for v in vs.values():
                await v.telemetry.set_rate_position(10)
                await v.telemetry.set_rate_position_velocity_ned(10)
                await v.telemetry.set_rate_battery(2)
                await v.telemetry.set_rate_gps_info(2)
                await v.telemetry.set_rate_health(2)
            for v in vs.values():
                await v.action.arm()
                await v.action.set_takeoff_altitude(5)
                await v.action.takeoff()
            await asyncio.sleep(6)
            for v in vs.values():
                await v.offboard.set_position_velocity_ned(PositionNedYaw(0, 0, -5, 0), VelocityNedYaw(0, 0, 0, 0))
                await v.offboard.start()
            pids = {s: p.pid for s, p in fleet.procs.items()}
            c0 = {s: cpu_seconds(p) for s, p in pids.items()}
            st0 = {s: fleet.control(s, "stats") for s in pids}
            t0 = time.monotonic()
            while (t := time.monotonic() - t0) < seconds:
                speed = min(1.0, t / 3.0) * 1.0  # gentle 1 m/s north after a 3 s ramp
                for v in vs.values():
                    await v.offboard.set_position_velocity_ned(PositionNedYaw(speed * t / 2 if t < 3 else t - 1.5, 0, -5, 0),
                                                               VelocityNedYaw(speed, 0, 0, 0))
                await asyncio.sleep(0.05)
            wall = time.monotonic() - t0
            c1 = {s: cpu_seconds(p) for s, p in pids.items()}
            st1 = {s: fleet.control(s, "stats") for s in pids}
            m.destroy()
    total = 0.0
    print(f"{'vehicle':8s} {'CPU % of one core':>18s} {'real-time factor':>17s}")
    for s in pids:
        cpu = 100 * (c1[s] - c0[s]) / wall
        total += cpu
        a = dict(x.split("=") for x in st0[s].split())
        b = dict(x.split("=") for x in st1[s].split())
        rtf = (float(b["sim_s"]) - float(a["sim_s"])) / (float(b["wall_s"]) - float(a["wall_s"]))
        print(f"{s:8d} {cpu:17.1f}% {rtf:17.3f}")
    print(f"{'total':8s} {total:17.1f}%   (target: under 15 % together; {wall:.1f} s measured)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0)
    asyncio.run(main(ap.parse_args().seconds))
