"""Fly a planned mission with the real GCS against the simulated fleet, in-process."""

from __future__ import annotations

import asyncio
import dataclasses
import json
from pathlib import Path

from gcs.mission_plan import MissionPlan
from gcs.mission_run import FlightSession, fly, schedule_faults, simulated_fleet
from sitl.faults import parse_fault

from .truth import load_truth

# faster climbs and descents than a stock Solo, so returns and landings do not dominate the suite
SIM_FAST = ["LAND_SPEED=200", "WPNAV_SPEED_UP=300", "WPNAV_SPEED_DN=300"]


def with_execution(mp: MissionPlan, **changes) -> MissionPlan:
    """The same plan with some ``execution`` settings changed (nothing is re-planned)."""
    m = mp.mission
    m2 = m.model_copy(update={"execution": m.execution.model_copy(update=changes)})
    return dataclasses.replace(mp, mission=m2)


@dataclasses.dataclass
class Flight:
    result: object
    summary: dict
    events: list[dict]
    truth: list[dict]
    executor: object

    def events_of(self, kind: str) -> list[dict]:
        return [e for e in self.events if e["kind"] == kind]


async def fly_sim(mp: MissionPlan, tmp_path: Path, *, faults: tuple[str, ...] = (), operator=None,
                  params=SIM_FAST, **execution) -> Flight:
    """Preflight, take off, fly and return ``mp`` with three simulated vehicles; logs under tmp_path."""
    if execution:
        mp = with_execution(mp, **execution)
    truth_dir, log_dir = tmp_path / "truth", tmp_path / "log"
    async with simulated_fleet(mp, ready_delay=1.0, truth_dir=truth_dir, params=list(params)) as (cfg, _fleet):
        async with FlightSession(mp, cfg, log_dir) as ex:
            schedule_faults(ex, cfg, [parse_fault(f) for f in faults])
            op = asyncio.create_task(operator(ex)) if operator else None
            res = await fly(ex, preflight_wait=20.0)
            if op is not None:
                try:
                    await asyncio.wait_for(op, 5.0)
                except TimeoutError:
                    s = ex.summary()
                    raise AssertionError(f"the flight ended (outcome {s['outcome']!r}, rule {s['abort_rule']!r}: "
                                         f"{s['abort_reason']}) while the operator still waited") from None
    summary = json.loads((log_dir / "summary.json").read_text())
    events = [json.loads(line) for line in (log_dir / "events.jsonl").read_text().splitlines()]
    truth = [load_truth(truth_dir / f"truth-{n}.csv", mp.mission.frame) for n in range(1, mp.trajectories.n_uavs + 1)]
    return Flight(res, summary, events, truth, ex)
