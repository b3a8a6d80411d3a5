"""The slowdown factor that scales the suite's few wall-time bounds is capped (tests/load.py)."""

from __future__ import annotations

import pytest

from . import load


def test_a_machine_beyond_the_cap_fails_as_too_loaded_to_judge(monkeypatch):
    # a reference a hundredth of the fastest of three runs today: the machine looks 100x slower
    # than at the start, far beyond the cap however the load comes and goes (a tenth of a single
    # run missed the cap on a loaded CI on 2026-12-24: that one run had caught a load spike)
    monkeypatch.setenv(load.REF_ENV, repr(min(load._work_s() for _ in range(3)) / 100.0))
    with pytest.raises(pytest.fail.Exception, match="machine too loaded to judge: .*x slower"):
        load.slowdown()


def test_the_factor_is_the_workload_now_over_the_reference(monkeypatch):
    # the fastest of three runs now, as record_reference takes it: a single run as the reference
    # caught a load spike on a busy CI (twice the median timed next: the factor came out 1.0)
    now = min(load._work_s() for _ in range(3))
    monkeypatch.setenv(load.REF_ENV, repr(now / 2.0))
    assert 1.2 < load.measured_slowdown() < 6.0  # about 2: the same workload, timed again
    monkeypatch.setenv(load.REF_ENV, repr(now * 100.0))
    assert load.slowdown() == 1.0  # never below 1: a faster machine does not tighten a bound
