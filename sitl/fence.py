"""ArduCopter's fence on the simulated vehicle (AC_Fence + Copter::fence_check, as in 4.7):
the inclusion polygon uploaded with the mission protocol (mission type FENCE, items
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION) and read back the same way, the maximum altitude,
and the breach: checked at 25 Hz on the vehicle's own estimate while armed and flying; a new
breach says "<type> fence breached" and takes FENCE_ACTION (1: RTL, or LAND when RTL is refused;
2: LAND; 0: report only; a breach farther than 100 m: LAND), and while enabled it is in
SYS_STATUS (geofence bit) and FENCE_STATUS.  GUIDED ignores a position target outside the
fence, as ArduCopter rejects such destinations.

On ``--firmware solo`` (OpenSolo 4: ArduCopter 4.0) the polygon also comes through FENCE_POINT
+ FENCE_TOTAL, the only way over the Solo's MAVLink 1 link: FENCE_TOTAL points, 0 the return
point, 1..n the vertices, the last the first again (at least 5), each sent without an answer and
read back with FENCE_FETCH_POINT, as AC_PolyFence_loader had it before 4.7 compiled it out (so
the 4.7 vehicle ignores FENCE_POINT).  A wrong index is refused with ArduPilot's words.

FENCE_TYPE bits: 1 maximum altitude, 2 circle (not simulated), 4 polygon, 8 minimum altitude
(not simulated).

As ArduPilot's ``AC_Fence`` takes the vehicle's position and parameters and returns what breached
and what to do, :class:`Fence` holds the fence and decides from explicit inputs (NED metres about
home, :class:`FenceParams`, the time) and changes nothing of the vehicle's; :class:`FenceProtocol`,
the vehicle's part (:class:`sitl.vehicle.SimVehicle`), carries the MAVLink both ways and acts on
the decision (STATUSTEXT, the mode).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as M

from .geodesy import geo_to_ne
from .modes import LAND, RTL

FENCE_MISSION = M.MAV_MISSION_TYPE_FENCE
VERTEX = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
TYPE_ALT_MAX, TYPE_CIRCLE, TYPE_POLYGON = 1, 2, 4
GIVE_UP_M = 100.0  # AC_FENCE_GIVE_UP_DISTANCE: farther out than this a breach lands where it is
CHECK_S = 0.04
REQUEST_RETRY_S = 0.5


def inside(poly: list[tuple[float, float]], n: float, e: float) -> bool:
    """Point in polygon (north, east metres about home), even-odd rule."""
    hit = False
    for (n1, e1), (n2, e2) in zip(poly, poly[1:] + poly[:1]):
        if (e1 > e) != (e2 > e) and n < n1 + (n2 - n1) * (e - e1) / (e2 - e1):
            hit = not hit
    return hit


def distance_outside(poly: list[tuple[float, float]], n: float, e: float) -> float:
    """Distance (m) from a point to the polygon's boundary (0 when inside)."""
    if inside(poly, n, e):
        return 0.0
    best = math.inf
    for (n1, e1), (n2, e2) in zip(poly, poly[1:] + poly[:1]):
        dn, de = n2 - n1, e2 - e1
        L2 = dn * dn + de * de
        t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((n - n1) * dn + (e - e1) * de) / L2))
        best = min(best, math.hypot(n - (n1 + t * dn), e - (e1 + t * de)))
    return best


@dataclass(frozen=True)
class FenceParams:
    """The parameters the breach check reads: FENCE_ENABLE, FENCE_TYPE (bits), FENCE_ALT_MAX (m),
    FENCE_ACTION (0 report only, 1 RTL or LAND, 2 LAND)."""

    enabled: bool
    types: int
    alt_max: float
    action: int

    @classmethod
    def read(cls, param: Callable[[str], float]) -> "FenceParams":
        return cls(bool(int(param("FENCE_ENABLE"))), int(param("FENCE_TYPE")), float(param("FENCE_ALT_MAX")),
                   int(param("FENCE_ACTION")))


@dataclass(frozen=True)
class Breach:
    """What one check found: the fences newly breached (ArduPilot's names, "Max Alt", "Polygon"),
    whether a breach has just cleared, and the action -- None (report only, or nothing new),
    "RTL" (LAND if RTL is refused) or "LAND"."""

    new: tuple[str, ...] = ()
    cleared: bool = False
    action: str | None = None


