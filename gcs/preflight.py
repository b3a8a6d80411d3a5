"""Preflight: every reason not to fly, named, before anything is armed.

:func:`configure_vehicles` sets each vehicle's failsafe parameters once (GCS system id, FS_GCS_ENABLE,
FS_GCS_TIMEOUT, GUID_TIMEOUT and a per-slot staggered RTL_ALT, under the firmware's own names) and
reads them back; :func:`check_states` judges the live state (connection, GPS, home, EKF/health,
battery against the mission's need, distance to the start slot, on the ground and disarmed) and the
plan (feasible by the planning checker).  :func:`run_preflight` does both, re-checking the live
state until it passes or ``wait_s`` runs out (a cold ArduCopter needs ~40 s to be ready to arm).
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .fleet_link import FleetLink, VehicleLink
from .mission_plan import MissionPlan
from .tasks import with_timeout

GOOD_FIX = {"FIX_3D", "FIX_DGPS", "RTK_FLOAT", "RTK_FIXED"}


@dataclass
class CheckItem:
    """One preflight item; ``sysid`` None for fleet-wide items."""

    name: str
    ok: bool
    reason: str = ""
    sysid: int | None = None
    vehicle: str = ""

    def __str__(self) -> str:
        who = f"{self.vehicle}: " if self.vehicle else ""
        return f"[{'ok' if self.ok else 'NO'}] {who}{self.name}" + (f" - {self.reason}" if self.reason else "")


@dataclass
class PreflightReport:
    items: list[CheckItem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.items) and all(i.ok for i in self.items)

    @property
    def failures(self) -> list[CheckItem]:
        return [i for i in self.items if not i.ok]

    def to_list(self) -> list[dict]:
        return [{"name": i.name, "ok": i.ok, "reason": i.reason, "sysid": i.sysid, "vehicle": i.vehicle}
                for i in self.items]


def rtl_altitude_m(mp: MissionPlan, slot: int) -> float:
    """Staggered RTL altitude of a formation slot (m above home): returns never share a height."""
    x = mp.mission.execution
    return x.rtl_altitude + x.rtl_altitude_step * slot


def battery_need_pct(mp: MissionPlan) -> float:
    """Battery the mission needs at take-off (%): reserve + use per minute x (flight + return)."""
    x = mp.mission.execution
    minutes = (mp.trajectories.duration_s + 60.0) / 60.0  # + a minute for the return and landing
    return x.battery_reserve_pct + x.battery_use_pct_per_min * minutes


async def configure_vehicles(link: FleetLink, mp: MissionPlan) -> list[CheckItem]:
    """Set and verify each vehicle's GCS id and failsafe parameters (all vehicles at once)."""
    x = mp.mission.execution
    gcs = link.config.gcs_sysid

    async def one(v: VehicleLink) -> list[CheckItem]:
        want = [("gcs_sysid", gcs, True), ("FS_GCS_ENABLE", x.fs_gcs_enable, True),
                ("FS_GCS_TIMEOUT", x.fs_gcs_timeout, False), ("GUID_TIMEOUT", x.guid_timeout, False),
                ("RTL_ALT", rtl_altitude_m(mp, v.cfg.slot) * 100.0, True)]
        items = []
        for key, value, required in want:
            label = v.state.label
            try:
                name, cur = await with_timeout(v.get_param(key), 8.0)
                if not math.isclose(cur, value, rel_tol=1e-4, abs_tol=1e-3):
                    await with_timeout(v.set_param(key, value), 5.0)
                    name, cur = await with_timeout(v.get_param(key), 5.0)
                ok = math.isclose(cur, value, rel_tol=1e-4, abs_tol=1e-3)
                items.append(CheckItem(f"param {name}", ok, f"is {cur:g}" + ("" if ok else f", mission needs {value:g}"),
                                       v.sysid, label))
            except Exception as exc:  # noqa: BLE001 - reported as a named preflight failure
                why = str(exc) or type(exc).__name__
                if not required and v.generation == "solo":
                    items.append(CheckItem(f"param {key}", True, f"not on this firmware ({why}); its fixed default applies",
                                           v.sysid, label))
                else:
                    items.append(CheckItem(f"param {key}", False, f"cannot set/read: {why}", v.sysid, label))
        try:  # how fast it lands: a touchdown much faster than this is a crash
            _, land_speed = await with_timeout(v.get_param("LAND_SPEED"), 5.0)
            v.state.land_speed_mps = land_speed / 100.0
        except Exception as exc:  # noqa: BLE001 - the default LAND_SPEED is assumed, and said
            items.append(CheckItem("param LAND_SPEED", True, f"not readable ({exc}); 50 cm/s assumed", v.sysid,
                                   v.state.label))
        return items

    vehicles = [link.vehicles[s] for s in sorted(link.vehicles)]
    results = await asyncio.gather(*(one(v) for v in vehicles))
    return [i for r in results for i in r]


