"""Preflight: every reason not to fly, named, before anything is armed.

:func:`prove_fleet_return` proves the return from every point of the plan with the vehicles' own
climb, descent and landing speeds and batteries (:mod:`planning.return_proof`), choosing each
slot's RTL height and failsafe departure time; :func:`configure_vehicles` sets each vehicle's
failsafe parameters once (GCS system id, FS_GCS_ENABLE, FS_GCS_TIMEOUT and RTL_ALT as the proof
chose them, GUID_TIMEOUT, RTL_SPEED, under the firmware's own names) and reads them back; :func:`check_states` judges the live state (connection, GPS, home, EKF/health,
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

from planning.return_proof import ReturnParams, ReturnProof, choose_return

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
    return_proof: ReturnProof | None = None  # proven with the vehicles' own speeds and batteries

    @property
    def ok(self) -> bool:
        return bool(self.items) and all(i.ok for i in self.items)

    @property
    def failures(self) -> list[CheckItem]:
        return [i for i in self.items if not i.ok]

    def to_list(self) -> list[dict]:
        return [{"name": i.name, "ok": i.ok, "reason": i.reason, "sysid": i.sysid, "vehicle": i.vehicle}
                for i in self.items]


# what the return proof needs to know of each vehicle: logical key -> (ReturnParams field, scale to m/s)
RETURN_PARAMS = {"WPNAV_SPEED_UP": ("climb", 0.01), "WPNAV_SPEED_DN": ("descent", 0.01), "LAND_SPEED": ("land", 0.01),
                 "WPNAV_ACCEL": ("brake_accel", 0.01), "PSC_JERK_XY": ("brake_jerk", 1.0)}


async def prove_fleet_return(link: FleetLink, mp: MissionPlan) -> tuple[ReturnProof, list[CheckItem]]:
    """Prove the return with the vehicles' own climb/descent/land speeds (the slowest of the fleet)
    and batteries, choosing which slot returns at which height and when (RTL_ALT, FS_GCS_TIMEOUT).

    Speeds that cannot be read are taken from the mission, and said so."""
    items: list[CheckItem] = []
    found: dict[str, list[float]] = {f: [] for f, _ in RETURN_PARAMS.values()}

    async def read(v: VehicleLink) -> None:
        for key, (field_name, scale) in RETURN_PARAMS.items():
            try:
                _, value = await with_timeout(v.get_param(key), 5.0)
            except Exception as exc:  # noqa: BLE001 - the mission's value is assumed, and said
                items.append(CheckItem(f"param {key}", True, f"not readable ({exc}); the mission's value is assumed",
                                       v.sysid, v.state.label))
                continue
            if value > 0:
                found[field_name].append(value * scale)
            if key == "LAND_SPEED":
                v.state.land_speed_mps = value * scale

    await asyncio.gather(*(read(link.vehicles[s]) for s in sorted(link.vehicles)))
    speeds = {f: min(vals) for f, vals in found.items() if vals}
    params = ReturnParams.from_mission(mp.mission, **speeds)
    battery = {st.slot: st.battery_pct for st in link.states.values() if math.isfinite(st.battery_pct)}
    proof = await asyncio.to_thread(choose_return, mp.trajectories, mp.mission, params, battery)
    pair = proof.worst_pair
    figures = (f"worst pair {proof.worst_pair_m:.2f} m (limit {proof.pair_limit_m:.2f} m), worst obstacle clearance "
               f"{proof.worst_clearance_m:.2f} m (limit {proof.obstacle_limit_m:.2f} m) over {proof.abort_points} "
               f"abort points; RTL heights {', '.join(f'{h:g}' for h in proof.heights)} m by slot")
    if proof.feasible:
        items.append(CheckItem("return proven", True, figures))
    else:
        items.append(CheckItem("return proven", False, "; ".join(proof.violations[:3]) + f" ({figures})"))
    if pair:
        items[-1].reason += (f"; worst pair: UAV{pair['uavs'][0]} & UAV{pair['uavs'][1]}, {pair['scenario']} at "
                             f"t {pair['t_abort']:.1f} s")
    if proof.warnings:
        items.append(CheckItem("return with one link lost", True,
                               f"WARNING, {len(proof.warnings)} risk(s): " + "; ".join(proof.warnings[:2])))
    return proof, items


def battery_need_pct(mp: MissionPlan) -> float:
    """Battery the mission needs at take-off (%): reserve + use per minute x (flight + return)."""
    x = mp.mission.execution
    minutes = (mp.trajectories.duration_s + 60.0) / 60.0  # + a minute for the return and landing
    return x.battery_reserve_pct + x.battery_use_pct_per_min * minutes


async def configure_vehicles(link: FleetLink, mp: MissionPlan, proof: ReturnProof | None = None) -> list[CheckItem]:
    """Set and verify each vehicle's GCS id, failsafe and return parameters (all vehicles at once):
    RTL_ALT and FS_GCS_TIMEOUT per slot as the return proof chose them."""
    x = mp.mission.execution
    gcs = link.config.gcs_sysid
    proof = proof or mp.return_proof

    async def one(v: VehicleLink) -> list[CheckItem]:
        slot = v.cfg.slot
        want = [("gcs_sysid", gcs, True), ("FS_GCS_ENABLE", x.fs_gcs_enable, True),
                ("FS_GCS_TIMEOUT", proof.fs_gcs_timeouts[slot], False), ("GUID_TIMEOUT", x.guid_timeout, False),
                ("RTL_ALT", proof.heights[slot] * 100.0, True), ("RTL_SPEED", x.return_speed * 100.0, False)]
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
    proof, proof_items = await prove_fleet_return(link, mp) if link.vehicles else (mp.return_proof, [])
    params = await configure_vehicles(link, mp, proof) if link.vehicles else []
    while True:
        for vl in link.vehicles.values():
            if vl.frame is None:
                await vl.resolve_frame()
        items = check_states(link, mp)
        report = PreflightReport(items + proof_items + params, proof)
        if report.ok or time.monotonic() >= deadline:
            break
        await asyncio.sleep(0.5)
    return report
