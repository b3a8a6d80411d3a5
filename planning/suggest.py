"""When no provable plan comes out: the smallest change to the mission that gives one, computed.

A plan the return proof refuses (:mod:`planning.return_proof`) leaves the user with a refusal;
this module searches for what would make one.  It tries one change at a time to the settings
that shape a return -- each gap's approach and departure distance (a longer one reshapes the
formation over more time, so the vehicles move less against each other), the ground speed (a
slower formation runs on and brakes less) and GUID_TIMEOUT (how long a vehicle runs on after
its last setpoint) -- in steps away from the mission's value, smallest relative change first,
and plans each variant whole with the caller's ``judge``: the first variant whose plan passes
everything (planner, trajectory checks, return proof, pictures) is the answer.  It is planned
and proven, not guessed: apply it and plan again, and the plan passes (for the same seed).

Units: metres, metres per second, seconds.  Pure: the caller plans; nothing here does I/O.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .mission import Mission
from .mission_checks import parse_mission
from .problems import MissionError

DISTANCE_STEP_M = 2.0   # m: approach and departure distances grow by this
DISTANCE_MAX_M = 25.0   # m: and no further
SPEED_STEP = 0.25       # m/s: the ground speed falls by this
SPEED_MIN = 1.0         # m/s: and no lower
GUID_STEPS_S = (0.4, 0.3, 0.2)  # GUID_TIMEOUT values tried below the mission's (s)


@dataclass(frozen=True)
class Change:
    """One setting of the mission changed: its YAML field, the value it had and the value tried."""

    field: str
    old: float
    new: float
    unit: str

    @property
    def relative(self) -> float:
        """The size of the change against the value it had."""
        return abs(self.new - self.old) / abs(self.old) if self.old else abs(self.new)

    def __str__(self) -> str:
        return f"{self.field}: {self.old:g} -> {self.new:g} {self.unit}"


@dataclass
class Suggestion:
    """The search's answer: ``change`` (None when none of the changes tried passes, or the budget
    ran out first), what was tried with why each failed, and how long it took (s)."""

    change: Change | None
    tried: list[tuple[Change, str]] = field(default_factory=list)
    elapsed_s: float = 0.0
    exhausted: bool = True  # every candidate was tried (False: the budget ran out)

    def describe(self) -> str:
        if self.change is not None:
            return (f"change {self.change} (planned and proven; {len(self.tried)} other change(s) tried in "
                    f"{self.elapsed_s:.0f} s)")
        how = "none of" if self.exhausted else f"the time ran out after {len(self.tried)} of"
        return f"{how} the single changes tried gives a provable plan ({self.elapsed_s:.0f} s)"


def _gap_distance(m: Mission, gi: int, key: str) -> float:
    g = m.reconfiguration.gaps[gi]
    own = getattr(g, key)
    return float(own if own is not None else getattr(m.reconfiguration, key))


def candidates(m: Mission) -> list[Change]:
    """Every single change tried, smallest relative change first (ties: in the order listed in
    the module's text, gap by gap)."""
    out: list[Change] = []
    for gi in range(len(m.reconfiguration.gaps)):
        for key in ("approach_distance", "departure_distance"):
            old = _gap_distance(m, gi, key)
            for new in np.arange(old + DISTANCE_STEP_M, DISTANCE_MAX_M + 1e-9, DISTANCE_STEP_M):
                out.append(Change(f"reconfiguration.gaps[{gi}].{key}", old, float(new), "m"))
    gs = m.constraints.ground_speed
    for new in np.arange(gs - SPEED_STEP, SPEED_MIN - 1e-9, -SPEED_STEP):
        out.append(Change("constraints.ground_speed", gs, round(float(new), 3), "m/s"))
    gt = m.execution.guid_timeout
    out += [Change("execution.guid_timeout", gt, v, "s") for v in GUID_STEPS_S if v < gt - 1e-9]
    order = {id(c): i for i, c in enumerate(out)}
    return sorted(out, key=lambda c: (round(c.relative, 6), order[id(c)]))


def with_change(m: Mission, change: Change) -> Mission:
    """The mission with one setting changed, validated as a mission file is (MissionError if the
    change breaks one of its rules)."""
    data = m.model_dump(mode="json")
    node, path = data, change.field.replace("]", "").replace("[", ".").split(".")
    for key in path[:-1]:
        node = node[int(key)] if key.isdigit() else node[key]
    node[path[-1]] = change.new
    return parse_mission(data, source=f"{m.name} with {change}")


def suggest_change(m: Mission, judge: Callable[[Mission], list[str]], *, budget_s: float = 180.0,
                   clock: Callable[[], float] = time.monotonic) -> Suggestion:
    """The smallest single change (:func:`candidates`) for which ``judge`` -- the caller's whole
    plan of the changed mission, returning its refusal reasons (empty: it passes) -- passes.
    Stops at the first that passes, or once ``budget_s`` (s) have gone."""
    t0 = clock()
    tried: list[tuple[Change, str]] = []
    cands = candidates(m)
    for change in cands:
        if clock() - t0 > budget_s:
            return Suggestion(None, tried, clock() - t0, exhausted=False)
        try:  # a change that breaks a mission rule, or a variant that cannot be planned, is one more failed try
            reasons = judge(with_change(m, change))
        except MissionError as exc:
            tried.append((change, "; ".join(str(p) for p in exc.problems[:2])))
            continue
        if not reasons:
            return Suggestion(change, tried, clock() - t0)
        tried.append((change, reasons[0]))
    return Suggestion(None, tried, clock() - t0)
