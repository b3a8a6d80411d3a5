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
(not simulated).  Mixin over the vehicle's state (:class:`sitl.vehicle.SimVehicle`).
"""

from __future__ import annotations

import math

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


class Fence:
    def _fence_reset(self) -> None:
        if not hasattr(self, "fence_items"):
            self.fence_items: list = []       # MISSION_ITEM_INT of the fence, as uploaded
            self._fence_poly: list[tuple[float, float]] = []
            self.fence_points: dict[int, tuple[float, float]] = {}  # FENCE_POINT idx -> (lat, lng) float32 deg
        self.fence_upload: dict | None = None  # {"count", "items", "next", "asked"} while one comes in
        self.fence_breaches = 0               # bit set of the types breached now
        self.fence_breach_count = 0
        self.fence_breach_time = 0
        self._fence_checked = 0.0

    # ------------------------------------------------------------------ mission protocol (fence type)
    def _fence_message(self, t: str, m) -> bool:
        """Handle a mission-protocol message of the fence type; False if it is not one."""
        if getattr(m, "mission_type", 0) != FENCE_MISSION:
            if t in ("MISSION_COUNT", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL"):
                self.mav.mission_ack_send(m.get_srcSystem(), m.get_srcComponent(), M.MAV_MISSION_UNSUPPORTED,
                                          getattr(m, "mission_type", 0))
                return True
            return False
        src = (m.get_srcSystem(), m.get_srcComponent())
        if t == "MISSION_COUNT":
            if self.armed and int(self.param("FENCE_ENABLE")):
                self.mav.mission_ack_send(*src, M.MAV_MISSION_DENIED, FENCE_MISSION)
                return True
            self.fence_upload = {"count": int(m.count), "items": [], "src": src, "asked": self.now()}
            if m.count == 0:
                self._fence_store([])
            else:
                self.mav.mission_request_int_send(*src, 0, FENCE_MISSION)
        elif t == "MISSION_ITEM_INT" and self.fence_upload is not None:
            up = self.fence_upload
            if m.seq == len(up["items"]):
                if m.command != VERTEX:
                    self.fence_upload = None
                    self.mav.mission_ack_send(*src, M.MAV_MISSION_UNSUPPORTED, FENCE_MISSION)
                    return True
                up["items"].append(m)
            if len(up["items"]) == up["count"]:
                self._fence_store(up["items"])
            else:
                up["asked"] = self.now()
                self.mav.mission_request_int_send(*src, len(up["items"]), FENCE_MISSION)
        elif t == "MISSION_REQUEST_LIST":
            self.mav.mission_count_send(*src, len(self.fence_items), FENCE_MISSION)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if 0 <= m.seq < len(self.fence_items):
                it = self.fence_items[m.seq]
                self.mav.mission_item_int_send(*src, m.seq, it.frame, VERTEX, 0, 0, it.param1, 0, 0, 0, it.x, it.y,
                                               0, FENCE_MISSION)
        elif t == "MISSION_CLEAR_ALL":
            self.fence_items, self._fence_poly = [], []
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
            if self.armed and self.fence_enabled():
                self.statustext("Cannot change fence while armed and enabled", 4)  # what 4.0 refuses
                return
            self.fence_points[int(m.idx)] = (float(m.lat), float(m.lng))
            self._fence_points_changed()
        else:  # FENCE_FETCH_POINT
            lat, lng = self.fence_points.get(int(m.idx), (0.0, 0.0))
            self.mav.fence_point_send(*src, int(m.idx), total, lat, lng)

    def _fence_points_changed(self) -> None:
        """The polygon from the points held, once FENCE_TOTAL of them are there and it closes
        (FENCE_TOTAL set lower drops the points past it; 0 clears the fence)."""
        total = int(self.param("FENCE_TOTAL"))
        self.fence_points = {i: p for i, p in self.fence_points.items() if i < total}
        pts = [self.fence_points.get(i) for i in range(total)]
        if total >= 5 and None not in pts and pts[1] == pts[-1]:
            self._fence_poly = [geo_to_ne(self.home, lat, lng) for lat, lng in pts[1:-1]]
        elif self.firmware == "solo":
            self._fence_poly = []

    def _fence_store(self, items: list) -> None:
        src = self.fence_upload["src"]
        self.fence_upload = None
        self.fence_items = list(items)
        self._fence_poly = [geo_to_ne(self.home, it.x * 1e-7, it.y * 1e-7) for it in items]
        self.params["FENCE_TOTAL"] = (float(len(items)), self.params["FENCE_TOTAL"][1])
        self.mav.mission_ack_send(*src, M.MAV_MISSION_ACCEPTED, FENCE_MISSION)

    def fence_polygon(self) -> list[tuple[float, float]]:
        """The inclusion polygon, north/east metres about home (empty if none), converted once
        when it is stored (it is read at 25 Hz and on every setpoint)."""
        return self._fence_poly

    # ------------------------------------------------------------------ the breach
    def fence_enabled(self) -> bool:
        return bool(int(self.param("FENCE_ENABLE")))

    def fence_allows(self, ned: list[float]) -> bool:
        """Whether a destination (NED m about home) is inside the enabled fence."""
        if not self.fence_enabled():
            return True
        types = int(self.param("FENCE_TYPE"))
        if types & TYPE_ALT_MAX and -ned[2] > self.param("FENCE_ALT_MAX"):
            return False
        poly = self.fence_polygon()
        return not (types & TYPE_POLYGON and len(poly) >= 3 and not inside(poly, ned[0], ned[1]))

    def _fence_step(self, now: float) -> None:
        up = self.fence_upload
        if up is not None and now - up["asked"] > REQUEST_RETRY_S:  # an item or a request was lost
            up["asked"] = now
            self.mav.mission_request_int_send(*up["src"], len(up["items"]), FENCE_MISSION)
        if now - self._fence_checked < CHECK_S:
            return
        self._fence_checked = now
        if not self.fence_enabled() or not self.armed or self.landed:
            self.fence_breaches = 0
            return
        est, _ = self.estimate()
        types = int(self.param("FENCE_TYPE"))
        breaches, dist = 0, 0.0
        if types & TYPE_ALT_MAX and -est[2] > self.param("FENCE_ALT_MAX"):
            breaches |= TYPE_ALT_MAX
            dist = max(dist, -est[2] - self.param("FENCE_ALT_MAX"))
        poly = self.fence_polygon()
        if types & TYPE_POLYGON and len(poly) >= 3 and not inside(poly, est[0], est[1]):
            breaches |= TYPE_POLYGON
            dist = max(dist, distance_outside(poly, est[0], est[1]))
        new = breaches & ~self.fence_breaches
        if not breaches and self.fence_breaches:
            self.statustext("Fence breach cleared", 5)
        self.fence_breaches = breaches
        if not new:
            return
        self.fence_breach_count += 1
        self.fence_breach_time = int(now * 1000)
        names = [n for bit, n in ((TYPE_ALT_MAX, "Max Alt"), (TYPE_POLYGON, "Polygon")) if new & bit]
        self.statustext(f"{' and '.join(names)} fence breached", 5)
        self.flyaway = None  # the fence's action is the vehicle's own: it overrides whatever it was told
        action = int(self.param("FENCE_ACTION"))
        if action == 0:
            return
        if dist > GIVE_UP_M or action == 2 or not self._set_mode(RTL):
            self._set_mode(LAND)

    def _fence_status(self) -> None:
        if self.fence_enabled():
            self.mav.fence_status_send(int(bool(self.fence_breaches)), self.fence_breach_count,
                                       M.FENCE_BREACH_BOUNDARY if self.fence_breaches & TYPE_POLYGON else
                                       M.FENCE_BREACH_MAXALT if self.fence_breaches & TYPE_ALT_MAX else M.FENCE_BREACH_NONE,
                                       self.fence_breach_time)
