"""The fleet link on its own: telemetry state, rates re-requested after a reboot (issue: GCS core)."""

from __future__ import annotations

import time

import numpy as np

from gcs.link.fleet_file import parse_fleet
from gcs.link.fleet_link import FleetLink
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
            assert st.rate_requests == 1 and st.mode == "STABILIZE" and st.battery_pct > 50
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
            # its boot time went back: the positions are stamped on a map made again, not minutes ago
            assert 0.0 <= st.last_heard - st.last_position < 0.1, (st.last_heard, st.last_position)
        # one command's failure is a result, not an exception
        res = await link.command(1, "arm", lambda v: v.action.arm())
        assert not res.ok and "not connected" in res.error


async def test_positions_are_stamped_when_the_vehicle_took_them_not_when_they_arrived(tmp_path):
    """Vehicle 2's link holds everything back 300 ms for 4 s (the latency fault): its positions
    arrive 0.3 s old and are stamped so (gcs.link.sample_clock), vehicle 1's stay within a few ms; the
    summary's figures say it.  The GCS then carries each position forward from when it was true
    (gcs.flight.safety.extrapolated), so a slow link does not read as a vehicle behind its setpoint."""
    import asyncio

    fleet = make_fleet(2, tmp_path)
    with fleet:
        assert fleet.wait_ready(20) == []
        cfg = parse_fleet(fleet.fleet_dict())
        async with FleetLink(cfg, LocalFrame(-33.8758, 151.1915, 20.0)) as link:
            assert await _wait(lambda: all(s.position_samples > 20 for s in link.states.values()), 10)
            assert fleet.control(2, "inject latency:2@0+4,ms=300").startswith("ok")
            await asyncio.sleep(1.0)
            ages = {1: [], 2: []}
            for _ in range(25):  # 2.5 s inside the fault
                for sysid, st in link.states.items():
                    ages[sysid].append(st.last_heard - st.last_position)
                await asyncio.sleep(0.1)
            slow, fast = float(np.median(ages[2])), float(np.median(ages[1]))
            assert 0.25 <= slow <= 0.4, ages[2]
            assert fast < 0.05, ages[1]
            await asyncio.sleep(1.5)  # the fault over: vehicle 2's positions are fresh again
            assert await _wait(lambda: link.states[2].last_heard - link.states[2].last_position < 0.05, 3)
            d1, d2 = link.states[1].sample_clock.delay_summary(), link.states[2].sample_clock.delay_summary()
            assert d2["max_ms"] >= 250 and d1["p99_ms"] < 100, (d1, d2)
