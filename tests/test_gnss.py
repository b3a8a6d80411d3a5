"""The simulated GNSS receiver, RTCM 3 frames (built, framed, checked), and what a plan needs of
positioning (issue: positions you can trust).  No network here; see test_rtk.py for the real paths."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from pyrtcm import RTCMReader

from gcs.rtk.rtcm_frames import RtcmFramer
from planning.positioning import positioning_need, separation_limit
from sitl.gnss import (FIX_AFTER_S, FIXED_HOLD_S, FLOAT_HOLD_S, GnssReceiver, RtcmReassembly, RTK_FIXED, RTK_FLOAT,
                       FIX_3D)
from sitl.rtcm_encode import encode
from sitl.rtk_base import RtcmSource


def _epoch_bytes(src: RtcmSource, t: float) -> bytes:
    return b"".join(src.epoch(t))


def test_built_frames_read_back_field_for_field_by_pyrtcm():
    f = encode(1006, {"DF003": 7, "DF025": -4027894.1234, "DF026": 307045.5, "DF027": 4919474.9, "DF028": 1.5})
    m = RTCMReader.parse(f)  # validates the CRC-24Q
    assert (m.identity, m.DF003, m.DF028) == ("1006", 7, 1.5)
    assert abs(m.DF025 + 4027894.1234) < 1e-4 and abs(m.DF027 - 4919474.9) < 1e-4
    frames = RtcmSource(47.37, 8.54, 420.0, station_id=42).epoch(1.0e9)
    kinds = [RTCMReader.parse(fr).identity for fr in frames]
    assert kinds == ["1006", "1074", "1084", "1094", "1124"]
    msm = RTCMReader.parse(frames[1])
    assert msm.NSat == 8 and msm.NSig == 2 and msm.NCell == 16 and msm.DF003 == 42
    # the last MSM of the epoch clears the multiple-message bit, the others set it
    assert [RTCMReader.parse(fr).DF393 for fr in frames[1:]] == [1, 1, 1, 0]


def test_framer_takes_any_chunking_drops_and_counts_a_broken_frame():
    src = RtcmSource(47.37, 8.54, 420.0)
    frames = src.epoch(1.0e9)
    broken = bytearray(frames[2])
    broken[10] ^= 0x5A  # payload damaged in transit: its CRC no longer matches
    stream = b"\x00junk\xd3" + frames[0] + frames[1] + bytes(broken) + frames[3] + frames[4]
    framer = RtcmFramer()
    got = []
    rng = random.Random(3)
    i = 0
    while i < len(stream):
        n = rng.randint(1, 40)
        got += framer.feed(stream[i:i + n])
        i += n
    assert [f.msg_type for f in got] == [1006, 1074, 1094, 1124]
    assert framer.frames_bad == 1 and framer.frames_ok == 4
    assert got[0].station_id == 42


def test_reassembly_of_gps_rtcm_data_fragments():
    data = bytes(range(256)) * 2  # 512 bytes: three fragments, the last one short
    frags = [data[i:i + 180] for i in range(0, len(data), 180)]
    r = RtcmReassembly()
    seq = 5
    outs = [r.add(1 | (k << 1) | (seq << 3), f) for k, f in enumerate(frags)]
    assert outs[:-1] == [None, None] and outs[-1] == data
    assert r.add(0, b"whole") == b"whole"  # unfragmented


def _receiver(kind="rtk", seed=1):
    clock = {"t": 1.0e9}
    rx = GnssReceiver(kind, random.Random(seed), sky_seed=4, wall=lambda: clock["t"])
    return rx, clock


def test_rtk_receiver_fixes_only_while_valid_corrections_arrive_and_falls_back():
    rx, clock = _receiver()
    src = RtcmSource(47.37, 8.54, 420.0)
    t, dt = 0.0, 0.1
    assert rx.fix_type == FIX_3D and rx.h_acc > 1.0
    # corrupted corrections do nothing
    for _ in range(50):
        rx.feed_rtcm(b"".join(f[:-1] + bytes([f[-1] ^ 0xFF]) for f in src.epoch(clock["t"])))  # CRC broken
        t += dt
        clock["t"] += dt
        rx.step(t, dt)
    assert rx.fix_type == FIX_3D and rx.frames_bad > 0
    states = []
    for k in range(int((FIX_AFTER_S + 4) / dt)):
        if k % 10 == 0:
            rx.feed_rtcm(_epoch_bytes(src, clock["t"]))
        t += dt
        clock["t"] += dt
        rx.step(t, dt)
        states.append(rx.fix_type)
    assert RTK_FLOAT in states and states[-1] == RTK_FIXED
    assert states.index(RTK_FIXED) > states.index(RTK_FLOAT)
    for k in range(40):  # the error converges with the EKF's time constant
        if k % 10 == 0:
            rx.feed_rtcm(_epoch_bytes(src, clock["t"]))
        t += dt
        rx.step(t, dt)
    assert rx.fix_type == RTK_FIXED
    assert rx.h_acc < 0.1 and float(np.linalg.norm(rx.error()[:2])) < 0.2
    seen = []
    for _ in range(int((FLOAT_HOLD_S + 4) / dt)):  # the corrections stop
        t += dt
        rx.step(t, dt)
        seen.append(rx.fix_type)
    assert seen[int((FIXED_HOLD_S - 2) / dt)] == RTK_FIXED  # a receiver holds its fix a few seconds
    assert seen[int((FIXED_HOLD_S + 1) / dt)] == RTK_FLOAT
    assert seen[-1] == FIX_3D


def test_standalone_receivers_wander_metres_apart_and_share_the_sky():
    """1-sigma 1.2 m each and about 1.3 m relative to each other (the field's 1-2 m), over
    many fleets; two receivers of one fleet share the sky part of their error."""
    rel, own = [], []
    for fleet in range(200):
        clock = {"t": 1.0e9 + 37.0 * fleet}
        a = GnssReceiver("standalone", random.Random(2 * fleet), sky_seed=fleet, wall=lambda: clock["t"])
        b = GnssReceiver("standalone", random.Random(2 * fleet + 1), sky_seed=fleet, wall=lambda: clock["t"])
        ea, eb = np.array(a.error()), np.array(b.error())
        own.append(np.linalg.norm(ea[:2]))
        rel.append(np.linalg.norm((ea - eb)[:2]))
    sigma_abs = math.sqrt(np.mean(np.square(own)))
    sigma_rel = math.sqrt(np.mean(np.square(rel)))
    assert 0.9 < sigma_abs < 1.5, sigma_abs
    assert 0.9 < sigma_rel < 1.8, sigma_rel
    c = GnssReceiver("standalone", random.Random(0), sky_seed=3, wall=lambda: 1.0e9)
    d = GnssReceiver("standalone", random.Random(0), sky_seed=3, wall=lambda: 1.0e9)
    assert c.sky.at(5.0) == d.sky.at(5.0)


@pytest.mark.parametrize("name,fix", [("bridge-alignment", "rtk_fixed"), ("bridge-shrink", "rtk_fixed"),
                                      ("bridge-rotation", "rtk_float")])
def test_each_shipped_mission_states_what_positioning_it_needs(planned, name, fix):
    mp = planned(name)
    need = mp.positioning
    assert need.required_fix == fix and need.derived
    m = mp.mission
    base = 2 * m.constraints.r_q + m.execution.separation_abort_margin
    # at the needed accuracy, the smallest planned separation is exactly what the rule keeps
    assert separation_limit(base, need.max_h_acc, need.max_h_acc, need.sigma) == pytest.approx(
        mp.check.min_separation_m, abs=1e-6)
    # standalone receivers cannot fly it
    assert separation_limit(base, 1.2, 1.2, need.sigma) > mp.check.min_separation_m


def test_planning_for_standalone_gps_refuses_clearly(mission_path):
    """expected_h_acc 1.2 m (a Solo's u-blox): the formation would need 7 m spacing, which the
    one-UAV gap cannot give: a clear refusal, never a plan its positions cannot hold."""
    from gcs.plan.mission_plan import plan_mission
    from planning.mission_files import load_mission
    from planning.problems import MissionError

    m = load_mission(mission_path("bridge-rotation"))
    x = m.execution.model_copy(update={"positioning": m.execution.positioning.model_copy(
        update={"expected_h_acc": 1.2})})
    m = m.model_copy(update={"execution": x})
    assert m.min_spacing > 7.0
    try:
        mp = plan_mission(m)
    except (MissionError, ValueError) as exc:
        assert "spacing" in str(exc) or "gap" in str(exc)
        return
    assert not mp.feasible
    assert any("expected_h_acc" in r or "spacing" in r for r in mp.reasons), mp.reasons[:3]


def test_mission_can_require_more_than_the_spacing_needs():
    need = positioning_need(3.61, 1.2, 3.0, required_fix="rtk_fixed")
    assert need.required_fix == "rtk_fixed" and need.fix_level == 6 and not need.derived
    none = positioning_need(1.25, 1.2, 3.0)
    assert not none.flyable and "no positioning is good enough" in none.describe()
