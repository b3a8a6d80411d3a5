"""Simulated vehicles stepped in the caller's process on simulated time (issue 30): the same
:class:`sitl.vehicle.SimVehicle` the fleet launcher runs as a process, its clock a
:class:`SimTime` the caller advances, its radio a :class:`sitl.link.MemoryLink`.  What it is told
and what it says is MAVLink, as over UDP: the caller packs messages with its own pymavlink
``MAVLink`` object and gets back the vehicle's, parsed.

Nothing here waits on the machine's clock, so a simulated second costs only its CPU.  Units:
seconds; the vehicle's own frames as in :mod:`sitl.vehicle` (NED about home, m).
"""

from __future__ import annotations

import math
import random

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .geodesy import Home
from .link import MemoryLink
from .modes import GUIDED
from .vehicle import SimVehicle

EPOCH0 = 1_790_000_000.0  # s: the Unix time of simulated time 0, unless the caller chooses one


class SimTime:
    """Seconds of simulated time (monotonic from 0) and the Unix time they stand for."""

    def __init__(self, epoch0: float = EPOCH0):
        self.t, self.epoch0 = 0.0, float(epoch0)

    def now(self) -> float:
        return self.t

    def epoch(self) -> float:
        return self.epoch0 + self.t

    def advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"simulated time runs forward only, not by {dt} s")
        self.t += dt


class InProcessVehicle:
    """One :class:`SimVehicle` on ``time`` (a :class:`SimTime`, or anything with its ``now()`` and
    ``epoch()``: the GCS's simulated loop) with a radio of queues; ``vehicle_kw`` as SimVehicle
    takes them (wind, gnss, faults, firmware ...)."""

    def __init__(self, sysid: int, home: Home, time, *, seed: int = 0, **vehicle_kw):
        self.time = time
        self.radio = MemoryLink(random.Random(seed))
        self.vehicle = SimVehicle(sysid=sysid, home=home, gcs_addr=("memory", 0), seed=seed, clock=time.now,
                                  epoch=time.epoch, link=self.radio, **vehicle_kw)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True

    def send(self, msg: mavlink.MAVLink_message, packer: mavlink.MAVLink) -> None:
        """``msg`` packed by the caller's ``packer`` (its system and component ids, its sequence)."""
        self.radio.deliver(msg.pack(packer))

    def step_datagrams(self, dt: float) -> list[bytes]:
        """Step the vehicle by ``dt`` s of its time (its clock has moved on); every datagram it
        sent meanwhile, as UDP would carry them."""
        self.vehicle.step(dt)
        out = list(self.radio.outbox)
        self.radio.outbox.clear()
        return out

    def step(self, dt: float) -> list[mavlink.MAVLink_message]:
        """:meth:`step_datagrams`, parsed."""
        out: list[mavlink.MAVLink_message] = []
        for data in self.step_datagrams(dt):
            out += self._parser.parse_buffer(data) or []
        return out

    def close(self) -> None:
        self.vehicle.close()


ARM_AT_S, TAKE_OFF_AT_S = 3.0, 4.0  # s of simulated time: after a 1-2 s warm-up (ready_delay)


def ground_station_step(iv: InProcessVehicle, packer: mavlink.MAVLink, t: float, dt: float,
                        take_off_m: float = 5.0) -> None:
    """What a minimal GCS sends in the step from ``t`` to ``t + dt`` (s): its HEARTBEAT once a
    second, GUIDED and arm at :data:`ARM_AT_S`, NAV_TAKEOFF to ``take_off_m`` at
    :data:`TAKE_OFF_AT_S`.  For the tests and benchmarks that fly a vehicle with no GCS."""
    sysid = iv.vehicle.sysid

    def crossed(at: float) -> bool:  # ``at`` falls in this step (to a nanosecond of float error)
        return t - 1e-9 <= at < t + dt - 1e-9

    if crossed(float(math.ceil(t - 1e-9))):  # a whole second
        iv.send(packer.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0), packer)
    if crossed(ARM_AT_S):
        iv.send(packer.set_mode_encode(sysid, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED), packer)
        iv.send(packer.command_long_encode(sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
                packer)
    if crossed(TAKE_OFF_AT_S):
        iv.send(packer.command_long_encode(sysid, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, take_off_m),
                packer)
