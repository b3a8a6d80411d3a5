"""The flight code's clock: every time the flight code reads goes through :func:`now` and
:func:`epoch`, so that the same executor, safety monitor, preflight, abort and return run on a
clock the caller gives them.

The clock is the running asyncio loop's.  On the standard loop, :func:`now` is
``time.monotonic()`` (``BaseEventLoop.time``) and :func:`epoch` is ``time.time()``, exactly as
before; on a loop whose time is simulated (issue 30: a flight as fast as the CPU allows) both are
its simulated time, and its sleeps and timeouts end on that time too.  A simulated loop says
so with an ``epoch_offset`` attribute: the Unix time (s) at its ``time()`` 0.

Outside a running loop (a thread of MAVSDK's, a synchronous caller) both are the machine's.

Units: seconds; :func:`now` is monotonic (differences only), :func:`epoch` is Unix time (UTC).
"""

from __future__ import annotations

import asyncio
import time

from ..tasks import loop_epoch


def _loop() -> asyncio.AbstractEventLoop | None:
    try:
        return asyncio.get_running_loop()
    except RuntimeError:
        return None


def now() -> float:
    """Monotonic seconds on the running loop's clock (``time.monotonic()`` on a standard loop)."""
    loop = _loop()
    return time.monotonic() if loop is None else loop.time()


def epoch() -> float:
    """Unix time (s) on the running loop's clock (``time.time()`` but on a simulated loop)."""
    return loop_epoch()


def simulated_loop(epoch_at_zero: float) -> asyncio.AbstractEventLoop:
    """A new asyncio loop whose time is simulated: it starts at 0 and, whenever nothing is ready
    to run, jumps to its next timer (``looptime``, the maintained library for it), so sleeps and
    timeouts end at once in wall time and exactly on time in loop time.  :func:`epoch` on it is
    ``epoch_at_zero`` (Unix s) plus its time.  Real I/O on it still works but does not hold
    its time back: what runs on it must be in the process (the simulated fleet stepped on it)."""
    import looptime

    # no no-op cycles before a jump: looptime's default (42 loop passes each time the clock
    # jumps, for chains of awaits it fears would miss their turn) was 40 % of a fast flight's
    # CPU (412 000 passes for 48 000 callbacks: benchmarks/fast_flight.py, 18x -> 23x real
    # time); a jump comes only when nothing at all is ready, as a real loop's sleep does
    loop = looptime.new_event_loop(start=0.0, noop_cycles=0)
    loop.epoch_offset = float(epoch_at_zero)
    return loop
