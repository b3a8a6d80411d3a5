"""The return's order around a lost UAV: who climbs when, who stays, when the formation sets off.

One set of rules for both sides of "what is proven is what is flown": the return proof
(:func:`planning.return_proof._commanded`, the GCS's return it checks for every moment an abort
could come) and the flight (:class:`gcs.flight.return_flight.ReturnFlight`, the return it flies)
decide with these functions.

When one UAV's link is lost, the others part from it vertically while they brake
(:func:`lost_offsets`): its run-on and overshoot then pass above or below them.

A lost UAV (its link gone) follows its own GCS failsafe: from its hold it starts its RTL at
``start`` (FS_GCS_TIMEOUT after it was last heard) and has climbed to its RTL height at
``climbed`` (``inf``: it never climbs -- with FS_GCS_ENABLE 7 it brakes and hovers where it
stopped).  The others climb straight up from their holds to their own RTL heights and set off
home together once all are up.  Positions are ENU metres; times are seconds on one clock (the
proof's wall time from the abort, the flight's ``time.monotonic()``).
"""

from __future__ import annotations

import math

import numpy as np

LOST_MARGIN_S = 2.0   # s: the others set off before a lost UAV's own RTL only if they are up this much before it
LOST_LIFT_EXTRA_M = 0.3  # m: the others part from a lost UAV by the pair bar plus this, vertically
ROUTE_STEP_S = 0.5    # plan s between the waypoints of a hold moved on along the plan (out from under an
# overhead): the flight sends them one by one (gcs.flight.abort_holds), the proof flies its tracks through them


def below_lost(p: np.ndarray, p_lost: np.ndarray, clear_m: float) -> bool:
    """Whether a UAV holding at ``p`` is under the lost UAV holding at ``p_lost``: its column
    within ``clear_m`` of it horizontally, and lower."""
    return bool(np.linalg.norm(np.asarray(p[:2]) - np.asarray(p_lost[:2])) < clear_m and p[2] < p_lost[2])


def climb_not_before(p: np.ndarray, p_lost: np.ndarray, climbed: float, clear_m: float, speed: float) -> float:
    """The earliest time a UAV holding at ``p`` may climb, for the lost UAV at ``p_lost``: ``-inf``
    when it is not under it; under one that climbs, once that one has climbed (``climbed``) and
    moved ``clear_m`` off at the return's ground ``speed`` (m/s); ``inf`` under one that hovers --
    it never climbs into it, and stays where it holds, for the pilot."""
    if not below_lost(p, p_lost, clear_m):
        return -math.inf
    return math.inf if not math.isfinite(climbed) else climbed + clear_m / speed


def waits_for_lost(t: float, start: float, climbed: float) -> bool:
    """Whether a formation up at its RTL heights at time ``t`` must still wait for a lost UAV before
    it sets off home: yes from LOST_MARGIN_S before the lost one's RTL starts until it has climbed
    (setting off earlier, the formation is gone before the lost one moves; later, it has climbed
    above them).  A lost UAV that hovers (``climbed`` inf) is never waited for."""
    return math.isfinite(climbed) and start - LOST_MARGIN_S < t < climbed


def lost_offsets(z_now: dict[int, float], z_lost: float, clear_m: float, floor_m: float = 2.0) -> dict[int, float]:
    """Height changes (m) that part the others from a lost UAV while it runs on and stops: those
    level with it or above rise ``clear_m``, those below it sink as much (not below ``floor_m``),
    so the lost one's run-on and overshoot pass above or below everyone.  ``z_now``: each other
    UAV's height (m) when the loss is noticed; ``z_lost``: the lost one's expected hold height."""
    out = {}
    for n, z in z_now.items():
        if z >= z_lost - 1e-6:
            out[n] = clear_m
        else:
            out[n] = -min(clear_m, max(0.0, z - floor_m))
    return out
