"""The slowdown factor that scales the suite's few wall-time bounds is capped (tests/load.py)."""

from __future__ import annotations

import itertools

import pytest

from . import load


def test_a_machine_beyond_the_cap_fails_as_too_loaded_to_judge(monkeypatch):
    # a reference a hundredth of the fastest of three runs today: the machine looks 100x slower
    # than at the start, far beyond the cap however the load comes and goes (a tenth of a single
    # run missed the cap on a loaded CI on 2026-12-24: that one run had caught a load spike)
    monkeypatch.setenv(load.REF_ENV, repr(min(load._work_s() for _ in range(3)) / 100.0))
    with pytest.raises(pytest.fail.Exception, match="machine too loaded to judge: .*x slower"):
        load.slowdown()


def test_the_workload_spends_its_time_sleeping_and_adding():
    # at least its _TICKS sleeps of 1 ms: a workload that skipped its waits would time nothing
    assert load._work_s() >= load._TICKS * 0.001


def test_the_factor_is_the_median_workload_now_over_the_reference(monkeypatch):
    # the arithmetic on given timings: two real timings taken moments apart on a loaded CI
    # differed by 4.6x (2026-12-24), so the formula is checked on timings the test chooses
    timings = itertools.cycle([0.9, 0.3, 0.6])  # median 0.6 s
    monkeypatch.setattr(load, "_work_s", lambda: next(timings))
    monkeypatch.setenv(load.REF_ENV, repr(0.2))
    assert load.measured_slowdown() == pytest.approx(3.0)  # the median, not the first or the worst
    assert load.slowdown() == pytest.approx(3.0)           # within the cap: returned as measured
    monkeypatch.setenv(load.REF_ENV, repr(0.09))
    with pytest.raises(pytest.fail.Exception, match="6.7x slower"):
        load.slowdown()                                    # beyond it: too loaded to judge
    monkeypatch.setenv(load.REF_ENV, repr(60.0))
    assert load.slowdown() == 1.0  # never below 1: a faster machine does not tighten a bound


def test_the_factor_while_a_wait_runs_is_measured_in_that_window(monkeypatch):
    # a burst times 0.04 s (as a spike would make it) while the wait lasts, 0.02 s after it:
    # the factor is the window's 4x against the 0.01 s reference, not the 2x after it
    import time as _time
    monkeypatch.setenv(load.BURST_REF_ENV, repr(0.01))
    during = {"on": True}

    def burst() -> float:
        _time.sleep(0.01)
        return 0.04 if during["on"] else 0.02

    monkeypatch.setattr(load, "_burst_s", burst)

    def wait() -> str:
        _time.sleep(0.3)
        during["on"] = False
        return "done"

    out, x = load.slowdown_while(wait)
    assert out == "done" and x == pytest.approx(4.0)
    # within its own cap (12x) a window slower than the workload's cap (6x) is measured as it is
    during["on"] = True
    monkeypatch.setenv(load.BURST_REF_ENV, repr(0.0057))
    out, x = load.slowdown_while(wait)
    assert x == pytest.approx(0.04 / 0.0057)
    # beyond it: too loaded to judge
    during["on"] = True
    monkeypatch.setenv(load.BURST_REF_ENV, repr(0.0025))
    with pytest.raises(pytest.fail.Exception, match="16.0x slower .* beyond 12x"):
        load.slowdown_while(wait)
    # a wait too short for one burst: 1 (nothing measured, nothing scaled)
    out, x = load.slowdown_while(lambda: "quick")
    assert out == "quick" and x == 1.0
