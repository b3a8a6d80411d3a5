"""How much slower this machine runs now than when the test session began.

A few tests bound a wall time ("leaves at once", the setpoint stream's lateness).  On a shared CI
machine running three pytest workers and their flights on two cores, the same exit can take four
times as long as on an idle one: a fixed bound then fails on load, not on a defect.  Those tests
scale their bound by :func:`slowdown`: the time a fixed pure-Python workload takes now over the
time it took when the session started (measured once, by the process that starts the run, before
any worker or flight: :func:`record_reference`, from ``conftest.pytest_configure``).  A ratio
measured in one run, as the benchmarks compare theirs.
"""

from __future__ import annotations

import os
import statistics
import time

REF_ENV = "FORMATION_TESTS_CPU_REF_S"   # the reference workload time (s), inherited by the workers
_N = 2_000_000                           # additions: about 0.25 s on an idle core, many scheduler time
                                         # slices (with five busy processes on two cores: 3.4x)


def _work_s() -> float:
    """Seconds one run of the fixed workload takes now."""
    t0 = time.perf_counter()
    s = 0
    for i in range(_N):
        s += i
    return time.perf_counter() - t0


def record_reference() -> float:
    """Measure the workload on the (still idle) machine and export it for the workers: s."""
    ref = min(_work_s() for _ in range(3))
    os.environ[REF_ENV] = repr(ref)
    return ref


def slowdown(samples: int = 3) -> float:
    """This machine's slowdown now against the session's start (>= 1.0): the median of
    ``samples`` runs of the workload over the reference."""
    ref = float(os.environ[REF_ENV]) if REF_ENV in os.environ else record_reference()
    now = statistics.median(_work_s() for _ in range(samples))
    return max(1.0, now / ref)
