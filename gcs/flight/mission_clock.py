"""The mission clock: the plan time the formation is flown at, synchronous and free of I/O.

The executor's stream loop (:mod:`gcs.flight.executor`) calls :meth:`MissionClock.tick` once a tick with the
wall time (monotonic s) and each vehicle's tracking error (m), and sends the setpoints of the plan
time it returns; a test steps it with numbers of its own, no asyncio, no vehicles.

* **Rate factor** in [0, 1]: 1 while every UAV is within ``tolerance`` of its setpoint, falling
  linearly to 0 at twice the tolerance, and changing by at most :data:`FACTOR_RATE` a second so
  the formation slows and stops together.  Held (a pause, a positioning hold): the target is 0.
* **Gates**: within :data:`GATE_LOOKAHEAD_S` plan seconds before a transition boundary (t = 0,
  every t1 and t3) the clock does not pass it while anyone is beyond the tolerance; each such
  wait is kept (:class:`GateWait`: since when, and each waiting vehicle's worst error).
* **Lag**: the plan seconds lost against the wall (held time excluded); beyond ``lag_timeout``
  the tick says so and the clock stands (the executor aborts on the ``lag`` rule).
* **A late tick** (a starved process): the vehicles' GUIDED targets ran on with the last velocity
  for up to GUID_TIMEOUT and then stood, so the clock runs on as far and skips the rest
  (``stalled_s``).

Times: plan seconds (``clock``, gates) and monotonic wall seconds (``now``).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

FACTOR_RATE = 0.6  # rate factor change per second (3 m/s -> 0 in ~1.7 s: within max_accel)
GATE_LOOKAHEAD_S = 2.0  # plan s before a boundary within which the formation must be in tolerance
CLOCK_LOG_TICKS = 400  # ticks of (wall, clock, factor) kept for clock_at (20 s at 20 Hz)


@dataclass
class GateWait:
    """The clock stood at boundary ``gate`` (plan s) from ``since`` (monotonic s); ``worst``: each
    vehicle beyond the tolerance meanwhile, at its worst tracking error (m)."""

    gate: float
    since: float
    worst: dict[int, float] = field(default_factory=dict)
    until: float | None = None  # when the clock passed it (monotonic s)

    @property
    def waited_s(self) -> float:
        """Wall seconds it stood there (so far, while it still does: 0)."""
        return 0.0 if self.until is None else self.until - self.since

    def to_dict(self, labels: dict[int, str]) -> dict:
        """As the log's ``gate_wait`` event and the summary's ``gate_waits`` hold it: the boundary
        (plan s), the wait (wall s), and each vehicle it waited for (by ``labels[sysid]``) at its worst (m)."""
        return {"gate_s": round(self.gate, 3), "waited_s": round(self.waited_s, 2),
                "for": {labels[k]: round(e, 2) for k, e in sorted(self.worst.items())}}


@dataclass(frozen=True)
class Tick:
    """What one tick did: the plan time went from ``old`` to ``new`` (plan s) over ``dt`` wall
    seconds at rate ``factor``; ``ended``: a gate wait this tick closed; ``lagging``: the clock
    is more than ``lag_timeout`` behind the wall and stood still."""

    dt: float
    old: float
    new: float
    factor: float
    ended: GateWait | None
    lagging: bool


class MissionClock:
    """Plan time flown, its rate factor, gate waits and lag (see the module's text)."""

    def __init__(self, *, start: float, end: float, gates: list[float], tolerance: float, lag_timeout: float,
                 guid_timeout: float, period: float):
        if not (tolerance > 0 and period > 0 and end >= start):
            raise ValueError(f"mission clock: tolerance {tolerance} m and period {period} s must be > 0, "
                             f"and the end {end} s not before the start {start} s")
        self.clock = float(start)
        self.end = float(end)
        self.gates = sorted(gates)
        self.tolerance = float(tolerance)
        self.lag_timeout = float(lag_timeout)
        self.guid_timeout = float(guid_timeout)
        self.period = float(period)
        self.factor = 0.0
        self.lag_s = 0.0      # plan seconds lost against the wall, holds excluded
        self.stalled_s = 0.0  # wall seconds a late tick skipped (beyond GUID_TIMEOUT the targets stood)
        self.waiting: GateWait | None = None
        self.waits: list[GateWait] = []  # the closed ones, in order
        self._last: float | None = None
        self._log: collections.deque = collections.deque(maxlen=CLOCK_LOG_TICKS)  # (now, clock, factor)

    def begin(self, now: float) -> None:
        """The stream starts at monotonic ``now``: the first tick's dt counts from here."""
        self._last = now

    @property
    def done(self) -> bool:
        return self.clock >= self.end

    def gate_ahead(self) -> float | None:
        """The next boundary within :data:`GATE_LOOKAHEAD_S` plan seconds ahead, if any."""
        return next((g for g in self.gates if self.clock < g <= self.clock + GATE_LOOKAHEAD_S), None)

    def tick(self, now: float, errors: dict[int, float], held: bool = False) -> Tick:
        """Advance to wall time ``now`` with these tracking errors (m, by vehicle)."""
        last = now if self._last is None else self._last
        dt = min(now - last, max(2 * self.period, self.guid_timeout))
        self.stalled_s += now - last - dt
        self._last = now
        tol = self.tolerance
        err = max(errors.values(), default=0.0)
        target = 0.0 if held else min(max(1.0 - (err - tol) / tol, 0.0), 1.0)
        gate = self.gate_ahead()
        if gate is not None and err > tol:
            target = 0.0
        step = FACTOR_RATE * dt
        self.factor += min(max(target - self.factor, -step), step)
        new = min(self.clock + self.factor * dt, self.end)
        ended = None
        if gate is not None and err > tol and new >= gate:
            new = gate - 1e-6
            self.factor = 0.0
            ended = self._wait_at(gate, now, errors)
        elif self.waiting is not None and new >= self.waiting.gate:
            ended = self._pass(now)
        elif self.waiting is not None:  # still standing before it: who keeps it waiting, how far out
            self._note(errors)
        if not held:
            self.lag_s += (1.0 - self.factor) * dt
        old = self.clock
        if self.lag_s > self.lag_timeout:
            return Tick(dt, old, old, self.factor, ended, True)
        self.clock = new
        self._log.append((now, new, self.factor))
        return Tick(dt, old, new, self.factor, ended, False)

    def clock_at(self, t: float) -> tuple[float, float]:
        """(plan clock, rate factor) at monotonic time ``t``: the nearest tick at or before it."""
        for when, clock, factor in reversed(self._log):
            if when <= t:
                return clock, factor
        return self.clock, self.factor

    @property
    def ticked(self) -> bool:
        return bool(self._log)

    def _wait_at(self, gate: float, now: float, errors: dict[int, float]) -> GateWait | None:
        """The clock stands at ``gate``; returns the wait at another boundary this one closed."""
        ended = None
        w = self.waiting
        if w is None or w.gate != gate:
            if w is not None:
                ended = self._pass(now)
            w = self.waiting = GateWait(gate, now)
        self._note(errors)
        return ended

    def _note(self, errors: dict[int, float]) -> None:
        w = self.waiting
        assert w is not None
        for sysid, e in errors.items():
            if e > self.tolerance:
                w.worst[sysid] = max(w.worst.get(sysid, 0.0), e)

    def _pass(self, now: float) -> GateWait:
        w, self.waiting = self.waiting, None
        assert w is not None
        w.until = now
        self.waits.append(w)
        return w
