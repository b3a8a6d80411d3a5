"""Rehearsal runs on simulated time (issue 30): each run flown by :func:`gcs.runs.fast_flight.fly_fast`
in a worker process -- this machine's cores (a process pool) or the workers of a Dask cluster --
judged there on its ground truth exactly as a real-time run is (:func:`gcs.rehearsal.campaign.judge_run`),
and its record sent back.  A record's replay commands fly the run again in real time
(``formation-gcs run --plan ... --sim``, and the field UI's): the same plan, seed, conditions and
faults.

The plan goes to each worker once.  A pool process on this machine is handed the plan its parent
checked (or planned and wrote as the bundle) when it starts (:func:`local_executor`): the same
code on the same machine would only plan the bundle again to the same numbers.  A cluster's worker
gets the bundle's files, scattered once to every worker and written into a folder of the worker's
own, and loads and checks them once per worker process.  Either way the plan is kept
(:data:`_PLANS`, by digest).  A worker that dies loses only the
runs it was flying: the cluster runs them again elsewhere, and each run's record is counted
once, when its result comes back.

Units: seconds (``sim_s`` simulated, ``wall_s`` the worker's wall clock).
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Iterator

from ..plan.mission_plan import MissionPlan
from ..sim.simulator import Conditions, parse_fault
from .campaign import RunSpec, judge_run

log = logging.getLogger("gcs.rehearsal")

_PLANS: dict[str, MissionPlan] = {}  # digest -> the plan, loaded once per worker process


def bundle_files(bundle: Path) -> dict[str, bytes]:
    """Every file of a plan bundle folder (relative path -> bytes): what a cluster's workers get."""
    out = {}
    for p in sorted(Path(bundle).rglob("*")):
        if p.is_file():
            out[str(p.relative_to(bundle))] = p.read_bytes()
    return out


def _plan(bundle: str, digest: str, files: dict[str, bytes] | None) -> MissionPlan:
    """The plan of ``digest``: loaded once in this process, from ``bundle`` or (``files`` given: a
    cluster's worker) from the files written into a folder of this worker's own."""
    from ..plan.plan_bundle import load_bundle

    mp = _PLANS.get(digest)
    if mp is not None:
        return mp
    if files is None:
        mp = load_bundle(Path(bundle))
    else:  # checked from a copy that lasts only as long as the loading: the plan is in memory then
        with tempfile.TemporaryDirectory(prefix=f"formation-gcs-bundle-{digest[:16]}-") as tmp:
            for rel, data in files.items():
                dest = Path(tmp) / rel
                dest.parent.mkdir(parents=True, exist_ok=True)
                dest.write_bytes(data)
            mp = load_bundle(tmp)
        if mp.provenance is not None:  # name the bundle the campaign was submitted with
            mp.provenance = replace(mp.provenance, bundle=bundle,
                                    source=f"plan bundle {bundle} (a copy sent to this worker)")
    if mp.provenance is None or mp.provenance.digest != digest:
        raise RuntimeError(f"the bundle at {bundle} is not plan {digest[:12]}")
    _PLANS[digest] = mp
    return mp


@contextlib.contextmanager
def _logged_to(path: Path) -> Iterator[None]:
    """The run's log lines (warnings and worse) into ``path``, not the worker's terminal."""
    root = logging.getLogger()
    old, old_level = root.handlers[:], root.level
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root.handlers[:] = [handler]
    root.setLevel(logging.WARNING)
    try:
        yield
    finally:
        root.handlers[:] = old
        root.setLevel(old_level)
        handler.close()


