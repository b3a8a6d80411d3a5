"""The mission clock (gcs/flight/mission_clock.py) stepped by hand: no asyncio, no vehicles.  Wall times
are monotonic seconds chosen by the test, plan times seconds of the plan."""

from __future__ import annotations

import pytest

from gcs.flight.mission_clock import FACTOR_RATE, MissionClock

PERIOD = 0.05  # 20 Hz


def _clock(start=-5.0, end=60.0, gates=(0.0, 20.0, 26.3), lag_timeout=8.0, guid_timeout=0.5):
    c = MissionClock(start=start, end=end, gates=list(gates), tolerance=1.0, lag_timeout=lag_timeout,
                     guid_timeout=guid_timeout, period=PERIOD)
    c.begin(100.0)
    return c


def _run(c, t0, seconds, errors, held=False):
    """Tick at 20 Hz from wall t0 for ``seconds``; returns the last tick and the wall time."""
    n = round(seconds / PERIOD)
    step = None
    for k in range(1, n + 1):
        step = c.tick(t0 + k * PERIOD, errors, held)
    return step, t0 + n * PERIOD


def test_in_tolerance_the_clock_ramps_to_wall_rate_at_the_factor_rate():
    c = _clock(start=2.0, gates=())
    step, now = _run(c, 100.0, 1.0, {1: 0.2, 2: 0.5})
    assert c.factor == pytest.approx(FACTOR_RATE * 1.0)  # from 0 at FACTOR_RATE a second
    _, now = _run(c, now, 2.0, {1: 0.2})
    assert c.factor == 1.0
    before = c.clock
    _run(c, now, 1.0, {1: 0.2})
    assert c.clock - before == pytest.approx(1.0)  # at wall rate
    assert c.lag_s == pytest.approx(0.5 * (1 / FACTOR_RATE), abs=0.05)  # lost while ramping up only


def test_the_rate_falls_linearly_to_zero_at_twice_the_tolerance():
    c = _clock(start=2.0, gates=())
    _, now = _run(c, 100.0, 3.0, {1: 0.0})
    _, now = _run(c, now, 3.0, {1: 1.5})  # half way: factor 0.5
    assert c.factor == pytest.approx(0.5)
    _, now = _run(c, now, 3.0, {1: 2.5})  # beyond twice the tolerance: stands
    assert c.factor == 0.0
    before = c.clock
    _run(c, now, 1.0, {1: 2.5})
    assert c.clock == before


def test_held_stands_the_clock_without_counting_lag():
    c = _clock(start=2.0, gates=())
    _, now = _run(c, 100.0, 3.0, {1: 0.0})
    lag = c.lag_s
    _, now = _run(c, now, 5.0, {1: 0.0}, held=True)
    assert c.factor == 0.0 and c.lag_s == pytest.approx(lag)


def test_a_boundary_waits_for_the_whole_formation_and_says_how_long_and_for_whom():
    c = _clock(start=18.5, gates=(20.0, 26.3))
    _, now = _run(c, 100.0, 2.0, {1: 0.3, 2: 0.4})  # in tolerance: runs on toward t1 = 20
    ended = []
    for k in range(1, 61):  # three seconds with vehicle 2 out of tolerance (worst 1.8 m)
        step = c.tick(now + k * PERIOD, {1: 0.4 if k < 30 else 1.1, 2: 1.3 if k != 20 else 1.8})
        ended.append(step.ended)
    now += 60 * PERIOD
    assert c.clock == pytest.approx(20.0 - 1e-6) and c.factor == 0.0  # stood just before the boundary
    assert c.waiting is not None and c.waiting.worst == {1: 1.1, 2: 1.8}
    assert ended == [None] * 60
    # back in tolerance: it passes the boundary, and the wait ends once, with its wall seconds
    for k in range(1, 200):
        step = c.tick(now + k * PERIOD, {1: 0.2, 2: 0.2})
        if step.ended is not None:
            break
    w = step.ended
    assert w.gate == 20.0 and w.worst == {1: 1.1, 2: 1.8} and w.until - w.since > 2.5
    assert c.waits == [w] and c.waiting is None and c.clock >= 20.0


def test_the_lag_timeout_stands_the_clock_and_says_so():
    c = _clock(start=2.0, gates=(), lag_timeout=3.0)
    step, now = _run(c, 100.0, 2.5, {1: 5.0})  # stood from the start: 2.5 s lost
    assert not step.lagging
    step, now = _run(c, now, 1.0, {1: 5.0})
    assert step.lagging and step.new == step.old and c.lag_s > 3.0


def test_a_late_tick_runs_the_clock_on_as_far_as_guid_timeout_and_skips_the_rest():
    c = _clock(start=2.0, gates=(), guid_timeout=0.5)
    _, now = _run(c, 100.0, 4.0, {1: 0.0})
    before = c.clock
    step = c.tick(now + 2.0, {1: 0.0})  # the process was starved for 2 s
    assert step.dt == pytest.approx(0.5) and c.clock - before == pytest.approx(0.5)
    assert c.stalled_s == pytest.approx(1.5)


def test_the_clock_stops_at_the_end_and_remembers_where_it_was():
    c = _clock(start=58.0, end=60.0, gates=())
    _run(c, 100.0, 6.0, {1: 0.0})
    assert c.done and c.clock == 60.0
    assert c.clock_at(101.0)[0] < c.clock_at(104.0)[0] == 60.0
    assert c.clock_at(50.0) == (c.clock, c.factor)  # before the first tick kept: where it is now


def test_bad_arguments_are_refused_at_once():
    with pytest.raises(ValueError, match="tolerance 0 m"):
        MissionClock(start=0, end=1, gates=[], tolerance=0, lag_timeout=1, guid_timeout=0.5, period=0.05)
