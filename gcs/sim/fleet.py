"""A simulated fleet to fly: vehicle processes at the plan's start slots (:func:`simulated_fleet`),
and faults sent to their control sockets when the mission clock starts (:func:`schedule_faults`,
T counted on that clock)."""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path
from typing import TYPE_CHECKING, AsyncIterator

from sitl.faults import BASE, Fault
from sitl.fleet import SimFleet, send_control
from sitl.wind import CALM, WindSpec

from ..link.fleet_file import FleetConfig, parse_fleet
from ..plan.mission_plan import MissionPlan
from .fleet_launch import build_specs, scene_of, start_slot_homes

if TYPE_CHECKING:
    from ..flight.executor import MissionExecutor


@contextlib.asynccontextmanager
async def simulated_fleet(mp: MissionPlan, *, ready_delay: float = 1.5, firmware: str = "4x", seed: int = 0,
                          truth_dir: Path | None = None, params: list[str] | None = None,
                          wind: WindSpec = CALM, ready_timeout: float = 60.0, gnss: str = "ideal",
                          battery_pct: float = 100.0, rtk_base: bool = False, faults: list[Fault] | None = None,
                          refuse_params: list[str] | None = None,
                          images_dir: Path | None = None) -> AsyncIterator[tuple[FleetConfig, SimFleet]]:
    """Simulated vehicles (one process each) at the plan's start slots, in the day's ``wind``, with
    batteries at ``battery_pct`` and receivers of class ``gnss``, and (``rtk_base``) a simulated RTK base at the site's origin whose caster URL the fleet
    config carries as ``rtk``; stopped on exit, whatever happens.  ``faults`` here are only the
    base's own launch-time ones (mission-clock faults go through :func:`schedule_faults`).
    ``refuse_params``: ``SYSID:NAME`` parameter writes a vehicle denies.  ``images_dir``: each
    vehicle's camera writes its pictures to ``camera-N/`` there (what the scene ``scene.json``
    there looks like from its true pose; none without it: rendering costs a core a twentieth of a
    second a picture)."""
    homes = start_slot_homes(mp.mission, mp=mp)
    if truth_dir is not None:
        truth_dir = truth_dir.resolve()  # the vehicles run in the project's folder, not the caller's
        truth_dir.mkdir(parents=True, exist_ok=True)
    if images_dir is not None:
        images_dir = images_dir.resolve()
        images_dir.mkdir(parents=True, exist_ok=True)
    specs = build_specs(homes, truth_dir=truth_dir, images_dir=images_dir)
    scene = scene_of(mp.mission).write(images_dir / "scene.json") if images_dir is not None else None
    f = mp.mission.frame
    fleet = SimFleet(specs, firmware=firmware, ready_delay=ready_delay, seed=seed, params=params, wind=wind, scene=scene,
                     gnss=gnss, battery_pct=battery_pct, rtk_base_at=(f.lat0, f.lon0, f.alt0) if rtk_base else None, faults=faults,
                     refuse_params=refuse_params)
    fleet.start()
    try:
        missing = await asyncio.to_thread(fleet.wait_ready, ready_timeout)
        if missing:
            tail = "; ".join(f"[{s or 'rtk base'}] {' | '.join(fleet.output[s][-3:])}" for s in missing)
            raise RuntimeError(f"simulated vehicles {missing} did not start: {tail}")
        yield parse_fleet(fleet.fleet_dict(), "simulated fleet"), fleet
    finally:
        # vehicles still in the air (leaving at once, quitting the UI in flight) fly on and come
        # down on their own failsafe, as real ones would; only those on the ground stop with us
        await asyncio.to_thread(fleet.release)
        await asyncio.to_thread(fleet.stop)



def schedule_faults(ex: MissionExecutor, fleet: FleetConfig, faults: list[Fault], in_process=None) -> None:
    """Send each fault to its vehicle when the mission clock starts (T on that clock): to its
    control socket, or straight to it in an in-process fleet (``in_process``:
    :class:`gcs.sim.in_process_fleet.InProcessFleet`)."""
    if not faults:
        return
    if in_process is not None:
        for f in faults:
            if f.sysid == BASE or f.sysid not in in_process.vehicles:
                raise ValueError(f"fault {f.to_spec()}: " + ("no simulated RTK base in the in-process fleet"
                                                            if f.sysid == BASE else f"no vehicle {f.sysid}"))

        async def send(f: Fault) -> str:
            return await in_process.control(f.sysid, f"inject {f.to_spec()}")
    else:
        addr = {v.sysid: v.control for v in fleet.vehicles}
        addr[BASE] = fleet.rtk_control
        for f in faults:
            if not addr.get(f.sysid):
                raise ValueError(f"fault {f.to_spec()}: " + ("no simulated RTK base (--rtk-base)" if f.sysid == BASE else
                                                            f"vehicle {f.sysid} has no control socket (simulated vehicles only)"))

        async def send(f: Fault) -> str:
            try:
                return await asyncio.to_thread(send_control, addr[f.sysid], f"inject {f.to_spec()}")
            except OSError as exc:
                return f"error: {exc}"

    tasks: list[asyncio.Task] = []  # kept referenced until done

    def on_start() -> None:
        async def send_all():
            for f in faults:
                ex.log.event("fault_injected", spec=f.to_spec(), reply=await send(f))
        tasks.append(asyncio.get_running_loop().create_task(send_all(), name="faults"))

    ex.mission_start_listeners.append(on_start)
