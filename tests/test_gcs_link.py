"""The fleet link on its own: telemetry state, rates re-requested after a reboot (issue: GCS core)."""

from __future__ import annotations

import time

from gcs.fleet_file import parse_fleet
from gcs.fleet_link import FleetLink
from planning.frames import LocalFrame

from .sim_helpers import make_fleet


async def _wait(pred, timeout):
    import asyncio
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        await asyncio.sleep(0.1)
    return False


async def test_rates_requested_again_after_a_reboot(tmp_path):
    fleet = make_fleet(1, tmp_path)
    with fleet:
        assert fleet.wait_ready(20) == []
        cfg = parse_fleet(fleet.fleet_dict())
        async with FleetLink(cfg, LocalFrame(-33.8758, 151.1915, 20.0)) as link:
            st = link.states[1]
            assert await _wait(lambda: st.position_samples > 10, 10), "no telemetry after connecting"
            assert st.rate_requests == 1 and st.flight_mode == "STABILIZED" and st.battery_pct > 50
            # the default simulated receiver reports what ArduPilot SITL's GPS does: RTK fixed, cm-level
            assert st.gps_fix == "RTK_FIXED" and st.fix_type == 6 and st.h_acc < 0.1 and st.home is not None
            assert await _wait(lambda: st.ekf_pos_var < 0.5, 5), f"no EKF_STATUS_REPORT ({st.ekf_pos_var})"
            res = await link.command(1, "reboot", lambda v: v.action.reboot())
            assert res.ok, res
            t0 = time.monotonic()
            assert await _wait(lambda: st.link_age() > 1.5, 5), "telemetry kept coming after the reboot"
            # the rebooted vehicle forgot the stream rates; the link notices the silence and asks again
            n = st.position_samples
            assert await _wait(lambda: st.position_samples > n + 10, 15), "telemetry never came back"
            assert st.rate_requests >= 2
            assert time.monotonic() - t0 < 12
        # one command's failure is a result, not an exception
        res = await link.command(1, "arm", lambda v: v.action.arm())
        assert not res.ok and "not connected" in res.error


async def test_one_ticks_setpoints_go_in_one_call_each_vehicle_answering_for_itself(tmp_path):
    """FleetLink.send_setpoints (the stream's tick): every vehicle whose frame is known is sent
    its setpoint (on its wire: the tlog), one whose frame is not is named alone and sent nothing,
    and nothing is sent once the stream's stop is set."""
    import asyncio

    from pymavlink import mavutil

    fleet = make_fleet(2, tmp_path)
    with fleet:
        assert fleet.wait_ready(20) == []
        cfg = parse_fleet(fleet.fleet_dict())
        async with FleetLink(cfg, LocalFrame(-33.8758, 151.1915, 20.0), tlog_dir=tmp_path / "tlog") as link:
            assert await link.wait_discovered(15) == [] and await link.wait_telemetry(15) == []
            one, two = link.vehicles[1], link.vehicles[2]
            assert await one.resolve_frame() is not None
            two.frame = None  # as before its EKF origin is known
            batch = [(v, (1.0, 2.0, 3.0), (0.5, 0.0, 0.0)) for v in (two, one)]
            stop = asyncio.Event()
            stop.set()
            stopped = await link.send_setpoints(batch, 90.0, unless=stop)
            assert stopped[1] == "the stream has stopped" and "vehicle frame unknown" in stopped[2], stopped
            assert (one.setpoints_sent, two.setpoints_sent) == (0, 0)
            failed = await link.send_setpoints(batch, 90.0)
            assert list(failed) == [2] and "vehicle frame unknown" in failed[2], failed
            assert (one.setpoints_sent, two.setpoints_sent) == (1, 0)
            await asyncio.sleep(0.3)
    sent = {}
    for n in (1, 2):
        tlog = mavutil.mavlink_connection(str(tmp_path / "tlog" / f"vehicle-{n}.tlog"))
        while (m := tlog.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
            sent.setdefault(n, []).append((round(m.vx, 3), round(m.vy, 3), round(m.yaw, 3)))
    assert 2 not in sent and sent[1] and set(sent[1]) == {(0.0, 0.5, 1.571)}, sent
