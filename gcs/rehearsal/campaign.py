"""Rehearsals: N simulated flights of one approved plan, K at a time, judged on ground truth.

Every run is ``formation-gcs run --plan BUNDLE --sim --sim-seed S --json`` in a process of its
own (its own MAVSDK, its own simulated fleet on free ports), so a run is exactly what a person
replays alone with the command the report gives.  Each run has its own seed (wind turbulence and
gusts, GNSS noise) and, with ``faults="random"``, one fault from :data:`RANDOM_FAULTS` on a
random vehicle at a random time of the mission clock (from :data:`FAULT_WINDOW_S` s after the
start to as long before the end).  After a run its figures are taken from the simulators' truth
CSVs (:mod:`gcs.records.ground_truth`) and its summary.json.

A run **fails** when, on ground truth, two vehicles came closer than 2 r_Q (their frames touch),
a vehicle's centre came closer than r_Q to an obstacle's surface (it struck it), a vehicle
crashed, or a vehicle the GCS brought down was still armed when the run ended (one left to its
pilot or failsafe is not judged so).  An abort is not a failure: it is the safety rules doing their job, and the report
counts aborts by rule.  A run that could not be flown (the runner ended without a result, or
ran past its time limit) is an **error**.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import shlex
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Awaitable, Callable

import numpy as np

from ..sim.simulator import Conditions

from ..records.ground_truth import centroid_at, read_truth, truth_figures
from ..plan.mission_plan import MissionPlan

# the faults ``--faults random`` draws from, one per run ({v}: vehicle, {t}: mission clock s,
# {d}: a compass direction); "none" flies the run without a fault
RANDOM_FAULTS: dict[str, str | None] = {
    "none": None,
    "link-drop": "link-drop:{v}@{t}+8",
    "packet-loss": "packet-loss:{v}@{t}+20,pct=30",
    "latency": "latency:{v}@{t}+15,ms=400",
    "gps-loss": "gps-loss:{v}@{t}+5",
    "gust": "gust:{v}@{t}+4,mps=6,dir={d}",
    "low-battery": "low-battery:{v}@{t},pct=15",
    "mode-change": "mode-change:{v}@{t}",
}
FAULT_WINDOW_S = 5.0
RUN_SLACK_S = 240.0  # s a run may take beyond the plan's duration (boot, preflight, climb, return, landing)


def usable_cores() -> int:
    """The cores this process may use (a run on simulated time keeps one busy)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def max_parallel() -> int:
    """How many runs this machine flies at once in real time: 1.5 per usable core (measured: two
    cores hold three runs at 20 Hz, each a GCS and three simulated vehicles)."""
    return max(1, int(1.5 * usable_cores()))


def draw_fault(rng: np.random.Generator, n_uavs: int, t_end: float) -> str | None:
    """One fault spec from :data:`RANDOM_FAULTS` (None for "none")."""
    kind = str(rng.choice(list(RANDOM_FAULTS)))
    tmpl = RANDOM_FAULTS[kind]
    if tmpl is None:
        return None
    t = rng.uniform(FAULT_WINDOW_S, max(FAULT_WINDOW_S + 1.0, t_end - FAULT_WINDOW_S))
    return tmpl.format(v=int(rng.integers(1, n_uavs + 1)), t=f"{t:.1f}", d=f"{rng.uniform(0, 360):.0f}")


@dataclass
class RunSpec:
    index: int             # 1-based
    seed: int              # --sim-seed of the run
    fault: str | None      # --inject spec
    folder: Path
    sim_params: tuple[str, ...] = ()  # --sim-param NAME=VALUE of the simulated vehicles

    def run_args(self, bundle: Path, conditions: Conditions, rtk_base: bool) -> list[str]:
        """The arguments of ``formation-gcs`` that fly this run (without its log folders)."""
        args = ["run", "--plan", str(bundle), "--sim", "--sim-seed", str(self.seed), *conditions.cli_args()]
        for item in self.sim_params:
            args += ["--sim-param", item]
        if rtk_base:
            args.append("--rtk-base")
        return args + _inject_args(self.fault)

    def replay(self, bundle: Path, conditions: Conditions, rtk_base: bool) -> str:
        """The command that flies this run again, alone, headless and in real time."""
        return shlex.join(["formation-gcs", *self.run_args(bundle, conditions, rtk_base),
                           "--log", str(self.folder / "replay" / "log"),
                           "--truth-dir", str(self.folder / "replay" / "truth")])

    def replay_tui(self, bundle: Path, conditions: Conditions, rtk_base: bool) -> str:
        """The command that flies this run again in the field UI: the same plan, seed, conditions
        and faults (the operator connects, runs preflight and flies it from the keys)."""
        return shlex.join(["formation-gcs", "tui", *self.run_args(bundle, conditions, rtk_base)[1:],
                           "--log", str(self.folder / "replay-tui" / "log")])


