"""How much slower this machine runs now than when the test session began, and the most the
suite will scale a bound by.

A few tests bound a wall time ("leaves at once", the setpoint stream's lateness).  On a shared CI
machine running three pytest workers and their flights on two cores, the same exit can take
several times as long as on an idle one: a fixed bound then fails on load, not on a defect.
Those tests scale their bound by :func:`slowdown`: the time a fixed workload takes now over the
time it took when the session started (measured once, by the process that starts the run, before
any worker or flight: :func:`record_reference`, from ``conftest.pytest_configure``).  A ratio
measured in one run, as the benchmarks compare theirs.

The workload is shaped like the waits it scales: the bounded waits are an asyncio loop's short
sleeps and wake-ups (timeouts, MAVSDK callbacks) between short bursts of Python, so it is
:data:`_TICKS` rounds of a 1 ms sleep and a burst of additions; on a loaded machine both the
wake-up and the burst come late.

The factor is capped at :data:`MAX_SLOWDOWN`: beyond it a scaled bound would prove only "no
hang", so :func:`slowdown` fails the test as "machine too loaded to judge" rather than pass it.
"""

from __future__ import annotations

import contextlib
import os
import statistics
import threading
import time
from typing import Callable, TypeVar

import pytest

REF_ENV = "FORMATION_TESTS_CPU_REF_S"   # the reference workload time (s), inherited by the workers
BURST_REF_ENV = "FORMATION_TESTS_BURST_REF_S"  # the reference CPU burst time (s), likewise
MAX_SLOWDOWN = 6.0                       # a scaled bound beyond this proves nothing: the test fails
MAX_CPU_SLOWDOWN = 12.0                  # the same for the CPU burst's factor (:func:`slowdown_while`)
_TICKS = 100                             # rounds of sleep + burst: about 0.15 s on an idle machine
_BURST = 5_000                           # additions a round (about 0.3 ms on an idle core)
_CPU_BURST = 100_000                     # additions of one CPU burst (about 5 ms on an idle core)
T = TypeVar("T")


def _work_s() -> float:
    """Seconds one run of the fixed workload takes now."""
    t0 = time.perf_counter()
    for _ in range(_TICKS):
        time.sleep(0.001)
        s = 0
        for i in range(_BURST):
            s += i
    return time.perf_counter() - t0


def record_reference() -> float:
    """Measure the workload and the CPU burst on the (still idle) machine and export both for
    the workers: the workload's s."""
    ref = min(_work_s() for _ in range(3))
    os.environ[REF_ENV] = repr(ref)
    os.environ[BURST_REF_ENV] = repr(min(_burst_s() for _ in range(5)))
    return ref


def measured_slowdown(samples: int = 3) -> float:
    """This machine's slowdown now against the session's start (>= 1.0): the median of
    ``samples`` runs of the workload over the reference."""
    ref = float(os.environ[REF_ENV]) if REF_ENV in os.environ else record_reference()
    now = statistics.median(_work_s() for _ in range(samples))
    return max(1.0, now / ref)


def slowdown(samples: int = 3) -> float:
    """:func:`measured_slowdown`, for scaling a wall-time bound; fails the calling test when the
    machine is more than :data:`MAX_SLOWDOWN` times slower than at the session's start."""
    return _capped(measured_slowdown(samples))


def _burst_s() -> float:
    """Seconds one CPU burst (:data:`_CPU_BURST` additions, no sleep) takes now."""
    t0 = time.perf_counter()
    s = 0
    for i in range(_CPU_BURST):
        s += i
    return time.perf_counter() - t0


