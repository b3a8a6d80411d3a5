"""Shared fixtures: the shipped missions, planned once per test session (for all its workers)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planning.mission_files import load_mission

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"
SHIPPED = ["bridge-alignment", "bridge-rotation", "bridge-shrink", "bridge-two-gaps", "bridge-three-gaps", "bridge-deck"]


def pytest_collection_modifyitems(config, items):
    """The long flights (marked ``slow``) first, then the rest, so that the workers share out
    the short tests at the end and finish together, instead of one starting a two-minute flight
    when the others are done.  Every worker sorts alike, as pytest-xdist requires.

    Under xdist's work stealing each worker is first given one contiguous block of the
    collection (and an idle worker later takes the back half of the longest queue), so the
    flights are dealt out round the blocks: block k starts with every n-th flight from the k-th,
    then short tests fill it to its size.  Sorted as one list, the first block held all the
    flights: one worker flew them while the others stole its short tests, and the last
    flights ran alone at the end (a 2.5-minute tail, measured 2026-12-22)."""
    slow = [i for i in items if i.get_closest_marker("slow")]
    fast = [i for i in items if not i.get_closest_marker("slow")]
    workers = getattr(config, "workerinput", {}).get("workercount", 1)
    if workers <= 1:
        items[:] = slow + fast
        return
    ordered, rest = [], iter(fast)
    left = len(items)
    for k in range(workers):
        size = left // (workers - k)  # the block xdist's WorkStealingScheduling sends worker k
        left -= size
        block = slow[k::workers]
        block += [t for t in (next(rest, None) for _ in range(size - len(block))) if t is not None]
        ordered += block
    items[:] = ordered + list(rest)


def pytest_configure(config):
    """Compile the cost kernel (planning.cost_kernel) and the cylinder distances
    (planning.site_kernel) once, in the process that starts the run, before the workers and the
    CLI processes they start plan: on a fresh clone each would otherwise compile them at the
    same time (6-8 s each, more under load) in whatever test plans first.  Afterwards numba's
    cache (planning/__pycache__) serves every process.  First of all it times the idle machine
    for :func:`tests.load.slowdown`."""
    if hasattr(config, "workerinput"):
        return  # an xdist worker: the controller did it
    from planning.planner import build_problem

    from .load import record_reference

    record_reference()  # before anything loads the machine: the workers inherit it (tests/load.py)

    m = load_mission(MISSIONS / "bridge-alignment.yaml")
    build_problem(m).swarm_cost()
    m.site().surface_distance(np.zeros((1, 3)))  # and the cylinder distances (planning.site_kernel)


@pytest.fixture(scope="session")
def mission_path():
    return lambda name: MISSIONS / f"{name}.yaml"


def _session_folder(tmp_path_factory, request, name: str) -> Path:
    """A folder of this test session's that every xdist worker shares (the basetemp's parent is
    the session's own folder under a worker, the basetemp itself without xdist)."""
    base = tmp_path_factory.getbasetemp()
    in_worker = hasattr(request.config, "workerinput")
    folder = (base.parent if in_worker else base) / name
    folder.mkdir(exist_ok=True)
    return folder


def _made_once(folder: Path, key: str, make):
    """``make()`` for ``key`` once in the session: the first caller runs it under a lock on the
    key's file; the others wait for it, then find what it left."""
    import fcntl

    with open(folder / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = folder / f"{key}.done"
        if not done.exists():
            make()
            done.touch()


@pytest.fixture(scope="session")
def planned(tmp_path_factory, request):
    """name -> MissionPlan for the shipped missions, planned once for the whole session: the
    first worker to need one plans it and leaves it pickled in the session's folder that every
    worker shares; the others load it.  Planning is deterministic, so this is the plan each
    would have made (the planner's own tests plan afresh)."""
    import pickle

    from gcs.plan.mission_plan import plan_mission

    folder = _session_folder(tmp_path_factory, request, "shipped-plans")
    cache = {}

    def get(name):
        if name not in cache:
            path = folder / f"{name}.pickle"
            _made_once(folder, name, lambda: path.write_bytes(pickle.dumps(
                plan_mission(load_mission(MISSIONS / f"{name}.yaml")))))
            cache[name] = pickle.loads(path.read_bytes())
        return cache[name]

    return get


@pytest.fixture(scope="session")
def bundle(tmp_path_factory, request):
    """name -> the plan bundle (``formation-gcs plan --out``, no plots) of a shipped mission,
    made once for the whole session: for the CLI tests whose subject is the flight, not the
    planning, so each does not plan the mission again (``run --plan B`` flies exactly that)."""
    import subprocess
    import sys

    folder = _session_folder(tmp_path_factory, request, "shipped-bundles")

    def get(name):
        out = folder / name

        def make():
            p = subprocess.run([sys.executable, "-m", "gcs.cli", "plan", str(MISSIONS / f"{name}.yaml"), "--out",
                                str(out), "--no-plots"], cwd=ROOT, capture_output=True, text=True, timeout=300)
            assert p.returncode == 0, p.stdout + p.stderr

        _made_once(folder, name, make)
        return out

    return get