class Fence:
    """AC_Fence: the stored inclusion polygon, an upload under way, the FENCE_POINTs (before 4.7)
    and the breaches.  The polygon, its items and points outlive a reboot; the rest does not."""

    def __init__(self) -> None:
        self.items: list = []                           # MISSION_ITEM_INT of the fence, as uploaded
        self.poly: list[tuple[float, float]] = []       # the inclusion polygon, north/east m about home
        self.points: dict[int, tuple[float, float]] = {}  # FENCE_POINT idx -> (lat, lng) float32 deg
        self.reboot()

    def reboot(self) -> None:
        self.upload: dict | None = None  # {"count", "items", "src", "asked"} while one comes in
        self.breaches = 0               # bit set of the types breached now
        self.breach_count = 0
        self.breach_time = 0            # ms of the last breach (FENCE_STATUS)
        self._checked = 0.0

    def allows(self, ned: list[float], p: FenceParams) -> bool:
        """Whether a destination (NED m about home) is inside the enabled fence."""
        if not p.enabled:
            return True
        if p.types & TYPE_ALT_MAX and -ned[2] > p.alt_max:
            return False
        return not (p.types & TYPE_POLYGON and len(self.poly) >= 3 and not inside(self.poly, ned[0], ned[1]))

    def due(self, now: float) -> bool:
        """Whether a check is due at ``now`` (s): one every CHECK_S (25 Hz)."""
        if now - self._checked < CHECK_S:
            return False
        self._checked = now
        return True

    def judge(self, now: float, est_ned, p: FenceParams) -> Breach:
        """The breach check of an armed, flying vehicle at its estimated position (NED m about home):
        a new breach counts, is stamped at ``now`` (s) and carries FENCE_ACTION's action (LAND
        whatever the action farther than GIVE_UP_M outside)."""
        breaches, dist = 0, 0.0
        if p.types & TYPE_ALT_MAX and -est_ned[2] > p.alt_max:
            breaches |= TYPE_ALT_MAX
            dist = max(dist, -est_ned[2] - p.alt_max)
        if p.types & TYPE_POLYGON and len(self.poly) >= 3 and not inside(self.poly, est_ned[0], est_ned[1]):
            breaches |= TYPE_POLYGON
            dist = max(dist, distance_outside(self.poly, est_ned[0], est_ned[1]))
        new = breaches & ~self.breaches
        cleared = not breaches and bool(self.breaches)
        self.breaches = breaches
        if not new:
            return Breach(cleared=cleared)
        self.breach_count += 1
        self.breach_time = int(now * 1000)
        names = tuple(n for bit, n in ((TYPE_ALT_MAX, "Max Alt"), (TYPE_POLYGON, "Polygon")) if new & bit)
        action = None if p.action == 0 else "LAND" if dist > GIVE_UP_M or p.action == 2 else "RTL"
        return Breach(names, cleared, action)


