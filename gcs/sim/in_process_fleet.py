"""The simulated fleet in the GCS's own process, on the loop's time (issue 30): the same
:class:`sitl.vehicle.SimVehicle` the launcher runs as processes (:func:`gcs.sim.fleet.simulated_fleet`),
each stepped at :data:`PHYSICS_HZ` by one task of the running loop, and reached through
:class:`gcs.link.pymavlink_link.PymavlinkFleetLink` (pymavlink frames through queues, no socket).

On a simulated loop (:func:`gcs.flight.flight_time.simulated_loop`) nothing waits on the machine's
clock, so a flight runs as fast as the CPU allows; on a standard loop it runs in real time.  The
vehicles are those of ``--sim`` with the same seeds (vehicle ``seed * 100 + n``, the fleet's air
and sky ``seed``), homes (below the start slots), conditions, parameters and refusals; their
truth CSVs and camera cards are written as theirs.  What this skips of ``--sim``: the vehicle
processes, UDP, the link adapter and its tlogs, MAVSDK, the simulated RTK base.

When the run is over with vehicles still in the air (a run that left at once), they fly on
under their own failsafes, stepped without a GCS, until each is down and disarmed (at most
:data:`AFTERLIFE_S` of their time), as the launcher's detached vehicles do.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from pathlib import Path
from typing import AsyncIterator

from sitl.fleet import parse_refusals
from sitl.geodesy import Home
from sitl.in_process import InProcessVehicle
from sitl.wind import CALM, WindSpec

from ..flight import flight_time
from ..link.fleet_file import FleetConfig, parse_fleet
from ..link.pymavlink_link import PymavlinkFleetLink
from ..plan.mission_plan import MissionPlan
from .fleet_launch import scene_of, start_slot_homes

log = logging.getLogger("gcs.sim")

PHYSICS_HZ = 50.0      # the vehicles' step rate, as the vehicle processes run
AFTERLIFE_S = 600.0    # s of their time vehicles left in the air fly on for, at most (sitl.vehicle.DETACHED_MAX_S)
GCS_SYSID = 255


class _LoopTime:
    """A loop's time as the vehicles' clock: monotonic s (``now``, the loop's own ``time``) and
    Unix s (``epoch``, :func:`gcs.flight.flight_time.epoch` of that loop)."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.now = loop.time
        offset = getattr(loop, "epoch_offset", None)
        self.epoch = (lambda: offset + loop.time()) if offset is not None else time.time


class InProcessFleet:
    """The vehicles, the task that steps them, and the link's transport to them."""

    def __init__(self, vehicles: dict[int, InProcessVehicle], fleet: FleetConfig):
        self.vehicles = vehicles  # the GCS's sysid (fleet-unique, shared ids or not) -> vehicle
        self.fleet = fleet
        self.link: PymavlinkFleetLink | None = None
        self.dt = 1.0 / PHYSICS_HZ
        self.steps = 0
        self.detached: set[int] = set()  # as SimFleet's: vehicles that flew on after the run (none here)
        self.severed = False  # the GCS is gone (sever): nothing more goes to or comes from the vehicles

    def transmit(self, sysid: int, data: bytes) -> None:
        """The GCS's frames to vehicle ``sysid`` (for its next step)."""
        iv = self.vehicles.get(sysid)
        if iv is not None and not self.severed:
            iv.radio.deliver(data)

    def sever(self) -> None:
        """The GCS dies here, as a killed process does: from now on not one frame of its reaches a
        vehicle and none of theirs reaches it; the vehicles fly on under their own failsafes."""
        self.severed = True
        self.link = None

    def make_link(self, fleet: FleetConfig, frame, on_event=None) -> PymavlinkFleetLink:
        """The fleet link to these vehicles (one at a time)."""
        link = PymavlinkFleetLink(fleet, frame, self.transmit, on_event=on_event)
        if not self.severed:
            self.link = link
        return link

    def step(self) -> None:
        """One physics step of every vehicle; what each sent goes to the link."""
        for sysid, iv in self.vehicles.items():
            for data in iv.step_datagrams(self.dt):
                if self.link is not None:
                    self.link.receive(sysid, data)
        self.steps += 1

    async def run(self) -> None:
        """Step every vehicle at :data:`PHYSICS_HZ` on the loop's time, for ever."""
        t_next = flight_time.now()
        while True:
            t_next += self.dt
            await asyncio.sleep(max(0.0, t_next - flight_time.now()))
            self.step()

    async def control(self, sysid: int, line: str) -> str:
        """A control-socket line (``inject SPEC``, ``state`` ...) to vehicle ``sysid``, answered
        as its socket would."""
        iv = self.vehicles.get(sysid)
        return iv.vehicle._control(line) if iv is not None else f"error no vehicle {sysid}"

    async def land_the_rest(self) -> None:
        """Step vehicles still armed (no GCS any more) until each is down and disarmed."""
        end = flight_time.now() + AFTERLIFE_S
        self.sever()
        while flight_time.now() < end and any(iv.vehicle.armed for iv in self.vehicles.values()):
            await asyncio.sleep(self.dt)
            self.step()

    def close(self) -> None:
        for iv in self.vehicles.values():
            iv.close()


@contextlib.asynccontextmanager
async def in_process_fleet(mp: MissionPlan, *, ready_delay: float = 1.5, firmware: str = "4x", seed: int = 0,
                           truth_dir: Path | None = None, params: list[str] | None = None, wind: WindSpec = CALM,
                           ready_timeout: float = 60.0, gnss: str = "ideal", battery_pct: float = 100.0,
                           refuse_params: list[str] | None = None,
                           images_dir: Path | None = None) -> AsyncIterator[tuple[FleetConfig, InProcessFleet]]:
    """The simulated fleet of :func:`gcs.sim.fleet.simulated_fleet` (its arguments, but no RTK
    base), in this process on the running loop's time; yields once every vehicle is ready (GPS
    and EKF warmed up), with the fleet config the link flies (``memory://N`` vehicles)."""
    homes = start_slot_homes(mp.mission, mp=mp)
    if truth_dir is not None:
        truth_dir = Path(truth_dir).resolve()
        truth_dir.mkdir(parents=True, exist_ok=True)
    scene = None
    if images_dir is not None:
        images_dir = Path(images_dir).resolve()
        images_dir.mkdir(parents=True, exist_ok=True)
        scene = scene_of(mp.mission).write(images_dir / "scene.json")
    refusals = parse_refusals(refuse_params or [])
    overrides = [p.partition("=") for p in params or []]
    clock = _LoopTime(asyncio.get_running_loop())
    vehicles, entries = [], []
    solo = firmware == "solo"
    for i, (lat, lon, alt, hdg) in enumerate(homes):
        n = i + 1
        truth = str(truth_dir / f"truth-{n}.csv") if truth_dir is not None else None
        iv = InProcessVehicle(1 if solo else n, Home(lat, lon, alt, hdg), clock, seed=seed * 100 + n,
                              firmware=firmware, gcs_sysid=GCS_SYSID, ready_delay=ready_delay, wind=wind,
                              air_seed=seed, battery_pct=battery_pct, gnss=gnss, sky_seed=seed, truth_log=truth,
                              refuse_params=tuple(refusals.get(n, ())), vehicle=n)
        for name, _, value in overrides:
            if name not in iv.vehicle.params:
                raise ValueError(f"--sim-param {name}={value}: the simulated vehicle has no parameter {name!r}")
            iv.vehicle.params[name] = (float(value), iv.vehicle.params[name][1])
        entry = {"name": f"sim-{n}", "sysid": 1 if solo else n, "url": f"memory://{n}", "slot": i}
        if solo:
            entry["mavlink"] = 1
        if truth:
            entry["truth_log"] = truth
        if scene is not None:
            card = str(images_dir / f"camera-{n}")
            iv.vehicle.open_card(str(scene), card)
            entry["images"] = card
        vehicles.append(iv)
        entries.append(entry)
    cfg = parse_fleet({"gcs_sysid": GCS_SYSID, "vehicles": entries}, "in-process simulated fleet")
    sim = InProcessFleet({v.sysid: iv for v, iv in zip(cfg.vehicles, vehicles)}, cfg)
    stepper = asyncio.get_running_loop().create_task(sim.run(), name="in-process-fleet")
    try:
        deadline = flight_time.now() + ready_timeout
        while not all(iv.vehicle.ready for iv in vehicles):
            if flight_time.now() > deadline:
                raise RuntimeError(f"simulated vehicles not ready within {ready_timeout:.0f} s of their time")
            await asyncio.sleep(0.1)
        yield cfg, sim
    finally:
        stepper.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await stepper
        try:
            await asyncio.shield(sim.land_the_rest())
        finally:
            sim.close()