def plan_runs(runs: int, seed: int, faults: list[str] | str | None, mp: MissionPlan, out: Path,
              sim_params: list[str] | None = None) -> list[RunSpec]:
    """The runs: seeds ``seed``..``seed + runs - 1``; ``faults`` "random", a list of specs every
    run gets (as one comma-free spec each), or None."""
    specs = []
    t_end = float(mp.trajectories.path_end_s)
    for i in range(1, runs + 1):
        s = seed + i - 1
        if faults == "random":
            fault = draw_fault(np.random.default_rng([seed, i]), mp.trajectories.n_uavs, t_end)
        elif faults:
            fault = ";".join(faults)
        else:
            fault = None
        specs.append(RunSpec(i, s, fault, out / "runs" / f"run-{i:03d}", tuple(sim_params or ())))
    return specs


def _inject_args(fault: str | None) -> list[str]:
    """One ``--inject`` a spec of ``fault`` (specs joined by ';')."""
    out = []
    for f in (fault or "").split(";"):
        if f:
            out += ["--inject", f]
    return out


async def fly_run(spec: RunSpec, bundle: Path, conditions: Conditions, *, rtk_base: bool, timeout_s: float,
                  on_line: Callable[[RunSpec, dict], None] | None = None) -> dict:
    """Fly one run in its own ``formation-gcs run`` process; returns its result line (or an error)."""
    spec.folder.mkdir(parents=True, exist_ok=True)
    args = spec.run_args(bundle, conditions, rtk_base)
    cmd = [sys.executable, "-m", "gcs.cli", *args, "--json", "--log", str(spec.folder / "log"),
           "--truth-dir", str(spec.folder / "truth")]
    stderr = open(spec.folder / "runner-stderr.txt", "wb")
    try:
        proc = await asyncio.create_subprocess_exec(*cmd, stdout=asyncio.subprocess.PIPE, stderr=stderr,
                                                    start_new_session=True, cwd=str(Path(__file__).resolve().parents[1]))
        result: dict = {}

        async def read() -> None:
            assert proc.stdout is not None
            async for raw in proc.stdout:
                try:
                    rec = json.loads(raw)
                except json.JSONDecodeError:
                    continue
                if rec.get("kind") == "result":
                    result.update(rec)
                if on_line is not None:
                    on_line(spec, rec)

        try:
            await asyncio.wait_for(read(), timeout_s)
            code = await asyncio.wait_for(proc.wait(), 30.0)
        except asyncio.TimeoutError:
            await _stop(proc)
            return {"error": f"run {spec.index} did not finish within {timeout_s:.0f} s (stopped)"}
        except asyncio.CancelledError:
            await _stop(proc)
            raise
    finally:
        stderr.close()
    if not result:
        tail = (spec.folder / "runner-stderr.txt").read_text(errors="replace").strip().splitlines()[-3:]
        return {"error": f"run {spec.index}: the runner ended with exit {code} and no result: " + " | ".join(tail)}
    return result


async def _stop(proc) -> None:
    """SIGTERM (abort and land), then SIGKILL of the whole run's process group after 60 s."""
    if proc.returncode is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        await asyncio.wait_for(proc.wait(), 60.0)
    except (ProcessLookupError, asyncio.TimeoutError):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        await proc.wait()


