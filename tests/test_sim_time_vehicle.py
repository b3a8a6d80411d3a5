"""A simulated vehicle stepped in this process on simulated time (issue 30, item 1): the same
:class:`sitl.vehicle.SimVehicle` the fleet runs as a process, on a clock the caller gives it,
its radio two queues (:class:`sitl.link.MemoryLink`), commanded in MAVLink built by pymavlink.
Nothing waits on the machine's clock, so a flight's seconds cost only their CPU."""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.geodesy import Home
from sitl.in_process import EPOCH0, InProcessVehicle, SimTime, ground_station_step
from sitl.modes import GUIDED
from sitl.vehicle import SimVehicle
from sitl.wind import parse_wind
from wire.ardupilot import VELOCITY_ONLY_MASK

from .sim_helpers import HOME

RATE_HZ = 50.0


def _fly(seed: int, seconds: float, wind: str | None = None, gnss: str = "ideal") -> tuple[SimVehicle, list, float]:
    """Take one vehicle off to 5 m in GUIDED on simulated time; (the vehicle, every message it
    sent, the wall seconds the ``seconds`` of simulated time took)."""
    clock = SimTime()
    iv = InProcessVehicle(1, Home(*HOME[:3], 0.0), clock, seed=seed, ready_delay=1.0, gnss=gnss,
                          **({"wind": parse_wind(wind), "air_seed": seed} if wind else {}))
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    heard: list = []
    iv.send(gcs.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 33, 100_000, 0, 0, 0, 0, 0), gcs)
    steps = int(seconds * RATE_HZ)
    wall0 = time.perf_counter()
    for k in range(steps):
        ground_station_step(iv, gcs, k / RATE_HZ, 1.0 / RATE_HZ)
        clock.advance(1.0 / RATE_HZ)
        heard += iv.step(1.0 / RATE_HZ)
    wall = time.perf_counter() - wall0
    assert abs(clock.epoch() - (EPOCH0 + seconds)) < 1e-6
    return iv.vehicle, heard, wall


def test_a_vehicle_takes_off_on_simulated_time_in_this_process():
    v, heard, wall = _fly(seed=3, seconds=20.0)
    acks = {(m.command, m.result) for m in heard if m.get_type() == "COMMAND_ACK"}
    assert (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED) in acks, acks
    assert (mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_RESULT_ACCEPTED) in acks, acks
    assert v.armed and v.mode == GUIDED and not v.landed
    assert abs(-v.pos[2] - 5.0) < 0.3, v.pos  # truth: NED, 5 m up
    pos = [m for m in heard if m.get_type() == "GLOBAL_POSITION_INT"]
    # 10 Hz as asked, on simulated time: about 200 in 20 s, however long they took to compute
    assert 190 <= len(pos) <= 202, len(pos)
    assert abs(pos[-1].relative_alt / 1000.0 - 5.0) < 0.5 and pos[-1].time_boot_ms >= 19_900, pos[-1]
    hb = [m for m in heard if m.get_type() == "HEARTBEAT"]
    assert hb[-1].custom_mode == GUIDED and hb[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    print(f"20 s of simulated flight in {wall:.2f} s of wall time ({20.0 / wall:.0f}x real time)")


def test_the_same_seed_flies_the_same_on_simulated_time():
    """Gusts and the GNSS's wander are functions of the vehicle's time: the same seed, the same
    flight, message for message (the shared sky and air are the epoch's, simulated here)."""
    a, heard_a, _ = _fly(seed=5, seconds=8.0, wind="5@270,gust=8", gnss="standalone")
    time.sleep(0.3)  # the machine's clock moves on between the two: nothing may follow it
    b, heard_b, _ = _fly(seed=5, seconds=8.0, wind="5@270,gust=8", gnss="standalone")
    assert a.pos == b.pos and a.vel == b.vel
    assert [m.get_msgbuf() for m in heard_a] == [m.get_msgbuf() for m in heard_b]


def _switch_at_speed(mode: int, speed: float = 3.0) -> tuple[float, float]:
    """One vehicle on simulated time: up to 5 m, GUIDED velocity setpoints north ramping at 1 m/s²
    to ``speed`` (m/s), 5 s on at it, then its mode set to ``mode`` as a pilot's switch sets it.
    Returns (how far north of the switch it went at most, where it was 8 s later), m, truth."""
    clock = SimTime()
    iv = InProcessVehicle(1, Home(*HOME[:3], 0.0), clock, seed=1, ready_delay=1.0)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    dt = 1.0 / RATE_HZ
    t, t_go, n0, north = 0.0, 12.0, None, []
    while t < t_go + speed + 5.0 + 8.0:
        ground_station_step(iv, gcs, t, dt)
        if t_go <= t < t_go + speed + 5.0 and round(t * RATE_HZ) % 5 == 0:  # 10 Hz setpoints
            iv.send(gcs.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY_MASK, 0, 0, 0,
                                                             min(t - t_go, speed), 0, 0, 0, 0, 0, 0, 0), gcs)
        if n0 is None and t >= t_go + speed + 5.0:
            iv.send(gcs.set_mode_encode(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode), gcs)
            n0 = iv.vehicle.pos[0]
        clock.advance(dt)
        iv.step(dt)
        t += dt
        if n0 is not None:
            north.append(iv.vehicle.pos[0] - n0)
    assert iv.vehicle.mode == mode
    return max(north), north[-1]


def test_brake_and_loiter_come_to_rest_on_along_the_way_as_arducopter_does():
    """A pilot's switch to BRAKE or LOITER at 3 m/s (`benchmarks/mode_braking.py` measures both
    fleets the same way; ArduCopter 4.7 SITL: BRAKE went on 5.22 m and stayed, LOITER went on 3.22
    m and rested 3.13 m on).  The vehicle must not fly back to where the switch was, into whoever
    follows it, as the simulated one did (it went on 3.1 m and came back 2.9 m)."""
    from sitl.modes import BRAKE, LOITER
    on, rest = _switch_at_speed(BRAKE)
    assert 4.7 <= on <= 5.7 and on - rest < 0.2, (on, rest)
    on, rest = _switch_at_speed(LOITER)
    assert 2.7 <= on <= 3.7 and rest >= 2.0, (on, rest)
