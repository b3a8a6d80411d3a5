"""What a simulated second of the fleet costs on simulated time, in this process (issue 30).

    python benchmarks/sim_time.py [--seconds 120] [--vehicles 3] [--rate 50]

Three simulated vehicles (:mod:`sitl.in_process`: the fleet's own ``SimVehicle``, on a clock this
script advances, radios of queues) warm up, switch to GUIDED, arm and take off to 5 m, then fly a
circle of 10 m radius at 2 m/s on position + velocity setpoints sent at 20 Hz (what the GCS's
setpoint stream sends), each telemetry stream at the GCS's rates, in 5 m/s wind gusting 8.
Printed: wall and CPU seconds, the speed-up over real time, the CPU per simulated second, and
what is left of a simulated second's budget at issue 30's 30x target for the GCS's own logic.
The vehicles' side only: the GCS that flies them on simulated time is the next step.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sitl.geodesy import Home  # noqa: E402
from sitl.in_process import InProcessVehicle, SimTime, ground_station_step  # noqa: E402
from sitl.wind import parse_wind  # noqa: E402

HOME = (-33.8758, 151.1915, 20.0)
# the streams the GCS asks for (gcs.link.telemetry_streams): message id -> Hz
STREAMS = {33: 10.0, 24: 2.0, 1: 2.0, 147: 2.0, 245: 2.0, 193: 2.0, 30: 10.0}
POS_VEL = 0b0000_1111_1100_0000  # SET_POSITION_TARGET type_mask: position + velocity, no accel, no yaw


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds of flight")
    ap.add_argument("--vehicles", type=int, default=3)
    ap.add_argument("--rate", type=float, default=50.0, help="physics steps per simulated second")
    args = ap.parse_args(argv)
    clock = SimTime()
    wind = parse_wind("5@270,gust=8")
    fleet = [InProcessVehicle(n + 1, Home(HOME[0] + n * 4.5e-5, HOME[1], HOME[2], 0.0), clock, seed=n + 1,
                              ready_delay=1.0, wind=wind, air_seed=7) for n in range(args.vehicles)]
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    for iv in fleet:
        for mid, hz in STREAMS.items():
            iv.send(gcs.command_long_encode(iv.vehicle.sysid, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid,
                                            1e6 / hz, 0, 0, 0, 0, 0), gcs)
    dt = 1.0 / args.rate
    steps, per_setpoint = int(args.seconds * args.rate), max(1, int(args.rate / 20.0))
    heard = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for k in range(steps):
        t = k * dt
        for n, iv in enumerate(fleet):
            sysid = iv.vehicle.sysid
            ground_station_step(iv, gcs, t, dt)
            if t >= 12.0 and k % per_setpoint == 0:  # the circle, NED about each vehicle's home
                a = 0.2 * (t - 12.0) + 2 * math.pi * n / len(fleet)
                iv.send(gcs.set_position_target_local_ned_encode(
                    int(t * 1000), sysid, 1, mavlink.MAV_FRAME_LOCAL_NED, POS_VEL, 10 * math.cos(a), 10 * math.sin(a),
                    -5.0, -2 * math.sin(a), 2 * math.cos(a), 0, 0, 0, 0, 0, 0), gcs)
        clock.advance(dt)
        for iv in fleet:
            heard += len(iv.step(dt))
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    up = [-iv.vehicle.pos[2] for iv in fleet]
    radius = [math.hypot(iv.vehicle.pos[0], iv.vehicle.pos[1]) for iv in fleet]  # on the 10 m circle
    per_s_ms = 1000.0 * cpu / args.seconds
    print(f"{args.vehicles} vehicles, {args.seconds:.0f} simulated s at {args.rate:.0f} Hz: wall {wall:.2f} s, "
          f"CPU {cpu:.2f} s, {args.seconds / wall:.0f}x real time")
    print(f"CPU per simulated second: {per_s_ms:.1f} ms ({per_s_ms / args.vehicles:.1f} ms a vehicle); "
          f"{heard / args.seconds:.0f} messages from the fleet a simulated second")
    print(f"at issue 30's 30x target a simulated second may cost 33.3 ms of one core: the vehicles leave "
          f"{33.3 - per_s_ms:.1f} ms for the GCS's logic")
    print("heights and circle radii at the end (m):", ", ".join(f"{h:.2f}/{r:.2f}" for h, r in zip(up, radius)),
          "| armed:", ", ".join(str(iv.vehicle.armed) for iv in fleet))
    return 0 if all(iv.vehicle.armed and abs(h - 5.0) < 1.0 and abs(r - 10.0) < 2.0
                    for iv, h, r in zip(fleet, up, radius)) else 1


if __name__ == "__main__":
    sys.exit(main())