def check_states(link: FleetLink, mp: MissionPlan) -> list[CheckItem]:
    """Judge the live state of every vehicle and the plan; no I/O."""
    x = mp.mission.execution
    items = [CheckItem("plan feasible", mp.feasible,
                       "" if mp.feasible else "; ".join(mp.reasons[:5]) + (" ..." if len(mp.reasons) > 5 else ""))]
    slots = mp.trajectories.start_slots()
    need = battery_need_pct(mp)
    now = time.monotonic()
    for st in link.by_slot():
        lab = st.label

        def add(name, ok, reason=""):
            items.append(CheckItem(name, bool(ok), reason, st.sysid, lab))

        vl = link.vehicles.get(st.sysid)
        if vl is None:
            add("connected", False, "not heard on its connection (is it powered and on this link?)")
            continue
        age = st.link_age(now)
        add("connected", age <= x.link_timeout, f"last telemetry {age:.1f} s ago" if math.isfinite(age) else "no telemetry")
        add("GPS 3-D fix", st.gps_fix in GOOD_FIX, f"{st.gps_fix}, {st.satellites} satellites")
        add("home set", st.home is not None and st.health.get("home_position", False),
            "" if st.home else "no HOME_POSITION yet")
        add("EKF / health", all(st.health.get(k, False) for k in ("global_position", "local_position", "armable")),
            ", ".join(f"{k} {'ok' if v else 'NOT ok'}" for k, v in st.health.items()) or "no health report yet")
        add("vehicle frame", vl.frame is not None, "" if vl.frame else "EKF origin unknown")
        add("battery", st.battery_pct >= need, f"{st.battery_pct:.0f} %, mission needs {need:.0f} %")
        add("on the ground, disarmed", st.armed is False and st.landed in ("ON_GROUND", "UNKNOWN"),
            f"armed {st.armed}, {st.landed}")
        if st.enu is not None and st.slot < len(slots):
            d = float(np.hypot(*(st.enu[:2] - slots[st.slot][:2])))
            add("at its start slot", d <= x.start_slot_tolerance,
                f"{d:.1f} m from slot {st.slot} (limit {x.start_slot_tolerance:.1f} m)")
        else:
            add("at its start slot", False, "position unknown")
    return items


async def run_preflight(link: FleetLink, mp: MissionPlan, *, wait_s: float = 30.0) -> PreflightReport:
    """Configure failsafe parameters, then re-check the live state until all pass or ``wait_s`` ends."""
    await link.wait_discovered(min(wait_s, 10.0))
    await link.wait_telemetry(min(wait_s, 5.0))
    deadline = time.monotonic() + wait_s
    for sysid in sorted(link.vehicles):
        vl = link.vehicles[sysid]
        while vl.frame is None and time.monotonic() < deadline:
            if await vl.resolve_frame() is None:
                await asyncio.sleep(0.5)
    params = await configure_vehicles(link, mp) if link.vehicles else []
    while True:
        for vl in link.vehicles.values():
            if vl.frame is None:
                await vl.resolve_frame()
        items = check_states(link, mp)
        report = PreflightReport(items + params)
        if report.ok or time.monotonic() >= deadline:
            break
        await asyncio.sleep(0.5)
    return report
