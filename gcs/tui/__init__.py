"""The Textual field UI.  :func:`make_app` builds it for the CLI, the tests and the benchmarks alike."""

from __future__ import annotations

from pathlib import Path

from planning.mission import Mission
from planning.mission_files import load_mission
from planning.problems import MissionError

from ..link.fleet_file import FleetConfig
from ..plan.mission_plan import MissionPlan
from ..runs.operator_session import OperatorSession
from .app import FormationApp
from .view import ViewModel, plan_view


def make_app(mission: str | Path | Mission | None = None, *, fleet: FleetConfig | None = None, sim: bool | None = None,
             plan: MissionPlan | None = None, log_dir: Path | None = None, sim_params: list[str] | None = None,
             refresh_hz: float = 10.0, frozen_view: ViewModel | None = None, preflight_wait: float = 30.0,
             clock=None, positioning: dict | None = None, bundle: Path | None = None, replan: bool = False,
             conditions=None, rehearsals: Path | None = None, sim_seed: int = 0, faults=None) -> FormationApp:
    """The field UI for a mission (path or model) or a plan bundle (``bundle``, with its checked
    ``plan``).  A mission file that cannot be loaded gives the app an error screen instead of an
    exception.  ``sim`` defaults to True when no fleet is given; ``conditions`` (wind, GNSS class,
    battery) set up the simulated fleet, ``sim_seed`` its noise and ``faults`` (sitl.faults.Fault,
    on the mission clock) what goes wrong in it; ``rehearsals`` is searched for rehearsals of the plan."""
    import time

    err = None
    path = None
    m: Mission | None = plan.mission if plan else None
    if isinstance(mission, Mission):
        m = mission
    elif mission is not None:
        path = Path(mission)
        if m is None:
            try:
                m = load_mission(path)
            except MissionError as exc:
                err = exc
    session = OperatorSession(path, mission=m, fleet=fleet, sim=(fleet is None) if sim is None else sim,
                              log_dir=log_dir, sim_params=sim_params, plan=plan, preflight_wait=preflight_wait,
                              positioning=positioning or {}, bundle=bundle, replan=replan, conditions=conditions,
                              rehearsals=rehearsals, sim_seed=sim_seed, faults=faults)
    return FormationApp(session, refresh_hz=refresh_hz, frozen_view=frozen_view, load_error=err,
                        clock=clock or time.time)


__all__ = ["make_app", "plan_view", "FormationApp"]