def slowdown_while(fn: Callable[[], T], every_s: float = 0.005) -> tuple[T, float]:
    """``fn()``'s result and how much slower a CPU burst runs *while it ran* than at the session's
    start: bursts (:func:`_burst_s`, ``every_s`` apart: a long window wants them sparse, not to
    load the machine it measures) run in a thread beside ``fn`` (which waits on a
    child process, so the two hardly compete for the interpreter); the factor is the median of
    the bursts that finished in that window (1 if none did).

    For the exits of ``tests/test_gcs_shutdown.py``: a process ending is interpreter teardown,
    CPU through and through, so on a loaded CI it slows as the CPU share does (an exit of 0.5 s
    idle took 3.5 s there), far more than :func:`slowdown`'s sleep-and-add workload says (1.5x);
    and load comes in spikes (two timings moments apart differed by 4.6x, 2026-12-24), which a
    factor measured after the wait misses.  On a loaded fresh-clone CI (five workers, load average
    4, 2026-12-24) the burst ran 3.6-7.4x slower than idle while the workload said 1.8-2.5x.
    Capped at :data:`MAX_CPU_SLOWDOWN`: beyond it the exits' scaled bound (2 x 1 s x 12 = 24 s,
    plus the close's waits) would near their 60 s hang timeout and prove little more than it, so
    the calling test fails as "machine too loaded to judge"."""
    if BURST_REF_ENV not in os.environ:
        record_reference()
    ref = float(os.environ[BURST_REF_ENV])
    samples: list[float] = []
    done = threading.Event()

    def sample() -> None:
        while not done.wait(every_s):
            t = _burst_s()
            if not done.is_set():
                samples.append(t)

    th = threading.Thread(target=sample, name="slowdown", daemon=True)
    th.start()
    try:
        out = fn()
    finally:
        done.set()
        th.join(timeout=5.0)
    return out, _capped(max(1.0, statistics.median(samples) / ref) if samples else 1.0, MAX_CPU_SLOWDOWN)


def _capped(x: float, cap: float = MAX_SLOWDOWN) -> float:
    """``x``, or the calling test failed as "too loaded to judge" beyond ``cap``."""
    if x > cap:
        pytest.fail(f"machine too loaded to judge: {x:.1f}x slower than at the session's start "
                    f"(a bound scaled beyond {cap:.0f}x proves nothing)", pytrace=False)
    return x


@contextlib.contextmanager
def cpu_slot():
    """A core for one flight on simulated time, across the suite's workers: at most one such
    flight a core at a time.

    A fast flight keeps a core busy for its few seconds.  It runs nice (``run --fast`` and
    ``rehearse --fast`` make themselves nice, :func:`niced` does it for the flights a worker flies
    in its own process), so the real-time flights beside it (vehicle processes at 50 Hz, a GCS at
    20 Hz, which the suite judges on their timing) still get the CPU first; more fast flights than
    cores would only wait for each other and hold their workers.  A slot is an exclusive ``flock``
    on one of a file a core of this test run's (every xdist worker of one run shares
    ``PYTEST_XDIST_TESTRUNUID``); a worker that finds every slot taken looks again every 50 ms.
    (One slot for the whole suite held a worker idle 30-40 s at a time behind the others'.)"""
    import fcntl
    import tempfile

    from gcs.rehearsal.campaign import usable_cores

    run = os.environ.get("PYTEST_XDIST_TESTRUNUID", f"solo-{os.getpid()}")
    paths = [os.path.join(tempfile.gettempdir(), f"formation-gcs-cpu-slot-{run}-{k}") for k in range(usable_cores())]
    while True:
        for path in paths:
            with open(path, "a") as fh:
                try:
                    fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    continue
                try:
                    yield
                finally:
                    fcntl.flock(fh, fcntl.LOCK_UN)
                return
        time.sleep(0.05)


def niced(fn: Callable[[], T]) -> T:
    """``fn()`` in a thread of its own made as nice as a fast flight's process
    (:data:`gcs.runs.fast_flight.FAST_NICE`): a flight on simulated time that a worker flies in its
    own process yields the CPU to the real-time flights beside it, as ``run --fast`` does.  On
    Linux a thread's niceness is its own (``setpriority`` on its thread id); where that is not so,
    or not allowed, the thread runs as it is."""
    from gcs.runs.fast_flight import FAST_NICE

    out: dict = {}

    def body() -> None:
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), FAST_NICE)
        except (AttributeError, OSError):
            pass
        try:
            out["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            out["error"] = exc

    th = threading.Thread(target=body, name="fast-flight")
    th.start()
    th.join()
    if "error" in out:
        raise out["error"]
    return out["value"]
