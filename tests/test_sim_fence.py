"""ArduCopter's fence on the simulated vehicle (issue 13, point 1, the vehicle side): a polygon
uploaded and read back with MAVSDK's geofence plugin over the mission protocol, GUIDED refusing a
destination outside it, and the flyaway fault (a vehicle that takes no GCS command any more)
ending on the vehicle's own fence action, judged on ground truth."""

from __future__ import annotations

import asyncio
import time

import pytest
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.plugins.geofence import FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.offboard import PositionNedYaw

from sitl.fence import GIVE_UP_M, TYPE_ALT_MAX, TYPE_POLYGON, Fence, FenceParams, distance_outside, inside
from sitl.geodesy import Home, geo_to_ne, ne_to_geo

from .sim_helpers import HOME, connect, make_fleet, read_truth, wait_for
from .test_sim_fleet import _rates, _takeoff

HALF = 15.0  # m: the fence is a square 30 m across about the home


def test_point_in_polygon_and_distance():
    sq = [(-1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (1.0, -1.0)]
    assert inside(sq, 0, 0) and not inside(sq, 0, 1.5)
    assert distance_outside(sq, 0, 0) == 0.0 and abs(distance_outside(sq, 0, 3.0) - 2.0) < 1e-9


def test_the_fence_decides_from_position_parameters_and_time_alone():
    """AC_Fence as a part with explicit inputs: a new breach is counted once and stamped, carries
    FENCE_ACTION's action (LAND farther than GIVE_UP_M out, whatever the action), clears when
    back inside; GUIDED destinations outside are refused only while the fence is enabled."""
    f = Fence()
    f.poly = [(-10.0, -10.0), (-10.0, 10.0), (10.0, 10.0), (10.0, -10.0)]  # north/east m about home
    rtl = FenceParams(enabled=True, types=TYPE_ALT_MAX | TYPE_POLYGON, alt_max=30.0, action=1)
    assert f.judge(1.0, [0.0, 0.0, -5.0], rtl).new == ()
    b = f.judge(2.0, [12.0, 0.0, -5.0], rtl)
    assert (b.new, b.action, f.breach_count, f.breach_time) == (("Polygon",), "RTL", 1, 2000)
    assert f.judge(2.04, [13.0, 0.0, -5.0], rtl).new == () and f.breach_count == 1  # still out: not new
    b = f.judge(3.0, [13.0, 0.0, -31.0], rtl)
    assert (b.new, b.action, f.breach_count) == (("Max Alt",), "RTL", 2)
    assert f.judge(4.0, [0.0, 0.0, -5.0], rtl).cleared and f.breaches == 0
    far = f.judge(5.0, [10.0 + GIVE_UP_M + 1.0, 0.0, -5.0], rtl)
    assert (far.new, far.action) == (("Polygon",), "LAND")
    f.judge(6.0, [0.0, 0.0, -5.0], rtl)
    report = FenceParams(enabled=True, types=TYPE_POLYGON, alt_max=30.0, action=0)
    assert f.judge(7.0, [12.0, 0.0, -5.0], report).action is None
    assert f.due(10.0) and not f.due(10.02) and f.due(10.05)  # checked at 25 Hz
    assert f.allows([0.0, 0.0, -5.0], rtl) and not f.allows([12.0, 0.0, -5.0], rtl)
    assert not f.allows([0.0, 0.0, -31.0], rtl)
    assert f.allows([12.0, 0.0, -31.0], FenceParams(enabled=False, types=7, alt_max=30.0, action=1))
    f.reboot()
    assert (f.breaches, f.breach_count, len(f.poly)) == (0, 0, 4)  # the polygon outlives a reboot


@pytest.mark.slow
async def test_fence_upload_guided_refusal_and_flyaway_ends_on_the_fence(tmp_path):
    fleet = make_fleet(1, tmp_path)
    home = Home(*HOME)
    corners = [ne_to_geo(home, n, e) for n, e in ((-HALF, -HALF), (-HALF, HALF), (HALF, HALF), (HALF, -HALF))]
    with fleet:
        assert fleet.wait_ready(20) == []
        m, vs = await connect(fleet)
        v = vs[1]
        try:
            await _rates(v)
            fence = GeofenceAsync(v.system)
            await fence.upload_geofence(GeofenceData(
                polygons=[Polygon([Point(lat, lon) for lat, lon in corners], FenceType.INCLUSION)], circles=[]))
            got = await fence.download_geofence()
            pts = [(p.latitude_deg, p.longitude_deg) for p in got.polygons[0].points]
            assert len(pts) == 4 and all(abs(a[0] - b[0]) < 1e-7 and abs(a[1] - b[1]) < 1e-7
                                         for a, b in zip(pts, corners))
            await v.param.set_param_int("FENCE_TYPE", 5)        # maximum altitude + polygon
            await v.param.set_param_float("FENCE_ALT_MAX", 20.0)
            await v.param.set_param_int("FENCE_ACTION", 1)      # RTL
            await v.param.set_param_int("FENCE_ENABLE", 1)
            # the way home at the suite's quicker descents (tests/gcs_helpers.SIM_FAST): the fence's
            # RTL is the subject, not how slowly the last 10 m come down
            await v.param.set_param_int("LAND_SPEED", 200)
            await v.param.set_param_float("WPNAV_SPEED_DN", 300.0)
            await _takeoff(v, 8.0)
            # GUIDED does not take a destination outside the fence
            await v.offboard.set_position_ned(PositionNedYaw(0.0, 40.0, -8.0, 0.0))
            await v.offboard.start()
            await asyncio.sleep(3.0)
            pos = await v.telemetry.position()
            _, e = geo_to_ne(home, pos.latitude_deg, pos.longitude_deg)
            assert abs(e) < 2.0, f"flew toward a destination outside the fence: east {e:.1f} m"
            assert fleet.control(1, "inject flyaway:1@0,dir=90,mps=4").startswith("ok")
            t0 = time.time()
            await asyncio.sleep(1.0)
            try:
                await v.action.return_to_launch()  # the GCS's command does not reach a flyaway vehicle
                refused = False
            except Exception:  # noqa: BLE001 - ActionError: the vehicle refused the mode change
                refused = True
            assert refused

            async def returned():
                return (await v.telemetry.flight_mode()).name == "RETURN_TO_LAUNCH"
            assert await wait_for(returned, 20), "the fence did not send it home"
            t_rtl = time.time()

            async def down():
                return not (await v.telemetry.armed())
            assert await wait_for(down, 60), "it never came down"
        finally:
            m.destroy()
    rows = read_truth(tmp_path / "truth-1.csv")
    during = [r for r in rows if t0 <= r["t"] <= t_rtl + 10]
    east = max(r["east"] for r in during)
    # it left the fence (15 m east) at 4 m/s, then braked: not more than the fence margin + 5 m beyond
    print(f"furthest east {east:.2f} m (fence edge {HALF:.0f} m)")
    assert HALF < east < HALF + 2.0 + 5.0, east
    last = rows[-1]
    assert abs(last["north"]) < 1.5 and abs(last["east"]) < 1.5 and last["landed"] == 1  # home, on its own
