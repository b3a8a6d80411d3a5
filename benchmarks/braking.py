"""How far the simulated vehicle comes to rest past its stopped GUIDED target.

    python benchmarks/braking.py [--speed 3] [--guid-timeout 2]

One simulated vehicle (sitl/, over MAVLink on loopback, the real mavsdk client) takes off to
5 m and follows position+velocity setpoints north, ramping at 1 m/s^2 to ``--speed``; then the
GCS falls silent (its MAVSDK is destroyed: MAVSDK's offboard would otherwise resend the last
setpoint).  ArduCopter then runs the target on at its last velocity for GUID_TIMEOUT and stops
it dead; the vehicle brakes past it and comes back.  Printed, from the vehicle's truth CSV: the
overshoot past the stopped target (m), where it came to rest, and the return proof's
:func:`planning.return_proof.stop_distance` for the same speed.  ArduCopter 4.7 SITL, measured
the same way at 3 m/s with GUID_TIMEOUT 2 s: 2.8 m.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from planning.frames import LocalFrame  # noqa: E402

SITL_OVERSHOOT_M = 2.8  # ArduCopter 4.7 SITL at 3 m/s, GUID_TIMEOUT 2 s


def _north(truth: Path, frame: LocalFrame) -> tuple[np.ndarray, np.ndarray]:
    rows = list(csv.DictReader(open(truth)))
    _, n, _ = frame.to_enu(np.array([float(r["lat"]) for r in rows]), np.array([float(r["lon"]) for r in rows]),
                           np.zeros(len(rows)))
    return np.array([float(r["t"]) for r in rows]), np.asarray(n)


async def fly(speed: float, guid_timeout: float) -> dict:
    from mavsdk.asyncio.plugins.offboard import PositionNedYaw, VelocityNedYaw

    from tests.sim_helpers import HOME, connect, make_fleet, wait_for

    tmp = Path(tempfile.mkdtemp(prefix="braking-"))
    frame = LocalFrame(HOME[0], HOME[1], 0.0)  # the simulated vehicle's NED origin is its home
    fleet = make_fleet(1, tmp)
    truth = tmp / "truth-1.csv"
    with fleet:
        if fleet.wait_ready(20):
            raise SystemExit("the simulated vehicle did not start")
        m, vs = await connect(fleet)
        v = vs[1]
        await v.param.set_param_float("GUID_TIMEOUT", guid_timeout)
        await v.param.set_param_int("FS_GCS_ENABLE", 0)  # the silence is the GCS's, not a failsafe test
        await v.action.set_takeoff_altitude(5.0)
        deadline = time.monotonic() + 30
        while True:
            try:
                await v.action.arm()
                break
            except Exception:  # noqa: BLE001 - not armable yet (EKF settling)
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.5)
        await v.action.takeoff()

        async def up():
            return (await v.telemetry.position()).relative_altitude_m > 4.7
        await wait_for(up, 20)
        _, n_now = _north(truth, frame)
        n0 = float(n_now[-1])
        await v.offboard.set_position_velocity_ned(PositionNedYaw(n0, 0.0, -5, 0), VelocityNedYaw(0, 0, 0, 0))
        await v.offboard.start()
        t0, ramp = time.time(), speed / 1.0
        last = 0.0
        while (t := time.time() - t0) < ramp + 5.0:
            s = 0.5 * t * t if t < ramp else 0.5 * ramp * ramp + speed * (t - ramp)
            await v.offboard.set_position_velocity_ned(PositionNedYaw(n0 + s, 0.0, -5, 0),
                                                       VelocityNedYaw(min(t, ramp), 0, 0, 0))
            last = s
            await asyncio.sleep(0.05)
        m.destroy()
        stopped = n0 + last + speed * guid_timeout  # where ArduCopter's run-on target stops dead
        await asyncio.sleep(guid_timeout + 8.0)
    t, n = _north(truth, frame)
    return {"overshoot_m": float(n.max() - stopped), "rest_m": float(n[-1] - stopped)}


def main() -> int:
    from planning.mission_files import load_mission
    from planning.return_proof import ReturnParams, stop_distance

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speed", type=float, default=3.0, help="m/s")
    ap.add_argument("--guid-timeout", type=float, default=2.0, help="s")
    args = ap.parse_args()
    r = asyncio.run(fly(args.speed, args.guid_timeout))
    rp = ReturnParams.from_mission(load_mission(ROOT / "missions" / "bridge-alignment.yaml"))
    print(f"simulated vehicle at {args.speed:g} m/s, GUID_TIMEOUT {args.guid_timeout:g} s: overshoot "
          f"{r['overshoot_m']:.2f} m past the stopped target, at rest {r['rest_m']:+.2f} m from it; return proof's "
          f"stop_distance {stop_distance(args.speed, rp):.2f} m; ArduCopter 4.7 SITL {SITL_OVERSHOOT_M:g} m "
          f"(at 3 m/s, 2 s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