def judge_run(spec: RunSpec, result: dict, mp: MissionPlan, bundle: Path, conditions: Conditions,
              rtk_base: bool) -> dict:
    """The run's record: outcome and abort from its summary, figures from ground truth, failures."""
    m = mp.mission
    r_q = m.constraints.r_q
    rec: dict = {"run": spec.index, "seed": spec.seed, "conditions": conditions.to_dict(), "fault": spec.fault,
                 "replay": spec.replay(bundle, conditions, rtk_base),
                 "replay_tui": spec.replay_tui(bundle, conditions, rtk_base), "folder": str(spec.folder)}
    if "error" in result:
        rec.update(outcome="error", error=result["error"], failures=[])
        return rec
    s = result.get("summary", {})
    rec.update(outcome=result.get("outcome"), exit_code=result.get("exit_code"), plan_digest=s.get("plan_digest"),
               abort_rule=s.get("abort_rule"), abort_reason=s.get("abort_reason"))
    first = _first_events(spec.folder / "log" / "events.jsonl")
    abort_ev, start_ev = first.get("abort"), first.get("mission_start")
    end_ev = abort_ev or first.get("complete")
    window = (start_ev["t"], end_ev["t"] if end_ev else float("inf")) if start_ev else (float("inf"), float("inf"))
    truths = []
    for v in sorted((spec.folder / "truth").glob("truth-*.csv")):
        sysid = int(v.stem.split("-")[1])
        truths.append(read_truth(v, sysid, m))
    tel = {tr.sysid: spec.folder / "log" / f"telemetry-{tr.sysid}.csv" for tr in truths}
    fig = truth_figures(truths, m, tel, window) if len(truths) >= 2 else None
    rec["truth"] = fig.to_dict() if fig else None
    rec["abort_clock_s"] = abort_ev.get("clock") if abort_ev else None  # mission clock s
    rec["abort_at_enu"] = list(centroid_at(truths, abort_ev["t"])) if abort_ev and truths else None
    rec["gcs"] = {"min_separation_m": s.get("min_separation_m"), "max_tracking_error_m": s.get("max_tracking_error_m"),
                  "setpoint_rate_hz": s.get("setpoint_rate_hz"), "setpoint_jitter_p99_ms": s.get("setpoint_jitter_p99_ms")}
    rec["t_deviation_s"] = {f"{tr['shape']} {tr['gap']} {k}": round(tr["actual"][k] - tr["planned"][k], 3)
                            for tr in s.get("transitions", []) for k in tr.get("planned", {}) if k in tr.get("actual", {})}
    failures = []
    if fig is None:
        failures.append("no ground truth to judge the run by")
    else:
        if fig.min_separation_m is not None and fig.min_separation_m < 2 * r_q:
            failures.append(f"true separation {fig.min_separation_m:.2f} m (UAVs {fig.min_separation_pair}) below "
                            f"2 r_Q = {2 * r_q:.2f} m")
        if fig.min_clearance_m is not None and fig.min_clearance_m < r_q:
            failures.append(f"UAV {fig.min_clearance_uav} struck obstacle {fig.min_clearance_obstacle!r}: its centre "
                            f"came {fig.min_clearance_m:.2f} m from the surface (r_Q {r_q:.2f} m)")
    for sysid, td in (s.get("crashed") or {}).items():
        failures.append(f"vehicle {sysid} crashed ({td.get('why')})")
    with_pilot = s.get("left_armed_with_pilot") or {}
    for tr in truths:  # judged on truth: a vehicle the GCS brought down must end disarmed
        if tr.armed_at_end and str(tr.sysid) not in with_pilot:
            failures.append(f"vehicle {tr.sysid} still armed at the end of the run"
                            + (f" ({s['left_armed'][str(tr.sysid)]})" if str(tr.sysid) in (s.get("left_armed") or {})
                               else ""))
    rec["failures"] = failures
    return rec


def _first_events(path: Path) -> dict[str, dict]:
    """The first event of each kind in an events.jsonl (unreadable lines skipped)."""
    first: dict[str, dict] = {}
    try:
        with open(path) as fh:
            for line in fh:
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                first.setdefault(rec.get("kind"), rec)
    except OSError:
        pass
    return first


