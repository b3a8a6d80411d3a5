"""Fly a planned mission with the real GCS against the simulated fleet, in-process."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import shutil
from pathlib import Path

import yaml

from pymavlink import mavutil

from gcs.plan.mission_plan import MissionPlan
from gcs.runs.fast_flight import OperatorStillWaiting, fly_fast
from gcs.runs.mission_run import FlightSession, fly
from gcs.sim.fleet import schedule_faults, simulated_fleet
from sitl.faults import parse_fault
from wire.reframe import MAGIC_V1

from .load import cpu_slot, niced, slowdown
from .truth import common_grid, load_truth, min_separation, obstacle_intrusions

MISSIONS = Path(__file__).resolve().parents[1] / "missions"

# faster climbs and descents than a stock Solo, so returns and landings do not dominate the suite
SIM_FAST = ["LAND_SPEED=200", "WPNAV_SPEED_UP=300", "WPNAV_SPEED_DN=300"]


def mission_copy(folder: Path, name: str, **execution) -> Path:
    """A shipped mission (``name``: file name in missions/) written into ``folder`` beside a copy
    of its site file, with some ``execution`` settings changed (a dict value replaces the whole
    sub-table, e.g. ``fence={...}``): for the CLI tests that fly a variant of a mission file."""
    d = yaml.safe_load((MISSIONS / name).read_text())
    d.setdefault("execution", {}).update(execution)
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(MISSIONS / d["site"], folder / d["site"])
    out = folder / name
    out.write_text(yaml.safe_dump(d))
    return out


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
    wire: dict[int, dict] | None = None  # a fast flight's: FastFlight.wire (a real-time one has tlogs)

    def events_of(self, kind: str) -> list[dict]:
        return [e for e in self.events if e["kind"] == kind]


async def fly_sim(mp: MissionPlan, tmp_path: Path, *, faults: tuple[str, ...] = (), operator=None,
                  params=SIM_FAST, firmware: str = "4x", fast: bool = False, **execution) -> Flight:
    """Preflight, take off, fly and return ``mp`` with three simulated vehicles (``firmware``:
    ``solo`` for Solo-shaped ones); logs, tlogs and truth under tmp_path.  ``fast``: on simulated
    time, the fleet in this process (gcs.runs.fast_flight: what ``run --sim --fast`` flies), in a
    thread of its own; else in real time over UDP and MAVSDK."""
    if execution:
        mp = with_execution(mp, **execution)
    truth_dir, log_dir = tmp_path / "truth", tmp_path / "log"
    if fast:
        def flown_fast():
            with cpu_slot():
                return fly_fast(mp, log_dir=log_dir, truth_dir=truth_dir, params=list(params), firmware=firmware,
                                faults=[parse_fault(f) for f in faults], ready_delay=1.0, preflight_wait=20.0,
                                operator=operator)

        try:
            flown = await asyncio.to_thread(niced, flown_fast)
        except OperatorStillWaiting as exc:
            raise AssertionError(str(exc)) from None
        flight = _flight(flown.result, flown.executor, mp, log_dir, truth_dir)
        flight.wire = flown.wire
        return flight
    async with simulated_fleet(mp, ready_delay=1.0, truth_dir=truth_dir, params=list(params),
                               firmware=firmware) as (cfg, _fleet):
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
    return _flight(res, ex, mp, log_dir, truth_dir)


def _flight(res, ex, mp: MissionPlan, log_dir: Path, truth_dir: Path) -> Flight:
    summary = json.loads((log_dir / "summary.json").read_text())
    events = [json.loads(line) for line in (log_dir / "events.jsonl").read_text().splitlines()]
    truth = [load_truth(truth_dir / f"truth-{n}.csv", mp.mission.frame) for n in range(1, mp.trajectories.n_uavs + 1)]
    return Flight(res, summary, events, truth, ex)


def clock_diagnosis(summary: dict) -> str:
    """Why the mission clock may have fallen behind, from a flight's summary: the stream's stalls,
    the seconds the clock lost, the worst tracking error and how late the positions arrived."""
    delays = {k: v.get("position_delay", {}) for k, v in summary.get("links", {}).items()}
    late = ", ".join(f"UAV{k} p99 {d.get('p99_ms')} max {d.get('max_ms')} ms" for k, d in delays.items())
    return (f"stream stalled {summary['stalled_s']:.2f} s, clock {summary['behind_plan_s']:.2f} s behind the wall, "
            f"worst tracking error {summary['max_tracking_error_m']:.2f} m; the clock waited at boundaries "
            f"{summary.get('gate_waits') or 'never'}; positions late by {late or 'n/a'}")


def judge_completed(flight, mp, t_tol: float = 1.5) -> None:
    """A completed flight on ground truth: every vehicle down and disarmed, separation and
    clearance held, t1..t4 within ``t_tol`` s of plan, the overhead failsafe as proven."""
    m = mp.mission
    assert flight.result.outcome == "completed", flight.summary["abort_reason"]
    assert flight.result.exit_code == 0
    # every vehicle down and disarmed, on ground truth
    for n, tr in enumerate(flight.truth):
        assert tr["landed"][-1] == 1 and tr["armed"][-1] == 0, f"UAV{n + 1} did not end landed and disarmed"
    _, pos = common_grid(flight.truth)
    assert min_separation(pos) >= 2 * m.constraints.r_q
    assert obstacle_intrusions(pos, m.site(), m.constraints.r_q) == []
    # t1..t4 on the mission clock within t_tol of plan, for every transition
    assert len(flight.summary["transitions"]) == len(mp.trajectories.transitions) == len(m.reconfiguration.gaps)
    for tr in flight.summary["transitions"]:
        assert set(tr["actual"]) == {"t1", "t2", "t3", "t4"}
        for k, planned in tr["planned"].items():
            assert abs(tr["actual"][k] - planned) <= t_tol, \
                (f"{tr['shape']} {k}: planned {planned:.2f} s, the clock crossed it at {tr['actual'][k]:.2f} s "
                 f"(allowed {t_tol:.2f} s); {clock_diagnosis(flight.summary)}")
    s = flight.summary
    # a mission that passes under the deck (every shipped one but the deck's own, which stays
    # beside it): each vehicle held FS_GCS_ENABLE 7 through the proof's brake windows and holds
    # the mission's value (RTL) again at the end; one that never does swaps nothing
    over = s["overhead_failsafe"]
    windows = flight.executor.return_proof.brake_windows
    assert over["windows_s"] == [[round(a, 2), round(b, 2)] for a, b in windows]
    assert bool(windows) == (m.name != "bridge-deck"), windows
    for n in range(1, len(flight.truth) + 1):
        held = [e["held"] for e in flight.events_of("gcs_failsafe") if e["sysid"] == n]
        assert held[:2] == ([7, m.execution.fs_gcs_enable] if windows else []), (n, held)
    if windows:
        assert len(over["held"]) == len(flight.truth) and set(over["held"].values()) == {m.execution.fs_gcs_enable}
    assert s["min_separation_m"] >= 2 * m.constraints.r_q
    assert s["max_pair_distance_m"] <= m.constraints.d_com
    assert s["max_tracking_error_m"] < m.execution.tracking_abort
    # 20 Hz, ticks that came over a period late skipped (setpoint_stream): a loaded machine's
    # late ticks lower the rate, so the floor is scaled by its slowdown (18.3 Hz on a loaded CI)
    assert 19.0 / slowdown() <= s["setpoint_rate_hz"] <= 21.0, s["setpoint_rate_hz"]


def assert_only_mavlink1_to_the_vehicles(log: Path, n_vehicles: int) -> None:
    """The tlogs (what crossed each vehicle's wire, both ways): not one MAVLink 2 frame, and on
    the wire every vehicle is system 1."""
    for n in range(1, n_vehicles + 1):
        conn = mavutil.mavlink_connection(str(log / f"vehicle-{n}.tlog"))
        kinds = {1: 0, 2: 0}
        sources = set()
        while (m := conn.recv_match()) is not None:
            kinds[1 if m.get_msgbuf()[0] == MAGIC_V1 else 2] += 1
            sources.add(m.get_srcSystem())
        assert kinds[2] == 0 and kinds[1] > 1000, (n, kinds)
        assert 1 in sources and n not in sources - {1}, (n, sources)
