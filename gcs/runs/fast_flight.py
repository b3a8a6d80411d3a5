"""One flight on simulated time, start to end, as a plain function (issue 30): the simulated fleet
in this process (:mod:`gcs.sim.in_process_fleet`), the GCS's own session and flight
(:class:`gcs.runs.mission_run.FlightSession`, :func:`gcs.runs.mission_run.fly`) on a new loop
whose time is simulated (:func:`gcs.flight.flight_time.simulated_loop`).  What ``run --sim
--fast`` flies, for callers that are not the CLI: rehearsal workers, benchmarks, tests.

Blocking: it runs its own loop to the end (call it from a thread or a process of its own when a
loop is already running).  Times: ``sim_s`` simulated seconds flown, ``wall_s`` and ``cpu_s`` of
this process's machine.
"""

from __future__ import annotations

import asyncio
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Awaitable, Callable

from ..flight.flight_time import simulated_loop
from ..plan.mission_plan import MissionPlan
from ..sim.fleet import schedule_faults
from ..sim.simulator import Conditions, Fault
from ..sim.in_process_fleet import in_process_fleet
from .mission_run import FlightResult, FlightSession, fly


OPERATOR_END_S = 5.0  # s (simulated) the operator may take to finish after the flight ended
FAST_NICE = 10  # the niceness a process flying on simulated time takes (Unix; 0 is a normal process's)


def yield_cpu_to_real_time() -> int:
    """Make this process (and every process it starts from now on) nice ``FAST_NICE``: a flight
    on simulated time is indifferent to when it gets the CPU, while real-time flights on the same
    machine (a real-time rehearsal, SITL, the vehicle processes of ``run --sim``, the test suite's
    real-time flights) are judged on their timing and must not wait behind it.  Never raises;
    returns the niceness the process has now (unchanged where it is already nicer, or the system
    does not allow it)."""
    try:
        now = os.nice(0)
        return os.nice(FAST_NICE - now) if now < FAST_NICE else now
    except (AttributeError, OSError):  # not Unix, or not permitted: stay as it is
        return 0


class OperatorStillWaiting(RuntimeError):
    """The flight ended while its operator still waited for something that did not come."""

    def __init__(self, summary: dict):
        self.summary = summary
        super().__init__(f"the flight ended (outcome {summary.get('outcome')!r}, rule {summary.get('abort_rule')!r}: "
                         f"{summary.get('abort_reason')}) while the operator still waited")


@dataclass
class FastFlight:
    """A flight's result (outcome, exit code, summary) and what it cost."""

    result: FlightResult
    sim_s: float   # simulated seconds from the fleet's boot to the end (landed, or left)
    wall_s: float
    cpu_s: float
    executor: object = None
    # sysid -> what that vehicle spoke at the end (1 or 2) and how many MAVLink 2 frames it heard
    # while it spoke MAVLink 1 (a Solo-shaped vehicle answers one in MAVLink 2 from then on)
    wire: dict[int, dict] | None = None

    @property
    def speedup(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")


def fly_fast(mp: MissionPlan, *, log_dir: Path | None = None, truth_dir: Path | None = None,
             conditions: Conditions = Conditions(), seed: int = 0, firmware: str = "4x",
             params: list[str] | None = None, faults: list[Fault] | None = None,
             refuse_params: list[str] | None = None, ready_delay: float = 1.5, preflight_wait: float = 30.0,
             images: bool = False, epoch: float | None = None,
             operator: Callable[[object], Awaitable[None]] | None = None) -> FastFlight:
    """Fly ``mp`` on simulated time with the in-process simulated fleet in ``conditions``; logs to
    ``log_dir`` (and the cameras' pictures there, with ``images``), truth CSVs to ``truth_dir``.
    ``epoch``: the Unix time of simulated 0 (now by default).  ``operator(executor)``: a coroutine
    run beside the flight (pauses, aborts: the operator's keys)."""

    async def main() -> tuple[FlightResult, object, dict[int, dict]]:
        async with in_process_fleet(mp, ready_delay=ready_delay, firmware=firmware, seed=seed, truth_dir=truth_dir,
                                    params=list(params or []), wind=conditions.wind, gnss=conditions.gnss,
                                    battery_pct=conditions.battery_pct, refuse_params=list(refuse_params or []),
                                    images_dir=log_dir if images else None) as (cfg, fleet):
            async with FlightSession(mp, cfg, log_dir, link_factory=fleet.make_link) as ex:
                schedule_faults(ex, cfg, list(faults or []), fleet)
                op = asyncio.get_running_loop().create_task(operator(ex)) if operator is not None else None
                try:
                    res = await fly(ex, preflight_wait=preflight_wait)
                    if op is not None:  # the operator's own end (an assertion of its own is raised here)
                        try:
                            await asyncio.wait_for(op, OPERATOR_END_S)
                        except asyncio.TimeoutError:
                            raise OperatorStillWaiting(ex.summary()) from None
                    wire = {sysid: {"mavlink": 1 if iv.vehicle.wire_v1 else 2, "v2_heard": iv.vehicle.v2_heard}
                            for sysid, iv in fleet.vehicles.items()}
                    return res, ex, wire
                finally:
                    if op is not None and not op.done():
                        op.cancel()

    wall0, cpu0 = time.perf_counter(), time.process_time()
    loop = simulated_loop(time.time() if epoch is None else epoch)
    try:
        with asyncio.Runner(loop_factory=lambda: loop) as runner:
            result, ex, wire = runner.run(main())
            sim_s = loop.time()
    finally:
        loop.close()
    return FastFlight(result, sim_s, time.perf_counter() - wall0, time.process_time() - cpu0, ex, wire)