def _percentiles(values: list[float]) -> dict | None:
    v = np.array([x for x in values if x is not None and math.isfinite(x)])
    if not v.size:
        return None
    return {"min": float(v.min()), "p5": float(np.percentile(v, 5)), "p50": float(np.percentile(v, 50)),
            "p95": float(np.percentile(v, 95)), "max": float(v.max())}


CONFIDENCE = 0.95  # of the failure rate's upper bound
WORST_RUNS = 3     # runs listed as the worst by true separation and by true clearance


def failure_bound(failures: int, runs: int, confidence: float = CONFIDENCE) -> float | None:
    """The one-sided Clopper-Pearson upper bound on the failure rate: the rate p at which
    ``failures`` or fewer of ``runs`` would come with probability 1 - ``confidence`` (the beta
    distribution's quantile; with no failure 1 - (1 - confidence)^(1/runs), about 3/runs: "the
    rule of three").  None without runs."""
    if runs <= 0:
        return None
    if not 0 <= failures <= runs:
        raise ValueError(f"failures must be within 0..runs ({runs}), not {failures}")
    if failures == runs:
        return 1.0
    from scipy.stats import beta

    return float(beta.ppf(confidence, failures + 1, runs - failures))


def worst_runs(records: list[dict], key: str, n: int = WORST_RUNS) -> list[dict]:
    """The ``n`` runs with the smallest true ``key`` (``min_separation_m`` or ``min_clearance_m``),
    worst first, each with its figure and the commands that replay it (headless, in the UI)."""
    have = [r for r in records if (r.get("truth") or {}).get(key) is not None]
    have.sort(key=lambda r: (r["truth"][key], r["run"]))
    return [{"run": r["run"], key: r["truth"][key], "outcome": r.get("outcome"), "abort_rule": r.get("abort_rule"),
             "replay": r["replay"], "replay_tui": r.get("replay_tui")} for r in have[:n]]


def totals(records: list[dict], mp: MissionPlan) -> dict:
    """Completion and abort rates with reasons, failures, and percentiles over the runs."""
    n = len(records)
    outcomes: dict[str, int] = {}
    for r in records:
        outcomes[str(r.get("outcome"))] = outcomes.get(str(r.get("outcome")), 0) + 1
    reasons: dict[str, int] = {}
    for r in records:
        if r.get("outcome") == "aborted":
            reasons[str(r.get("abort_rule"))] = reasons.get(str(r.get("abort_rule")), 0) + 1
    truth = [r.get("truth") or {} for r in records]
    dev = [abs(v) for r in records for v in (r.get("t_deviation_s") or {}).values()]
    slow = [r["run"] for r in records if (r.get("gcs") or {}).get("setpoint_rate_hz") is not None
            and r["gcs"]["setpoint_rate_hz"] < 18.0]
    m = mp.mission
    return {
        "runs": n,
        "completed": outcomes.get("completed", 0),
        "aborted": outcomes.get("aborted", 0),
        "refused": outcomes.get("refused", 0),
        "crashed": outcomes.get("crashed", 0),
        "errors": outcomes.get("error", 0),
        "failures": (failed := sum(1 for r in records if r.get("failures") or r.get("error"))),
        "failure_rate": failed / n if n else None,
        "failure_rate_upper_95": failure_bound(failed, n),
        "completion_rate": outcomes.get("completed", 0) / n if n else 0.0,
        "abort_rate": outcomes.get("aborted", 0) / n if n else 0.0,
        "abort_rules": reasons,
        "true_min_separation_m": _percentiles([t.get("min_separation_m") for t in truth]),
        "true_min_clearance_m": _percentiles([t.get("min_clearance_m") for t in truth]),
        "true_max_tracking_error_m": _percentiles([t.get("max_tracking_error_m") for t in truth]),
        "max_abs_t_deviation_s": max(dev) if dev else None,
        "limits": {"two_r_q_m": 2 * m.constraints.r_q,
                   "abort_separation_m": 2 * m.constraints.r_q + m.execution.separation_abort_margin,
                   "planned_min_separation_m": mp.check.min_separation_m,
                   "strike_clearance_m": m.constraints.r_q},
        "not_real_time_runs": slow,
        "worst_by_separation": worst_runs(records, "min_separation_m"),
        "worst_by_clearance": worst_runs(records, "min_clearance_m"),
    }


