"""An interactive flight, one operator step at a time: plan, connect, preflight, take off, start,
pause/resume, abort, RTL, land, close.  The TUI calls these; they drive the same
:class:`FlightSession` (logs + fleet link + executor + safety monitor) as the headless runner.

The flight itself runs on a :class:`FlightThread` (its own event loop and thread): each step is
awaited from the caller's loop but executes there, so the caller's own work (redrawing a UI)
never delays a setpoint or a safety check.  ``listeners`` are called on the flight thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from pathlib import Path
from typing import Callable

from planning.mission import Mission
from planning.mission_files import load_mission
from ..sim.simulator import Conditions

from ..flight.executor import FlightError, MissionExecutor
from .flight_thread import FlightThread
from ..link.fleet_file import FleetConfig
from ..plan.mission_plan import MissionPlan, plan_mission
from ..plan.plan_bundle import load_bundle, plan_file
from ..rehearsal.index import rehearsal_status
from .mission_run import FlightSession
from ..sim.fleet import schedule_faults, simulated_fleet

log = logging.getLogger("gcs.operator")


class OperatorSession:
    def __init__(self, mission_path: Path | None, *, mission: Mission | None = None, fleet: FleetConfig | None = None,
                 sim: bool = False, log_dir: Path | None = None, sim_params: list[str] | None = None,
                 plan: MissionPlan | None = None, preflight_wait: float = 30.0, ready_delay: float = 1.5,
                 positioning: dict | None = None, bundle: Path | None = None, replan: bool = False,
                 conditions: Conditions | None = None, rehearsals: Path | None = None, sim_seed: int = 0,
                 faults: list | None = None):
        self.mission_path = mission_path
        self.bundle, self.replan = bundle, replan  # fly this plan bundle (checked each time it is loaded)
        # the simulated fleet's wind, GNSS class, battery
        self.conditions = conditions or Conditions(gnss=(positioning or {}).get("gnss", "ideal"))
        self.rehearsals = rehearsals  # folder searched for rehearsals of the plan's digest
        self.rehearsed = ""
        self.mission = mission or (plan.mission if plan else None)
        self.fleet, self.sim, self.log_dir = fleet, sim, log_dir
        self.sim_params = sim_params or []
        # the simulated fleet's noise seed, and its faults on the mission clock (sitl.faults.Fault)
        self.sim_seed, self.faults = sim_seed, list(faults or [])
        self.mp = plan
        if plan is not None:
            self._note_rehearsals()
        self.preflight_wait, self.ready_delay = preflight_wait, ready_delay
        # rtk_base (start a simulated base), rtk (corrections source)
        self.positioning = positioning or {}
        self.executor: MissionExecutor | None = None
        self.ended_armed: dict[int, str] = {}  # what the last flight left armed (kept after disconnecting)
        self.connection = "not connected"
        self.planning = False
        self.plan_progress = 0.0
        self.listeners: list[Callable[[str, dict], None]] = []  # event log of the flight
        self._stack: contextlib.AsyncExitStack | None = None
        self._ft: FlightThread | None = None

    def _thread(self) -> FlightThread:
        if self._ft is None:
            self._ft = FlightThread()
        return self._ft

    async def _on_flight(self, coro):
        """Run a step of the flight on the flight thread's loop."""
        return await self._thread().run(coro)

    # -- planning --------------------------------------------------------------------------
    def load(self) -> Mission:
        """(Re)load the mission file; raises MissionError naming the field."""
        if self.mission_path is not None:
            self.mission = load_mission(self.mission_path)
        assert self.mission is not None
        return self.mission

    async def plan(self, seed: int | None = None) -> MissionPlan:
        """Reload the mission (or check the plan bundle again) and plan it in a worker thread,
        updating ``plan_progress`` (0..1)."""
        if self.executor is not None:
            raise FlightError("re-planning needs the fleet disconnected (the flight is bound to its plan)")
        if self.bundle is None:
            mission = self.load()
            total = max(mission.planner.iterations, 1)
        else:
            total = max(self.mission.planner.iterations if self.mission else 150, 1)
        self.planning, self.plan_progress = True, 0.0

        def progress(state) -> None:
            self.plan_progress = state.iteration / total

        try:
            if self.bundle is not None:
                self.mp = await asyncio.to_thread(load_bundle, self.bundle, replan=self.replan, callback=progress)
                self.mission = self.mp.mission
            elif self.mission_path is not None:
                self.mp = await asyncio.to_thread(plan_file, self.mission_path, seed=seed, callback=progress)
            else:
                self.mp = await asyncio.to_thread(plan_mission, mission, seed=seed, callback=progress)
        finally:
            self.planning = False
        self.plan_progress = 1.0
        self._note_rehearsals()
        return self.mp

    def _note_rehearsals(self) -> None:
        prov = self.mp.provenance if self.mp is not None else None
        self.rehearsed = rehearsal_status(self.rehearsals, prov.digest if prov else None)

    # -- the flight ------------------------------------------------------------------------
    @property
    def airborne(self) -> bool:
        if self.executor is None:
            return False
        return any(s.armed or s.in_air for s in self.executor.link.states.values())

    @property
    def left_armed(self) -> dict[int, str]:
        """sysid -> why, for every vehicle the flight ended with armed (its pilot's ones too)."""
        ex = self.executor
        return dict(self.ended_armed) if ex is None else ex.endings.armed_at_end

    async def connect(self) -> MissionExecutor:
        if self.executor is not None:
            return self.executor
        if self.mp is None:
            raise FlightError("connect needs a plan first (p)")
        return await self._on_flight(self._connect())

    async def _connect(self) -> MissionExecutor:
        stack = contextlib.AsyncExitStack()
        try:
            fleet = self.fleet
            if self.sim:
                self.connection = "starting simulated fleet..."
                fleet, _ = await stack.enter_async_context(
                    simulated_fleet(self.mp, ready_delay=self.ready_delay, params=self.sim_params, seed=self.sim_seed,
                                    gnss=self.conditions.gnss, wind=self.conditions.wind,
                                    battery_pct=self.conditions.battery_pct,
                                    rtk_base=bool(self.positioning.get("rtk_base")),
                                    refuse_params=self.positioning.get("refuse_params")))
            if fleet is None:
                raise FlightError("no fleet: give --sim or --fleet FILE")
            session = FlightSession(self.mp, fleet, self.log_dir, rtk=self.positioning.get("rtk"))
            ex = await stack.enter_async_context(session)
            if self.sim:
                schedule_faults(ex, fleet, self.faults)
        except BaseException:
            await stack.aclose()
            self.connection = "not connected"
            raise
        for cb in self.listeners:
            session.log.listeners.append(cb)
        self._stack, self.executor = stack, ex
        names = ", ".join(f"{v.name} ({v.sysid})" for v in fleet.vehicles)
        self.connection = ("simulated " if self.sim else "") + f"fleet: {names}"
        await ex.link.wait_discovered(10.0)
        return ex

    def _ex(self) -> MissionExecutor:
        if self.executor is None:
            raise FlightError("not connected (c)")
        return self.executor

    async def preflight(self):
        return await self._on_flight(self._ex().preflight(wait_s=self.preflight_wait))

    async def takeoff(self) -> None:
        await self._on_flight(self._ex().takeoff())

    async def start(self) -> None:
        await self._on_flight(self._ex().start())

    async def pause_resume(self) -> str:
        ex = self._ex()

        async def toggle() -> str:
            if ex.paused:
                ex.resume()
                return "resumed"
            if ex.pause():
                return "paused"
            raise FlightError(f"nothing to pause (phase {ex.phase})")
        return await self._on_flight(toggle())

    async def abort(self, reason: str = "operator abort") -> bool:
        """Abort now if anything is flying (returns once the hold is sent); False if nothing to abort."""
        ex = self.executor
        if ex is None:
            return False
        self._thread().submit(ex.abort(reason))  # hold, then RTL/land; runs on even if we stop waiting
        for _ in range(100):
            if ex.outcome == "aborted" or ex.phase in ("idle", "ready", "refused", "landed"):
                break
            await asyncio.sleep(0.01)
        return ex.outcome == "aborted"

    async def return_to_launch(self) -> None:
        await self._on_flight(self._ex().return_to_launch())

    async def land(self) -> None:
        await self._on_flight(self._ex().land())

    async def close(self) -> None:
        """Leave: vehicles still airborne are first held together on the plan, and their own GCS
        failsafe then returns them at the heights and times the return proof chose (never left
        without a command, never all sent home at once)."""
        if self._ft is not None:
            await self._on_flight(self._close())
            self._ft.stop()
            self._ft = None

    async def _close(self) -> None:
        ex = self.executor
        if ex is not None:
            self.ended_armed = ex.endings.armed_at_end
            for s, st in ex.link.states.items():  # quitting in the air leaves them armed too: the TUI exits 7
                if st.armed and s not in self.ended_armed:
                    self.ended_armed[s] = f"{st.label}: armed in {st.mode} when the operator quit (its own failsafe takes it)"
        if ex is not None and self.airborne and ex.phase not in ("returning", "landing", "aborting"):
            await ex.hand_over_to_failsafe("operator: quit")
            ex.log.event("quit", action="failsafe", sysids=[s for s, st in ex.link.states.items() if st.armed])
        if self._stack is not None:
            stack, self._stack = self._stack, None
            await stack.aclose()
        self.executor = None
        self.connection = "not connected"
