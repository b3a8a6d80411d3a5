"""Frames, safety rules and fleet files: the GCS's pure parts (issue: GCS core)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from gcs.link.fleet_file import parse_fleet
from gcs.link.vehicle_state import VehicleState
from gcs.link.frames import LATLON_TO_M, GridMap, SetpointFrame, VehicleFrame, geodetic_to_mission, mission_to_vehicle_ned
from gcs.flight.guard_stop import brake_end, guard_stop
from gcs.flight.safety import ALL_RULES, SafetyLimits, Setpoint, evaluate
from planning.frames import LocalFrame
from planning.problems import MissionError
from sitl.vehicle import LATLON_TO_M as SIM_LATLON_TO_M
from wire.ardupilot import COPTER_MODES

SITE = LocalFrame(-33.8760, 151.1900, 20.0)


def _vehicle_frame(east: float, north: float) -> VehicleFrame:
    return _vehicle_frame_at(SITE, east, north, home_above_origin=0.0)


def test_mission_enu_to_each_vehicles_ned_with_homes_metres_apart():
    assert LATLON_TO_M == SIM_LATLON_TO_M  # the GCS and the simulated firmware share ArduPilot's constant
    homes = [(10.0, 20.0), (14.0, 20.0), (10.0, 26.5)]
    frames = [_vehicle_frame(*h) for h in homes]
    target = np.array([30.0, 40.0, 10.0])
    neds = [mission_to_vehicle_ned(SITE, f, target) for f in frames]
    for (he, hn), ned in zip(homes, neds):
        # the same mission point is a different NED point for each vehicle: relative to its own home
        # (ArduPilot's flat-earth metres differ from WGS-84 ones by ~0.4 % here; the geodetic point is exact)
        assert ned[0] == pytest.approx(40.0 - hn, rel=0.005)
        assert ned[1] == pytest.approx(30.0 - he, rel=0.005)
        assert ned[2] == pytest.approx(-10.0)
    # identical NED setpoints to vehicles whose homes are 4 m apart are 4 m apart in the mission frame
    back = [f.ned_to_geodetic(np.array([5.0, 5.0, -8.0])) for f in frames[:2]]
    pts = [geodetic_to_mission(SITE, *b) for b in back]
    assert np.linalg.norm(pts[1] - pts[0]) == pytest.approx(4.0, abs=0.03)
    # round trip through the vehicle frame
    lat, lon, up = frames[2].ned_to_geodetic(neds[2])
    assert np.allclose(geodetic_to_mission(SITE, lat, lon, up), target, atol=1e-3)


@pytest.mark.parametrize("site", [SITE, LocalFrame(47.397742, 8.545594, 488.0), LocalFrame(69.65, 18.96, 5.0)],
                         ids=["sydney", "zurich", "tromso"])
def test_the_links_cached_frames_agree_with_the_exact_maps(site):
    """The link's per-sample conversions (a grid of exact values, bilinear between) agree with
    the exact pymap3d + flat-earth maps to 2 micrometres over 2 km of site, both ways, at
    every node, and across cell edges; heights exactly."""
    rng = np.random.default_rng(7)
    vehicle = _vehicle_frame_at(site, 12.0, -31.0, home_above_origin=1.5)
    frames = SetpointFrame(site, vehicle)
    pts = np.concatenate([rng.uniform(-1000.0, 1000.0, (2000, 3)) * [1, 1, 0.05],
                          np.array([[0.0, 0.0, 3.0], [5.0, 10.0, 2.0], [4.999999999, 10.000000001, 2.0],
                                    [-5.0, -0.0, 1.0], [1234.5, -987.25, 40.0]])])
    exact = mission_to_vehicle_ned(site, vehicle, pts)
    fast = np.array([frames.to_ned(*p) for p in pts])
    assert np.max(np.abs(fast - exact)) < 2e-6
    assert np.array_equal(fast[:, 2], exact[:, 2])
    lat, lon, _ = site.to_geodetic(pts[:, 0], pts[:, 1], np.zeros(len(pts)))
    back = np.array([frames.to_mission(a, b, p[2]) for a, b, p in zip(lat, lon, pts)])
    exact_back = np.array([geodetic_to_mission(site, a, b, p[2]) for a, b, p in zip(lat, lon, pts)])
    assert np.max(np.abs(back - exact_back)) < 2e-6
    assert np.array_equal(back[:, 2], pts[:, 2])
    # a non-finite input is passed to the exact map (NaN out), never a grid cell
    assert all(math.isnan(x) for x in frames.to_ned(math.nan, 1.0, 2.0)[:2])


def test_a_grid_map_is_exact_at_its_nodes_and_bilinear_between():
    calls = []

    def exact(x, y):
        calls.append(len(x))
        return x * y, x * x

    g = GridMap(exact, 1.0, -2.0, 0.5)
    assert g(1.0, -2.0) == (-2.0, 1.0) and g(1.5, -1.5) == (-2.25, 2.25)  # nodes: exact
    # x*y is bilinear, so it is reproduced everywhere; x*x (second derivative 2) is off by at
    # most cell**2 / 8 * 2, reached mid-cell
    a, b = g(1.25, -1.8)
    assert a == pytest.approx(1.25 * -1.8, abs=1e-12) and b == pytest.approx(1.25 ** 2 + 0.5 ** 2 / 4, abs=1e-12)
    assert calls == [4, 4]  # one fill per cell touched (here two), four nodes in one call of ``exact``
    g(1.3, -1.9)
    assert calls == [4, 4]
    with pytest.raises(ValueError, match="cell"):
        GridMap(exact, 0.0, 0.0, 0.0)


def _vehicle_frame_at(site: LocalFrame, east: float, north: float, home_above_origin: float) -> VehicleFrame:
    lat, lon, alt = site.to_geodetic(east, north, 0.0)
    return VehicleFrame(float(lat), float(lon), float(alt), float(alt) + home_above_origin)


def test_home_altitude_differs_from_ekf_origin():
    f = VehicleFrame(-33.876, 151.19, 20.0, 21.5)  # home 1.5 m above the EKF origin
    ned = f.geodetic_to_ned(-33.876, 151.19, 10.0)  # 10 m above home
    assert ned[2] == pytest.approx(-11.5)


def _state(sysid, enu, vel=(0.0, 0.0, 0.0), mode="GUIDED", age=0.0, battery=90.0, now=None, h_acc=0.0):
    now = time.monotonic() if now is None else now
    s = VehicleState(sysid=sysid, name=f"v{sysid}", slot=sysid - 1)
    s.h_acc, s.fix_type, s.last_gps = h_acc, 6, now  # exact positions unless a test says otherwise
    s.enu, s.vel_enu = np.array(enu, dtype=float), np.array(vel, dtype=float)
    s.last_heard = s.last_position = now - age
    s.mode, s.battery_pct = mode, battery
    return s


LIMITS = SafetyLimits(min_separation=1.2, d_com=30.0, link_timeout=1.5, prediction_horizon=1.0, tracking_abort=3.0,
                      z_low=6.0, z_high=16.0, fence=(0.0, 150.0, 0.0, 110.0), battery_critical=20.0)


def _rules(states, now, setpoints=None):
    v, fig = evaluate(states, LIMITS, set(ALL_RULES), now, setpoints)
    return sorted({x.rule for x in v}), v, fig


def test_safety_rules_each_fire_with_the_vehicle_named():
    now = time.monotonic()
    ok = [_state(1, (10, 10, 10), now=now), _state(2, (14, 10, 10), now=now), _state(3, (12, 14, 10), now=now)]
    rules, _, fig = _rules(ok, now)
    assert rules == []
    assert fig["min_separation"] == pytest.approx(4.0) and fig["max_pair_distance"] == pytest.approx(math.hypot(2, 4))
    cases = {
        "separation": [_state(1, (10, 10, 10), now=now), _state(2, (11, 10, 10), now=now)],
        "comm_range": [_state(1, (10, 10, 10), now=now), _state(2, (45, 10, 10), now=now)],
        "link_lost": [_state(1, (10, 10, 10), now=now), _state(2, (14, 10, 10), age=1.6, now=now)],
        "mode": [_state(1, (10, 10, 10), now=now), _state(2, (14, 10, 10), mode="LOITER", now=now)],
        "altitude": [_state(1, (10, 10, 10), now=now), _state(2, (14, 10, 17.2), now=now)],
        "battery": [_state(1, (10, 10, 10), now=now), _state(2, (14, 10, 10), battery=12, now=now)],
        "geofence": [_state(1, (10, 10, 10), now=now), _state(2, (-2, 10, 10), now=now)],
        # 4 m apart, closing at 3 m/s: 1 m apart in 1 s
        "predicted_separation": [_state(1, (10, 10, 10), vel=(1.5, 0, 0), now=now),
                                 _state(2, (14, 10, 10), vel=(-1.5, 0, 0), now=now)],
    }
    for rule, states in cases.items():
        rules, v, _ = _rules(states, now)
        assert rules == [rule], (rule, rules)
        assert any("v2" in x.message or "v1" in x.message for x in v)
    # tracking needs a setpoint
    rules, v, fig = _rules(ok, now, {1: Setpoint(np.array([10, 13.5, 10.0]), np.zeros(3))})
    assert rules == ["tracking"] and fig["max_tracking_error"] == pytest.approx(3.5)


def test_the_mode_rule_fires_on_every_mode_but_guided():
    # ArduCopter's own names, as the autopilot's HEARTBEAT gives them: MAVSDK's flight_mode said
    # "UNKNOWN" for SPORT, FLOWHOLD, ZIGZAG and others, and a rule keyed on it let them pass
    now = time.monotonic()
    for mode in [*COPTER_MODES.values(), "MODE_99"]:
        rules, v, _ = _rules([_state(1, (10, 10, 10), now=now), _state(2, (14, 10, 10), mode=mode, now=now)], now)
        assert rules == ([] if mode == "GUIDED" else ["mode"]), mode
        if mode != "GUIDED":
            assert f"v2 (sysid 2): left GUIDED, now {mode} " in v[0].message
    # before the first HEARTBEAT there is no mode to judge
    assert _rules([_state(1, (10, 10, 10), now=now), _state(2, (14, 10, 10), mode="UNKNOWN", now=now)], now)[0] == []


def test_predicted_separation_follows_the_plan_not_straight_lines():
    """Two UAVs converging *as planned* (a reshaping) are not a collision course."""
    now = time.monotonic()
    a = _state(1, (10, 10, 10), vel=(1.5, 0, 0), now=now)
    b = _state(2, (14, 10, 10), vel=(-1.5, 0, 0), now=now)
    # the plan decelerates them to stop 2 m apart
    sp = {1: Setpoint(a.enu.copy(), a.vel_enu.copy(), [(t, np.array([10 + 1.0 * t, 10, 10])) for t in (0.25, 0.5, 0.75, 1.0)]),
          2: Setpoint(b.enu.copy(), b.vel_enu.copy(), [(t, np.array([14 - 1.0 * t, 10, 10])) for t in (0.25, 0.5, 0.75, 1.0)])}
    rules, _, _ = _rules([a, b], now, sp)
    assert rules == []


def test_safety_limits_come_from_the_mission(planned):
    m = planned("bridge-alignment").mission
    lim = SafetyLimits.from_mission(m)
    assert lim.min_separation == pytest.approx(2 * m.constraints.r_q + m.execution.separation_abort_margin)
    assert lim.d_com == m.constraints.d_com and lim.link_timeout == 1.5


def test_fleet_file_errors_name_the_field():
    good = {"gcs_sysid": 255, "vehicles": [{"name": "a", "sysid": 1, "url": "udpin://127.0.0.1:14551", "slot": 0}]}
    assert parse_fleet(good).vehicles[0].name == "a"
    # two vehicles may answer as the same system id (stock Solos), never share a link
    shared = {"vehicles": [{"name": "a", "sysid": 1, "url": "udpin://127.0.0.1:1", "slot": 0},
                           {"name": "b", "sysid": 1, "url": "udpin://127.0.0.1:2", "slot": 1}]}
    a, b = parse_fleet(shared).by_slot()
    assert (a.sysid, a.wire_sysid, b.wire_sysid) == (1, 1, 1) and b.sysid not in (1, 255)
    same_url = {"vehicles": [{"name": "a", "sysid": 1, "url": "udpin://127.0.0.1:1", "slot": 0},
                             {"name": "b", "sysid": 2, "url": "udpin://127.0.0.1:1", "slot": 1}]}
    with pytest.raises(MissionError, match="two vehicles on the same url udpin://127.0.0.1:1"):
        parse_fleet(same_url)
    with pytest.raises(MissionError, match=r"vehicles\.0\.mavlink: 3"):
        parse_fleet({"vehicles": [{"name": "a", "sysid": 1, "url": "udpin://127.0.0.1:1", "slot": 0, "mavlink": 3}]})
    with pytest.raises(MissionError, match=r"vehicles\.0\.url"):
        parse_fleet({"vehicles": [{"name": "a", "sysid": 1, "url": "127.0.0.1:14551", "slot": 0}]})
    cfg = parse_fleet(good)
    with pytest.raises(MissionError, match="slots must be exactly 0..2"):
        cfg.check_formation(3)


def test_mission_execution_rules(planned):
    from planning.mission_checks import parse_mission
    import yaml
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "missions"
    data = yaml.safe_load((root / "bridge-alignment.yaml").read_text())
    site = yaml.safe_load((root / "light-rail-bridge.site.yaml").read_text())
    data.pop("site")
    data = {**site, **data, "execution": {"rtl_altitude": 12.0, "tracking_abort": 0.5}}
    with pytest.raises(MissionError) as ei:
        parse_mission(data)
    text = str(ei.value)
    assert "execution.rtl_altitude: 12.0" in text and "tallest obstacle" in text
    assert "execution.tracking_abort: 0.5" in text


def test_separation_keeps_the_reported_uncertainty_and_positioning_holds_then_aborts():
    """The pair limit grows with the receivers' h_acc (3 sigma of the relative error): two
    vehicles 1.8 m apart are fine with RTK fixed, not with RTK float; a receiver that loses its
    fix breaks the positioning rule, which the monitor first turns into a hold."""
    import dataclasses

    from gcs.flight.safety import SafetyMonitor

    now = time.monotonic()
    fixed = [_state(1, (10, 10, 10), now=now, h_acc=0.025), _state(2, (11.8, 10, 10), now=now, h_acc=0.025)]
    floating = [_state(1, (10, 10, 10), now=now, h_acc=0.35), _state(2, (11.8, 10, 10), now=now, h_acc=0.35)]
    assert _rules(fixed, now)[0] == []
    rules, v, _ = _rules(floating, now)
    assert rules == ["separation"] and v[0].limit == pytest.approx(1.2 + 3 * math.hypot(0.35, 0.35))
    limits = dataclasses.replace(LIMITS, need_fix=6, need_h_acc=0.14, positioning_hold_s=0.5)
    lost = [_state(1, (10, 10, 10), now=now, h_acc=0.025), _state(2, (14, 10, 10), now=now, h_acc=0.35)]
    lost[1].fix_type = 5
    v, _ = evaluate(lost, limits, {"positioning"}, now)
    assert [x.rule for x in v] == ["positioning"] and "GPS fix RTK float, the plan needs RTK fixed" in v[0].message

    class _Link:
        states = {s.sysid: s for s in lost}

    fired = []
    mon = SafetyMonitor(_Link(), limits, lambda viol: fired.append(viol))
    mon.rules = {"positioning"}
    assert mon._positioning(v, now) == [] and mon.positioning_hold
    out = mon._positioning(v, now + 0.6)
    assert out and out[0].rule == "positioning" and "held 0.6 s and it did not recover" in out[0].message
    mon2 = SafetyMonitor(_Link(), limits, lambda viol: None)
    mon2._positioning(v, now)
    assert mon2._positioning([], now + 0.2) == [] and not mon2.positioning_hold  # recovered: flies on
    assert [e["event"] for e in mon2.positioning_events] == ["positioning_hold", "positioning_recovered"]


def test_mavsdk_lines_name_the_vehicle_they_concern():
    from gcs.link.mavsdk_runtime import mavsdk_line_vehicle, mavsdk_log_vehicle, url_port as _url_port

    assert _url_port("udpin://127.0.0.1:43238") == 43238 and _url_port("serial:///dev/ttyUSB0:57600") == 57600
    mavsdk_log_vehicle(43238, 2, "sim-2 (sysid 2)")
    assert mavsdk_line_vehicle("New system on: 127.0.0.1:43238 (with system ID: 2)") == "sim-2 (sysid 2)"
    assert mavsdk_line_vehicle("Vehicle with system id: 2 timed out") == "sim-2 (sysid 2)"
    assert mavsdk_line_vehicle("Sending message failed") is None  # names nobody: logged as it is
    assert mavsdk_line_vehicle("New system on: 127.0.0.1:9999 (with system ID: 77)") is None


def _touch(heights, vz, dt=0.1, land_speed=2.0):
    """Feed a touchdown watch one vehicle's descent (heights in m, one sample every dt s; the last
    sample on the ground) and return the touchdown."""
    from gcs.flight.touchdown import TouchdownWatch

    w = TouchdownWatch()
    w.land_speed_mps[1] = land_speed
    td = None
    for i, h in enumerate(heights):
        last = i == len(heights) - 1
        td = w.sample(1, "v", now=100.0 + i * dt, enu=np.array([0.0, 0.0, h]), vel_enu=np.array([0.0, 0.0, -vz]),
                      armed=True, landed="ON_GROUND" if last else "IN_AIR", mission_t=None) or td
    return td


def test_a_burst_of_telemetry_is_not_a_crash_but_a_fall_is():
    # a 2 m/s landing (0.2 m a sample) whose position updates came two at a time: 0, 0.4, 0.4, 0.8 m ...
    steady = [5.0 - 0.2 * i for i in range(25)]
    bursty = [steady[min(i + (i % 2), 24)] for i in range(25)]
    td = _touch([10.0] + bursty, vz=2.0)
    assert td is not None and not td.crashed and td.impact_mps < 3.0, td
    # a fall: 5 m/s over the last half second
    fall = [5.0 - 0.2 * i for i in range(10)] + [3.2 - 0.5 * i for i in range(1, 7)]
    td = _touch([10.0] + fall, vz=2.0)
    assert td.crashed and td.impact_mps > 4.5, td


def test_predicted_positions_are_numpys_formula_value_for_value():
    """The monitor predicts with Python floats (numpy's per-call cost on 3-vectors was most of its
    time): each value is what ``ahead + (p - sp) + tau * (v - v_sp)`` gives in numpy, bit for bit
    (elementwise IEEE operations in the same order), with a plan and without."""
    from gcs.flight.safety import predict_positions, prediction_taus

    rng = np.random.default_rng(7)
    taus = prediction_taus(1.3)
    for _ in range(200):
        p, v, sp_pos, sp_vel = rng.normal(0.0, 30.0, (4, 3))
        ahead = sp_pos + taus[:, None] * sp_vel + rng.normal(0.0, 0.5, (4, 3))
        s = _state(1, p, vel=v)
        sp = Setpoint(sp_pos, sp_vel, list(zip(taus.tolist(), ahead)))
        want = ahead + (p - sp_pos)[None, :] + taus[:, None] * (v - sp_vel)[None, :]
        assert np.array_equal(np.array(predict_positions(s, p.tolist(), sp, taus.tolist())), want)
        straight = p[None, :] + taus[:, None] * v[None, :]
        assert np.array_equal(np.array(predict_positions(s, p.tolist(), None, taus.tolist())), straight)


def test_a_sample_clock_stamps_when_the_vehicle_took_it_whatever_the_delay():
    """gcs.link.sample_clock: samples 10 Hz from a vehicle whose clock runs 100 ppm slow, each delayed
    0-400 ms on the way (one in ten not at all): every stamp lies between the true time and 1 ms
    after it, never after the arrival; the delays reported are the ones put in; a reboot (boot
    time back to 0) starts the map again instead of stamping in the past."""
    from gcs.link.sample_clock import SampleClock

    rng = np.random.default_rng(7)
    clock, boot_at = SampleClock(), 1000.0  # the vehicle booted at monotonic 1000 s
    errors, put_in = [], []
    for k in range(6000):  # ten minutes
        true_t = boot_at + 5.0 + 0.1 * k
        boot_ms = round((true_t - boot_at) * (1 - 1e-4) * 1000)  # its crystal, and whole milliseconds
        delay = 0.0 if k % 10 == 0 else float(rng.uniform(0.0, 0.4))
        stamp = clock.stamp(boot_ms, true_t + delay)
        assert stamp <= true_t + delay
        errors.append(stamp - true_t)
        put_in.append(delay)
    errors = np.asarray(errors[10:])  # after its first undelayed sample
    assert errors.min() >= -1e-3 and errors.max() <= 1e-3, (errors.min(), errors.max())
    got = clock.delay_summary()
    assert got["samples"] == 6000 and got["max_ms"] == pytest.approx(1000 * max(put_in), abs=1.5)
    # a reboot: boot time back to 0.2 s; the stamp is the arrival, not 10 minutes ago
    assert clock.stamp(200, 2000.0) == 2000.0
    assert clock.stamp(300, 2000.1) == pytest.approx(2000.1)


def test_guard_stop_keeps_a_split_hold_that_rests_clear():
    """The middle UAV of a line closes on the lead at 3 m/s; its abort hold (split up and aside)
    rests 1.7 m from everyone: the guard keeps it rather than stop it where it is."""
    lead = (np.array([91.2, 67.8, 10.3]), np.array([2.4, 0.0, 0.0]), None)
    third = (np.array([88.4, 67.5, 10.4]), np.array([3.0, 0.0, 0.0]), np.array([90.2, 67.1, 10.4]))
    hold = np.array([91.0, 68.55, 11.85])
    stop = guard_stop(np.array([90.1, 67.9, 10.5]), np.array([3.0, 0.0, 0.0]), 3.0, hold, [lead, third], 1.2)
    assert stop.kind == "its hold" and np.allclose(stop.point, hold)
    assert stop.clear_m == pytest.approx(np.linalg.norm(hold - lead[0]))
    # the same hold nearer the lead than the limit is not kept
    stop = guard_stop(np.array([90.1, 67.9, 10.5]), np.array([3.0, 0.0, 0.0]), 3.0, lead[0] + [0, 0.5, 0],
                      [lead, third], 1.2)
    assert stop.kind != "its hold"


def test_guard_stop_does_not_back_into_the_third():
    """Without a hold to keep: stopping where it is would bring it back 1.5 m onto the third's
    hold; the brake end rests clearer and wins."""
    p, v = np.array([90.0, 68.0, 10.0]), np.array([3.0, 0.0, 0.0])
    assert np.allclose(brake_end(p, v, 3.0), [91.5, 68.0, 10.0])
    third = (np.array([88.0, 68.0, 10.0]), None, np.array([89.6, 68.0, 10.0]))
    far_lead = (np.array([96.0, 68.0, 10.0]), np.array([2.0, 0.0, 0.0]), None)
    stop = guard_stop(p, v, 3.0, None, [far_lead, third], 1.2)
    assert stop.kind == "brake end" and stop.clear_m == pytest.approx(1.9)
    # a vehicle ahead that would stop just past the brake end: staying where it is is clearer
    near_lead = (np.array([91.0, 68.0, 10.0]), np.array([1.0, 0.0, 0.0]), None)
    stop = guard_stop(p, v, 3.0, None, [near_lead], 1.2)
    assert stop.kind == "where it is" and stop.clear_m == pytest.approx(1.0)
    # at rest the two candidates are one point: the brake end is named
    assert guard_stop(p, None, 3.0, None, [third], 1.2).kind == "brake end"


def _wire_fields(dialect, name: str, *args) -> dict:
    """A message as it crosses the wire (packed and parsed again by pymavlink), as a field dict."""
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = getattr(mav, f"{name.lower()}_encode")(*args)
    parsed = dialect.MAVLink(None).parse_char(msg.pack(mav))
    return {k: v for k, v in parsed.to_dict().items() if k != "mavpackettype"}


def test_telemetry_decoders_read_what_crosses_the_wire():
    """The link's decoders on real MAVLink frames (pymavlink's, both versions): units, the zero
    position before an origin, MAVLink 1's GPS_RAW_INT without h_acc, the gimbal's quaternion."""
    from pymavlink.dialects.v10 import ardupilotmega as v1
    from pymavlink.dialects.v20 import ardupilotmega as v2

    from gcs.link import telemetry_decode as d
    p = d.global_position(_wire_fields(v2, "GLOBAL_POSITION_INT", 123456, 473977420, 85455940, 512300, 10500,
                                       150, -250, 30, 9000))
    assert p == d.Position(123456, 47.397742, 8.545594, 10.5, 512.3, (1.5, -2.5, 0.3))
    assert d.global_position(_wire_fields(v2, "GLOBAL_POSITION_INT", 1, 0, 0, 0, 0, 0, 0, 0, 0)) is None
    assert d.global_position({"lat": 1}) is None
    raw = (0, 6, 473977420, 85455940, 500000, 65535, 65535, 0, 0, 17)  # RTK fixed, 17 satellites
    g1 = d.gps_raw(_wire_fields(v1, "GPS_RAW_INT", *raw))  # MAVLink 1: no h_acc on the wire
    assert (g1.fix_name, g1.satellites, g1.h_acc, g1.h_acc_assumed) == ("RTK_FIXED", 17, 0.05, True)
    g2 = d.gps_raw(_wire_fields(v2, "GPS_RAW_INT", *raw, 0, 31, 45, 0, 0, 0))  # h_acc 31 mm, v_acc 45 mm
    assert (g2.h_acc, g2.h_acc_assumed, g2.v_acc) == (pytest.approx(0.031), False, pytest.approx(0.045))
    g3 = d.gps_raw(_wire_fields(v2, "GPS_RAW_INT", 0, 3, 1, 1, 0, 65535, 65535, 0, 0, 9, 0, 0, 0, 0, 0, 0))
    assert (g3.fix_name, g3.h_acc, g3.h_acc_assumed, math.isnan(g3.v_acc)) == ("FIX_3D", 1.5, True, True)
    assert d.fence_status(_wire_fields(v2, "FENCE_STATUS", 1, 3, 2, 0)) == (True, 3)
    assert d.mount_pitch_deg(_wire_fields(v1, "MOUNT_STATUS", 1, 1, -4500, 0, 0)) == -45.0
    down = [math.cos(math.radians(-30) / 2), 0.0, math.sin(math.radians(-30) / 2), 0.0]  # 30 deg down
    att = _wire_fields(v2, "GIMBAL_DEVICE_ATTITUDE_STATUS", 1, 1, 0, 0, down, 0, 0, 0, 0)
    assert d.gimbal_pitch_deg(att) == pytest.approx(-30.0, abs=1e-4)
    assert d.gimbal_pitch_deg(att, body_pitch_deg=5.0) == pytest.approx(-25.0, abs=1e-4)
    assert d.gimbal_pitch_deg(att, body_pitch_deg=math.nan) == pytest.approx(-30.0, abs=1e-4)
    assert d.ekf_position_variance({"pos_horiz_variance": 0.25}) == 0.25


def test_telemetry_streams_put_each_sample_into_the_state():
    """The link's per-stream functions (gcs.link.telemetry_streams) on real frames: a position in
    the mission's ENU frame stamped by the vehicle's clock, MAVLink 1's GPS_RAW_INT, the mode from
    the autopilot's heartbeat only (not a camera's, not a GCS's), an unknown mode number by name."""
    from pymavlink.dialects.v10 import ardupilotmega as v1
    from pymavlink.dialects.v20 import ardupilotmega as v2

    from gcs.link import telemetry_decode as d
    from gcs.link import telemetry_streams as ts
    from gcs.link.frames import SetpointFrame
    from gcs.link.vehicle_state import UNKNOWN_MODE, VehicleState
    from planning.frames import LocalFrame

    frame = LocalFrame(47.0, 8.0, 500.0)
    s = VehicleState(1, "solo-a", 0)
    # 11.1 m north of the frame's origin (1e-4 deg of latitude), 10 m up, 1 m/s east
    pos = d.global_position(_wire_fields(v1, "GLOBAL_POSITION_INT", 5000, 470001000, 80000000, 510000, 10000,
                                         0, 100, 0, 0))
    assert ts.apply_position(s, pos, SetpointFrame(frame, None), now=100.0)
    assert s.enu == pytest.approx([0.0, 11.12, 10.0], abs=0.02) and s.vel_enu == pytest.approx([1.0, 0.0, 0.0])
    assert (s.last_heard, s.position_samples) == (100.0, 1) and s.last_position <= 100.0
    assert not ts.apply_position(s, None, SetpointFrame(frame, None), now=101.0) and s.last_heard == 100.0

    ts.apply_gps(s, d.gps_raw(_wire_fields(v1, "GPS_RAW_INT", 0, 5, 1, 1, 0, 65535, 65535, 0, 0, 14)), now=102.0)
    assert (s.fix_type, s.gps_fix, s.h_acc, s.h_acc_assumed, s.last_gps) == (5, "RTK_FLOAT", 0.5, True, 102.0)

    guided = _wire_fields(v1, "HEARTBEAT", v1.MAV_TYPE_QUADROTOR, v1.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4)
    assert s.mode == UNKNOWN_MODE
    assert not ts.apply_heartbeat(s, 154, guided) and s.mode == UNKNOWN_MODE  # the gimbal's component
    assert ts.apply_heartbeat(s, 1, guided) and s.mode == "GUIDED"
    assert not ts.apply_heartbeat(s, 1, guided)  # no change, no wake-up
    gcs_beat = _wire_fields(v2, "HEARTBEAT", v2.MAV_TYPE_GCS, v2.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    assert not ts.apply_heartbeat(s, 1, gcs_beat) and s.mode == "GUIDED"
    assert ts.apply_heartbeat(s, 1, {**guided, "custom_mode": 99}) and s.mode == "MODE_99"
    assert not ts.apply_heartbeat(s, 1, {"autopilot": 3}) and s.mode == "MODE_99"  # unreadable: ignored

    ts.apply_gimbal_pitch(s, d.mount_pitch_deg(_wire_fields(v1, "MOUNT_STATUS", 1, 1, -9000, 0, 0)), now=103.0)
    assert (s.gimbal_pitch_deg, s.last_gimbal) == (-90.0, 103.0)
    assert ts.severity_of("WARNING") == "warning" and ts.severity_of("WARNING") in ts.WARNING_OR_WORSE