@dataclass
class Tally:
    """Runs done/running and their outcomes so far, for the progress display."""

    total: int
    done: int = 0
    running: int = 0
    outcomes: dict = field(default_factory=dict)
    failed: int = 0

    def text(self) -> str:
        oc = ", ".join(f"{k} {v}" for k, v in sorted(self.outcomes.items())) or "none yet"
        return f"done {self.done}/{self.total}, running {self.running}; {oc}; FAILED {self.failed}"


async def fly_all(specs: list[RunSpec], parallel: int, fly: Callable[[RunSpec], Awaitable[dict]], *,
                  on_start: Callable[[RunSpec, Tally], None] | None = None,
                  on_done: Callable[[RunSpec, dict, Tally], None] | None = None) -> list[dict]:
    """Every run's record by ``await fly(spec)``, ``parallel`` at a time, with the running tally
    for the progress display; the records in run order.  The real-time and the fast engines
    differ only in ``fly``."""
    sem = asyncio.Semaphore(parallel)
    tally = Tally(len(specs))
    records: dict[int, dict] = {}

    async def one(spec: RunSpec) -> None:
        async with sem:
            tally.running += 1
            if on_start:
                on_start(spec, tally)
            try:
                rec = await fly(spec)
            finally:
                tally.running -= 1
            tally.done += 1
            tally.outcomes[rec["outcome"]] = tally.outcomes.get(rec["outcome"], 0) + 1
            tally.failed += bool(rec.get("failures") or rec.get("error"))
            records[spec.index] = rec
            if on_done:
                on_done(spec, rec, tally)

    tasks = [asyncio.create_task(one(s), name=f"run-{s.index}") for s in specs]
    try:
        await asyncio.gather(*tasks)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    return [records[s.index] for s in specs if s.index in records]


async def rehearse(mp: MissionPlan, bundle: Path, specs: list[RunSpec], conditions: Conditions, *, parallel: int,
                   rtk_base: bool = False, on_start: Callable[[RunSpec, Tally], None] | None = None,
                   on_done: Callable[[RunSpec, dict, Tally], None] | None = None,
                   on_line: Callable[[RunSpec, dict], None] | None = None) -> list[dict]:
    """Fly every run in real time, ``parallel`` at a time; returns their records in run order."""
    timeout = float(mp.trajectories.duration_s) + RUN_SLACK_S

    async def fly(spec: RunSpec) -> dict:
        result = await fly_run(spec, bundle, conditions, rtk_base=rtk_base, timeout_s=timeout, on_line=on_line)
        return await asyncio.to_thread(judge_run, spec, result, mp, bundle, conditions, rtk_base)

    return await fly_all(specs, parallel, fly, on_start=on_start, on_done=on_done)


def write_report(out: Path, mp: MissionPlan, bundle: Path, records: list[dict], conditions: Conditions, *,
                 faults, seed: int, parallel: int, wall_s: float, engine: str = "real time") -> dict:
    """rehearsal.json: failures first, then the totals and every run."""
    tot = totals(records, mp)
    report = {
        "mission": mp.mission.name,
        "plan_digest": mp.provenance.digest if mp.provenance else None,
        "plan_bundle": str(bundle),
        "failures": [{"run": r["run"], "why": r["failures"] or [r.get("error")], "replay": r["replay"]}
                     for r in records if r.get("failures") or r.get("error")],
        "totals": tot,
        "conditions": conditions.to_dict(),
        "faults": faults if faults == "random" or faults is None else list(faults),
        "random_fault_menu": RANDOM_FAULTS if faults == "random" else None,
        "seed": seed,
        "parallel": parallel,
        "engine": engine,  # real time, simulated time on this machine, or the cluster's address
        "wall_time_s": round(wall_s, 1),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "runs": records,
    }
    from ..records.mission_log import jsonable

    (out / "rehearsal.json").write_text(json.dumps(jsonable(report), indent=2) + "\n")
    return report