def fly_one(spec: RunSpec, bundle: str, digest: str, conditions: Conditions,
            files: dict[str, bytes] | None = None) -> dict:
    """Fly one run on simulated time in this process and judge it: its record (as
    :func:`gcs.rehearsal.campaign.judge_run` makes it, with ``sim_s``, ``wall_s`` and the worker
    that flew it).  Never raises for a run that goes wrong: the record says so.  The process
    flying it (a pool process, or a cluster's worker) is made nice first, as ``run --fast`` is:
    real-time flights on the same machine go first."""
    from ..runs.fast_flight import fly_fast, yield_cpu_to_real_time

    yield_cpu_to_real_time()
    t0 = time.perf_counter()
    spec.folder.mkdir(parents=True, exist_ok=True)
    worker = f"{os.uname().nodename}:{os.getpid()}"
    with open(spec.folder / "attempts.txt", "a") as fh:  # a run a dead worker began shows two
        fh.write(f"{worker}\n")
    mp = _plan(bundle, digest, files)
    try:
        faults = [parse_fault(f) for f in (spec.fault or "").split(";") if f]
        with _logged_to(spec.folder / "runner-log.txt"):
            flight = fly_fast(mp, log_dir=spec.folder / "log", truth_dir=spec.folder / "truth", conditions=conditions,
                              seed=spec.seed, params=list(spec.sim_params), faults=faults)
        res = flight.result
        result = {"outcome": res.outcome, "exit_code": res.exit_code, "summary": res.summary}
        sim_s = flight.sim_s
    except Exception as exc:  # noqa: BLE001 - the run's record carries it, the campaign goes on
        result, sim_s = {"error": f"run {spec.index}: {type(exc).__name__}: {exc}"}, None
    rec = judge_run(spec, result, mp, Path(bundle), conditions, False)
    rec.update(sim_s=round(sim_s, 2) if sim_s is not None else None, wall_s=round(time.perf_counter() - t0, 2),
               worker=worker)
    return rec


RESHIP_TRIES = 3  # times a run is submitted again after the cluster lost the bundle's files


class ShippedBundle:
    """A bundle's files on a Dask cluster: scattered once to every worker, and again only if the
    cluster loses them.  Distributed's active memory manager (on by default) drops the replicas
    of data no task is waiting for down to one, so the one worker holding the files may be the
    one that dies; the runs waiting on them then fail with the files lost, not with an error of
    their own."""

    def __init__(self, client, files: dict[str, bytes]):
        self.client, self.files = client, files
        self.future = self._scatter()
        self.scatters = 1

    def _scatter(self):
        return self.client.scatter([self.files], broadcast=True)[0]

    def lost(self) -> bool:
        return self.future.status != "finished"

    def again(self, seen) -> None:
        """Scatter the files again, unless another run already did since it saw ``seen``."""
        if self.future is seen:
            self.future = self._scatter()
            self.scatters += 1


async def rehearse_fast(mp: MissionPlan, bundle: Path, specs: list[RunSpec], conditions: Conditions, executor, *,
                        parallel: int, files=None, on_start=None, on_done=None) -> list[dict]:
    """Fly every run on simulated time through ``executor`` (a ``concurrent.futures`` executor: a
    process pool, or a Dask client's), ``parallel`` at a time; the records in run order.
    ``files``: the bundle's files as the workers get them (a cluster: a :class:`ShippedBundle`,
    shipped again when the cluster loses them), else the workers read ``bundle``."""
    import asyncio

    from .campaign import fly_all

    digest = mp.provenance.digest if mp.provenance is not None else ""
    reship = asyncio.Lock()

    async def fly(spec: RunSpec) -> dict:
        for attempt in range(RESHIP_TRIES + 1):
            sent = files.future if isinstance(files, ShippedBundle) else files
            try:
                return await asyncio.wrap_future(executor.submit(fly_one, spec, str(bundle), digest, conditions, sent))
            except BaseException:
                task = asyncio.current_task()
                if (not isinstance(files, ShippedBundle) or not files.lost() or attempt == RESHIP_TRIES
                        or (task is not None and task.cancelling())):
                    raise
                log.warning("run %d: the cluster lost the bundle's files (the worker holding them died): "
                            "shipping them again", spec.index)
                async with reship:
                    await asyncio.to_thread(files.again, sent)
        raise AssertionError("unreachable")

    return await fly_all(specs, parallel, fly, on_start=on_start, on_done=on_done)


def _keep(mp: MissionPlan) -> None:
    """A pool process's start: keep the plan its parent handed it (:func:`local_executor`)."""
    _PLANS[mp.provenance.digest] = mp


def local_executor(workers: int, plan: MissionPlan | None = None, bundle: Path | None = None):
    """A pool of ``workers`` processes (spawned: the caller's threads and loop stay its own).
    ``plan``: the plan of the bundle folder ``bundle``, checked by the caller; each process starts
    with it, as :func:`_plan` would load it from the bundle (the bundle's own arrays, its
    provenance), instead of loading and planning the bundle again (1.5-3 s of CPU a process)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    start = {}
    if plan is not None and plan.provenance is not None and bundle is not None:
        where = str(bundle)
        kept = replace(plan, provenance=replace(plan.provenance, source=f"plan bundle {where}", bundle=where,
                                                replaced=None))
        start = {"initializer": _keep, "initargs": (kept,)}
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"), **start)
