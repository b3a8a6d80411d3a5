"""Fault-injection specs shared by ``formation-gcs sitl`` and ``formation-gcs run --sim``.

Syntax: ``KIND:SYSID@T[+DURATION][,key=value...]``; T and DURATION in seconds (T from vehicle
launch for ``sitl``, on the mission clock for ``run --sim``).  Examples::

    link-drop:2@30+10            packet-loss:1@0+60,pct=20     latency:1@5+20,ms=300
    mode-change:3@25             gust:1@20+3,mps=6,dir=90      motor-failure:2@40
    gps-loss:1@15+5              low-battery:3@20

``gust`` pushes *toward* compass direction ``dir`` (degrees, 0 = north, 90 = east) at ``mps``.
``flyaway:2@20,dir=90,mps=4``: from T the vehicle flies toward ``dir`` at ``mps`` as if its GCS
sent that setpoint, and takes no GCS setpoint or mode command any more: only its own fence (or
another failsafe of its own) ends it.
``rogue-setpoint:1@6+3,dir=0,mps=2,up=0``: from T for DURATION a second client on the vehicle's
link (on a Solo every client of the controller's Wi-Fi hears and may command it) streams a
velocity setpoint toward ``dir`` at ``mps`` and climbing at ``up`` m/s; the vehicle follows it in
GUIDED instead of the GCS's setpoints, but still takes the GCS's mode commands, and after the
duration follows the GCS's setpoints again.  It moves one vehicle off its setpoint on a known
course, so each flight rule (tracking, altitude band, geofence, communication range, predicted
separation) can be made to fire on its own.
``pilot-takeoff:2@4,up=3``: at T its pilot (or another GCS on its link) arms it and takes it
up ``up`` m, where it hovers: a vehicle already in the air when the mission's preflight runs.

Endings that do not disarm (from T on; inject them at 0 to cover the whole flight):
``land-unsettled:2@0``: after touchdown its land detector never confirms the landing (as
ArduCopter's did on real SITL in wind): it stays armed at idle on the ground in LAND or RTL,
reports MAV_LANDED_STATE_LANDING, and refuses a GCS disarm (MAV_RESULT_FAILED), as ArduCopter
refuses one while it may be flying; a forced disarm (param2 21196) is taken.
``no-auto-disarm:2@0``: its land detector confirms the landing (ON_GROUND) but it never disarms
by itself; a GCS disarm is accepted.

Faults of the simulated RTK base station (``--rtk-base``) name no vehicle::

    rtk-loss@20+30               rtk-corrupt@10+20,pct=50

``rtk-loss``: the base sends no corrections for the duration (connections stay open);
``rtk-corrupt``: that share of its frames goes out with a broken CRC-24Q.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

KINDS = {
    "link-drop": {"duration": True, "keys": {}},
    "packet-loss": {"duration": True, "keys": {"pct": 20.0}},
    "latency": {"duration": True, "keys": {"ms": 300.0}},
    "gps-loss": {"duration": True, "keys": {}},
    "mode-change": {"duration": False, "keys": {"mode": "LOITER"}},
    "low-battery": {"duration": False, "keys": {"pct": 15.0}},
    "motor-failure": {"duration": False, "keys": {}},
    "gust": {"duration": True, "keys": {"mps": 6.0, "dir": 0.0}},
    "flyaway": {"duration": False, "keys": {"dir": 90.0, "mps": 4.0}},
    "rogue-setpoint": {"duration": True, "keys": {"dir": 0.0, "mps": 2.0, "up": 0.0}},
    "pilot-takeoff": {"duration": False, "keys": {"up": 3.0}},
    "land-unsettled": {"duration": False, "keys": {}},
    "no-auto-disarm": {"duration": False, "keys": {}},
    "rtk-loss": {"duration": True, "keys": {}, "base": True},
    "rtk-corrupt": {"duration": True, "keys": {"pct": 50.0}, "base": True},
}
BASE = 0  # the sysid a base-station fault carries

_SPEC = re.compile(r"^(?P<kind>[a-z-]+)(:(?P<sysid>\d+))?@(?P<t>\d+(\.\d*)?)(\+(?P<dur>\d+(\.\d*)?))?(?P<rest>(,[a-z_]+=[^,]+)*)$")


class FaultSpecError(ValueError):
    """A fault spec that cannot be parsed; the message quotes it and says what is wrong."""


@dataclass(frozen=True)
class Fault:
    kind: str
    sysid: int
    at_s: float
    duration_s: float | None = None
    params: dict = field(default_factory=dict)

    def to_spec(self) -> str:
        s = f"{self.kind}@{self.at_s:g}" if self.sysid == BASE else f"{self.kind}:{self.sysid}@{self.at_s:g}"
        if self.duration_s is not None:
            s += f"+{self.duration_s:g}"
        for k, v in self.params.items():
            s += f",{k}={v}"
        return s


def parse_fault(spec: str) -> Fault:
    """Parse one ``KIND:SYSID@T[+DURATION][,key=value...]`` spec."""
    m = _SPEC.match(spec.strip())
    if not m:
        raise FaultSpecError(f"fault spec {spec!r}: expected KIND:SYSID@T[+DURATION][,key=value...], "
                             f"e.g. link-drop:2@30+10")
    kind = m["kind"]
    if kind not in KINDS:
        raise FaultSpecError(f"fault spec {spec!r}: unknown kind {kind!r} (known: {', '.join(KINDS)})")
    info = KINDS[kind]
    if not m["sysid"] and not info.get("base"):
        raise FaultSpecError(f"fault spec {spec!r}: expected KIND:SYSID@T[+DURATION][,key=value...]: {kind} needs "
                             f"a vehicle, e.g. {kind}:1@20")
    dur = float(m["dur"]) if m["dur"] else None
    if info["duration"] and dur is None:
        raise FaultSpecError(f"fault spec {spec!r}: {kind} needs a duration (@T+DURATION)")
    if not info["duration"] and dur is not None:
        raise FaultSpecError(f"fault spec {spec!r}: {kind} takes no duration")
    params = dict(info["keys"])
    for item in filter(None, (m["rest"] or "").split(",")):
        k, v = item.split("=", 1)
        if k not in info["keys"]:
            raise FaultSpecError(f"fault spec {spec!r}: {kind} has no option {k!r} "
                                 f"(options: {', '.join(info['keys']) or 'none'})")
        default = info["keys"][k]
        try:
            params[k] = type(default)(v) if not isinstance(default, str) else v.upper()
        except ValueError:
            raise FaultSpecError(f"fault spec {spec!r}: {k}={v!r} is not a number") from None
    if info.get("base"):
        if m["sysid"]:
            raise FaultSpecError(f"fault spec {spec!r}: {kind} is a fault of the RTK base station and names no "
                                 f"vehicle (e.g. {kind}@20+30)")
        return Fault(kind=kind, sysid=BASE, at_s=float(m["t"]), duration_s=dur, params=params)
    sysid = int(m["sysid"])
    if not 1 <= sysid <= 254:
        raise FaultSpecError(f"fault spec {spec!r}: system id must be 1..254")
    return Fault(kind=kind, sysid=sysid, at_s=float(m["t"]), duration_s=dur, params=params)


def check_fault_vehicles(faults: list[Fault], n_vehicles: int) -> None:
    """Every fault names a vehicle of a fleet with sysids 1..n (FaultSpecError otherwise), so a
    spec for a vehicle that does not exist is refused before any vehicle starts."""
    for f in faults:
        if f.sysid == BASE:
            continue
        if not 1 <= f.sysid <= n_vehicles:
            raise FaultSpecError(f"fault spec {f.to_spec()!r}: no vehicle {f.sysid} (the fleet has sysids "
                                 f"1..{n_vehicles})")


def check_base_faults(faults: list[Fault], have_base: bool) -> None:
    """A base-station fault needs the simulated base (``--rtk-base``)."""
    for f in faults:
        if f.sysid == BASE and not have_base:
            raise FaultSpecError(f"fault spec {f.to_spec()!r}: {f.kind} is a fault of the simulated RTK base; "
                                 "add --rtk-base")
