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