class FenceProtocol:
    """The vehicle's side of its fence (a part of :class:`sitl.vehicle.SimVehicle`): the mission
    protocol of the fence type and FENCE_POINT, the check at 25 Hz and its action, FENCE_STATUS."""

    def _fence_reset(self) -> None:
        if not hasattr(self, "fence"):
            self.fence = Fence()
        self.fence.reboot()

    def fence_params(self) -> FenceParams:
        return FenceParams.read(self.param)

    # ------------------------------------------------------------------ mission protocol (fence type)
    def _fence_message(self, t: str, m) -> bool:
        """Handle a mission-protocol message of the fence type; False if it is not one."""
        if getattr(m, "mission_type", 0) != FENCE_MISSION:
            if t in ("MISSION_COUNT", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL"):
                self.mav.mission_ack_send(m.get_srcSystem(), m.get_srcComponent(), M.MAV_MISSION_UNSUPPORTED,
                                          getattr(m, "mission_type", 0))
                return True
            return False
        f = self.fence
        src = (m.get_srcSystem(), m.get_srcComponent())
        if t == "MISSION_COUNT":
            if self.armed and int(self.param("FENCE_ENABLE")):
                self.mav.mission_ack_send(*src, M.MAV_MISSION_DENIED, FENCE_MISSION)
                return True
            f.upload = {"count": int(m.count), "items": [], "src": src, "asked": self.now()}
            if m.count == 0:
                self._fence_store([])
            else:
                self.mav.mission_request_int_send(*src, 0, FENCE_MISSION)
        elif t == "MISSION_ITEM_INT" and f.upload is not None:
            up = f.upload
            if m.seq == len(up["items"]):
                if m.command != VERTEX:
                    f.upload = None
                    self.mav.mission_ack_send(*src, M.MAV_MISSION_UNSUPPORTED, FENCE_MISSION)
                    return True
                up["items"].append(m)
            if len(up["items"]) == up["count"]:
                self._fence_store(up["items"])
            else:
                up["asked"] = self.now()
                self.mav.mission_request_int_send(*src, len(up["items"]), FENCE_MISSION)
        elif t == "MISSION_REQUEST_LIST":
            self.mav.mission_count_send(*src, len(f.items), FENCE_MISSION)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if 0 <= m.seq < len(f.items):
                it = f.items[m.seq]
                self.mav.mission_item_int_send(*src, m.seq, it.frame, VERTEX, 0, 0, it.param1, 0, 0, 0, it.x, it.y,
                                               0, FENCE_MISSION)
        elif t == "MISSION_CLEAR_ALL":
            f.items, f.poly = [], []
            self.params["FENCE_TOTAL"] = (0.0, self.params["FENCE_TOTAL"][1])
            self.mav.mission_ack_send(*src, M.MAV_MISSION_ACCEPTED, FENCE_MISSION)
        return True

    # ------------------------------------------------------------------ FENCE_POINT (before 4.7)
    def _fence_point_message(self, t: str, m) -> None:
        if self.firmware != "solo":
            return  # ArduCopter 4.7 no longer compiles the FENCE_POINT protocol in
        total = int(self.param("FENCE_TOTAL"))
        src = (m.get_srcSystem(), m.get_srcComponent())
        if m.idx >= total:
            self.statustext(f"Invalid fence point, index past total({m.idx} >= {total})", 4)
            return
        if t == "FENCE_POINT":
            if self.armed and self.fence_params().enabled:
                self.statustext("Cannot change fence while armed and enabled", 4)  # what 4.0 refuses
                return
            self.fence.points[int(m.idx)] = (float(m.lat), float(m.lng))
            self._fence_points_changed()
        else:  # FENCE_FETCH_POINT
            lat, lng = self.fence.points.get(int(m.idx), (0.0, 0.0))
            self.mav.fence_point_send(*src, int(m.idx), total, lat, lng)

    def _fence_points_changed(self) -> None:
        """The polygon from the points held, once FENCE_TOTAL of them are there and it closes
        (FENCE_TOTAL set lower drops the points past it; 0 clears the fence)."""
        f = self.fence
        total = int(self.param("FENCE_TOTAL"))
        f.points = {i: p for i, p in f.points.items() if i < total}
        pts = [f.points.get(i) for i in range(total)]
        if total >= 5 and None not in pts and pts[1] == pts[-1]:
            f.poly = [geo_to_ne(self.home, lat, lng) for lat, lng in pts[1:-1]]
        elif self.firmware == "solo":
            f.poly = []

    def _fence_store(self, items: list) -> None:
        f = self.fence
        src = f.upload["src"]
        f.upload = None
        f.items = list(items)
        f.poly = [geo_to_ne(self.home, it.x * 1e-7, it.y * 1e-7) for it in items]  # converted once, read at 25 Hz
        self.params["FENCE_TOTAL"] = (float(len(items)), self.params["FENCE_TOTAL"][1])
        self.mav.mission_ack_send(*src, M.MAV_MISSION_ACCEPTED, FENCE_MISSION)

    # ------------------------------------------------------------------ the breach
    def _fence_step(self, now: float) -> None:
        f = self.fence
        up = f.upload
        if up is not None and now - up["asked"] > REQUEST_RETRY_S:  # an item or a request was lost
            up["asked"] = now
            self.mav.mission_request_int_send(*up["src"], len(up["items"]), FENCE_MISSION)
        if not f.due(now):
            return
        p = self.fence_params()
        if not p.enabled or not self.armed or self.landed:
            f.breaches = 0
            return
        est, _ = self.estimate()
        b = f.judge(now, est, p)
        if b.cleared:
            self.statustext("Fence breach cleared", 5)
        if not b.new:
            return
        self.statustext(f"{' and '.join(b.new)} fence breached", 5)
        self.flyaway = None  # the fence's action is the vehicle's own: it overrides whatever it was told
        if b.action == "LAND" or (b.action == "RTL" and not self._set_mode(RTL)):
            self._set_mode(LAND)

    def _fence_status(self) -> None:
        f = self.fence
        if self.fence_params().enabled:
            self.mav.fence_status_send(int(bool(f.breaches)), f.breach_count,
                                       M.FENCE_BREACH_BOUNDARY if f.breaches & TYPE_POLYGON else
                                       M.FENCE_BREACH_MAXALT if f.breaches & TYPE_ALT_MAX else M.FENCE_BREACH_NONE,
                                       f.breach_time)
