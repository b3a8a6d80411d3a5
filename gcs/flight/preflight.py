"""Preflight: every reason not to fly, named, before anything is armed.

:func:`prove_fleet_return` proves the return from every point of the plan with the vehicles' own
climb, descent and landing speeds and batteries (:mod:`planning.return_proof`), choosing each
slot's RTL height and failsafe departure time; :func:`configure_vehicles` sets each vehicle's
failsafe parameters once (GCS system id, FS_GCS_ENABLE, FS_GCS_TIMEOUT and RTL_ALT as the proof
chose them, GUID_TIMEOUT, RTL_SPEED, under the firmware's own names) and reads them back, then
uploads the mission's fence (:mod:`planning.fence`) and reads it back; :func:`check_states` judges the live state (connection, GPS, home, EKF/health,
battery against the mission's need, distance to the start slot, on the ground and disarmed) and the
plan (feasible by the planning checker).  :func:`run_preflight` does both, re-checking the live
state until it passes or ``wait_s`` runs out (a cold ArduCopter needs ~40 s to be ready to arm).
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field

import numpy as np

from planning.fence import FencePlan, fence_for
from planning.positioning import fix_label
from planning.return_proof import ReturnParams, ReturnProof, choose_return

from ..link import fence_point
from ..link.autopilot import Autopilot, gimbal_reports_body_frame
from ..link.fleet_core import FleetCore
from ..link.vehicle_core import VehicleCore
from ..plan.mission_plan import MissionPlan
from ..tasks import with_timeout
from . import flight_time
from .brake_hover import hover_end, stacking
from .camera import PITCH_STEP_DEG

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


async def prove_fleet_return(link: FleetCore, mp: MissionPlan) -> tuple[ReturnProof, list[CheckItem]]:
    """Prove the return with the vehicles' own climb/descent/land speeds (the slowest of the fleet)
    and batteries, choosing which slot returns at which height and when (RTL_ALT, FS_GCS_TIMEOUT).

    Speeds that cannot be read are taken from the mission, and said so."""
    items: list[CheckItem] = []
    found: dict[str, list[float]] = {f: [] for f, _ in RETURN_PARAMS.values()}

    async def read(v: VehicleCore) -> None:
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
    proof = await _proven(mp, params, battery)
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


_PROOFS: list[tuple[object, tuple, ReturnProof]] = []  # (trajectories, inputs, proof): the last few proven
PROOFS_KEPT = 4


async def _proven(mp: MissionPlan, params: ReturnParams, battery: dict[int, float]) -> ReturnProof:
    """:func:`planning.return_proof.choose_return` for these inputs, computed aside (a thread), or
    the same proof again when this process proved exactly these inputs before, or when they are the
    plan's own (:meth:`gcs.plan.mission_plan.MissionPlan.plan_proof_answers`): it is a pure
    function of them, and a campaign's runs of one plan on one fleet ask it the same question
    (1.3 s of a fast flight's 5 s)."""
    if mp.plan_proof_answers(params, battery):
        return mp.return_proof  # the plan's own question (1.3 s of CPU saved in every flight process)
    inputs = (mp.mission.model_dump_json(), params, tuple(sorted(battery.items())))
    for traj, key, proof in _PROOFS:
        if traj is mp.trajectories and key == inputs:
            return proof
    proof = await asyncio.to_thread(choose_return, mp.trajectories, mp.mission, params, battery)
    _PROOFS.insert(0, (mp.trajectories, inputs, proof))
    del _PROOFS[PROOFS_KEPT:]
    return proof


def battery_need_pct(mp: MissionPlan) -> float:
    """Battery the mission needs at take-off (%): reserve + use per minute x (flight + return)."""
    x = mp.mission.execution
    minutes = (mp.trajectories.duration_s + 60.0) / 60.0  # + a minute for the return and landing
    return x.battery_reserve_pct + x.battery_use_pct_per_min * minutes


FENCE_VERTEX_TOL_DEG = 2e-7  # the firmware stores vertices as 1e-7 degree integers


def fence_matches(want, got: list[list[tuple[float, float]]], tol_deg: float = FENCE_VERTEX_TOL_DEG) -> str:
    """'' when the vehicle holds exactly the one inclusion polygon ``want`` (lat, lon degrees, in
    order, each within ``tol_deg``), else what differs."""
    if len(got) != 1:
        return f"holds {len(got)} inclusion polygons, not 1"
    have = got[0]
    if len(have) != len(want):
        return f"holds {len(have)} vertices, not {len(want)}"
    for i, (a, b) in enumerate(zip(want, have)):
        if abs(a[0] - b[0]) > tol_deg or abs(a[1] - b[1]) > tol_deg:
            return f"vertex {i} is {b[0]:.7f}, {b[1]:.7f}, not {a[0]:.7f}, {a[1]:.7f}"
    return ""


async def _set_verified(v: VehicleCore, key: str, value: float, required: bool) -> CheckItem:
    """Set one parameter if it differs, read it back; a named item either way."""
    label = v.state.label
    try:
        name, cur = await with_timeout(v.get_param(key), 8.0)
        refused = ""
        if not math.isclose(cur, value, rel_tol=1e-4, abs_tol=1e-3):
            try:
                await with_timeout(v.set_param(key, value), 5.0)
            except Exception as exc:  # noqa: BLE001 - a denied write times out in MAVSDK; read what it holds
                refused = f" (the write was not taken: {str(exc).split(';')[0] or type(exc).__name__})"
            name, cur = await with_timeout(v.get_param(key), 5.0)
        ok = math.isclose(cur, value, rel_tol=1e-4, abs_tol=1e-3)
        return CheckItem(f"param {name}", ok, f"is {cur:g}" + ("" if ok else f", mission needs {value:g}{refused}"),
                         v.sysid, label)
    except Exception as exc:  # noqa: BLE001 - reported as a named preflight failure
        why = str(exc) or type(exc).__name__
        if not required and v.generation == "solo":
            return CheckItem(f"param {key}", True, f"not on this firmware ({why}); its fixed default applies",
                             v.sysid, label)
        return CheckItem(f"param {key}", False, f"cannot set/read: {why}", v.sysid, label)


async def set_fence(v: VehicleCore, fence: FencePlan) -> list[CheckItem]:
    """Upload the inclusion polygon the way the vehicle's firmware and link take it (the mission
    protocol, or FENCE_POINT: :meth:`gcs.link.autopilot.Autopilot.fence_protocol`), read it back, then
    set FENCE_* (FENCE_ENABLE last) and read them back.  A polygon the vehicle does not hold
    leaves the fence disabled, and says so."""
    label = v.state.label
    via, how = (v.state.autopilot or Autopilot()).fence_protocol(v.mavlink1)
    if via is None:
        why = (f"cannot go up: {how}, or set execution.fence.enabled: false in the mission to fly without the "
               "on-board fence")
    else:
        v.fence_via = via
        want, tol = fence.polygon_geo, FENCE_VERTEX_TOL_DEG
        if via == "fence_point":
            want, tol = fence_point.as_sent(want), fence_point.float32_tolerance_deg(want)
        try:
            await v.upload_fence(fence.polygon_geo)
            why = fence_matches(want, await v.download_fence(), tol)
        except Exception as exc:  # noqa: BLE001 - MAVSDK GeofenceError / timeout: a named refusal
            why = f"not accepted ({how}): {v.fleet.error_text(exc)}"
    items = [CheckItem("fence polygon", not why, why or f"{len(fence.polygon_geo)} vertices uploaded and read back "
                       f"by {how} ({fence.margin_m:g} m inside the workspace)", v.sysid, label)]
    for key, value in fence.params():
        if key == "FENCE_ENABLE" and why:
            items.append(CheckItem("param FENCE_ENABLE", False, "not set: the vehicle does not hold the fence polygon",
                                   v.sysid, label))
            continue
        items.append(await _set_verified(v, key, value, True))
    ok = all(i.ok for i in items)
    v.fleet.event("fence", sysid=v.sysid, ok=ok, fence=fence.describe(),
                  failures=[f"{i.name}: {i.reason}" for i in items if not i.ok])
    return items


async def set_signing(v: VehicleCore) -> CheckItem:
    """Install the vehicle's signing key (gcs.link.link_adapter) before anything else is set, so every
    later write and command goes signed; amber on a MAVLink 1 link, which cannot sign."""
    from ..link.signing_keys import fingerprint

    label, fp = v.state.label, fingerprint(v.cfg.signing_key)
    if v.mavlink1:
        return CheckItem("signing", True, f"WARNING: flown unsigned: its link is MAVLink 1, which cannot sign (key "
                         f"{fp} not installed); anyone on its network can command it", v.sysid, label)
    if await v.install_signing():
        v.fleet.event("signing", sysid=v.sysid, vehicle=v.cfg.name, ok=True, key=fp)
        return CheckItem("signing", True, f"key {fp} installed (SETUP_SIGNING); the vehicle signs its frames, and "
                         "unsigned or wrongly signed packets on its link are dropped", v.sysid, label)
    v.fleet.event("signing", sysid=v.sysid, vehicle=v.cfg.name, ok=False, key=fp)
    return CheckItem("signing", False, f"SETUP_SIGNING sent, but the vehicle does not sign its frames with key {fp} (it "
                     "may hold another key, be armed, or not keep keys)", v.sysid, label)


async def camera_items(v: VehicleCore, mp: MissionPlan) -> list[CheckItem]:
    """The vehicle's camera, and its gimbal where its pictures need a pitch, when the capture plan
    has pictures for its slot: refused by name when the firmware has no camera backend configured
    (it would accept every trigger and take no picture) or no mount for pictures that look down."""
    shots = mp.capture.for_uav(v.cfg.slot + 1) if mp.capture is not None else []
    if not shots:
        return []
    need = f"the plan has {len(shots)} pictures for it"
    items = []
    try:
        name, kind = await v.get_param("camera_type")
        ok = kind > 0
        items.append(CheckItem("camera", ok, f"{name} {kind:g}" + ("" if ok else f": no camera configured, and {need}"),
                               v.sysid, v.state.label))
    except RuntimeError:
        items.append(CheckItem("camera", False, f"no camera parameter readable (CAM1_TYPE, CAM_TRIGG_TYPE), and {need}",
                               v.sysid, v.state.label))
    lowest = min(s.pitch_deg for s in shots)
    pitched = lowest < -PITCH_STEP_DEG
    try:
        name, kind = await v.get_param("mount_type")
        v.state.gimbal_body_frame = gimbal_reports_body_frame(name, kind)
        ok = kind > 0 or not pitched
        why = (f"{name} {kind:g}" if kind > 0 else
               f"{name} 0: no gimbal" + (f", and its pictures look down to {lowest:.0f} deg" if pitched
                                         else " (its pictures are all level)"))
        items.append(CheckItem("gimbal", ok, why, v.sysid, v.state.label))
        if kind > 0:
            items.append(await gimbal_answer_item(v, shots[0].pitch_deg))
    except RuntimeError:
        items.append(CheckItem("gimbal", not pitched, "no mount parameter readable (MNT1_TYPE, MNT_TYPE)"
                               + (f", and its pictures look down to {lowest:.0f} deg" if pitched else ""),
                               v.sysid, v.state.label))
    return items


GIMBAL_TEST_PITCH_DEG = -30.0  # deg: preflight points each gimbal here and reads its report back
GIMBAL_ANSWER_S = 4.0          # s it may take to report the test pitch
GIMBAL_TOLERANCE_DEG = 3.0     # deg: a reported pitch this close to the asked one is there


async def gimbal_answer_item(v: VehicleCore, first_pitch_deg: float) -> CheckItem:
    """Point the gimbal at :data:`GIMBAL_TEST_PITCH_DEG` (MAV_CMD_DO_MOUNT_CONTROL, as in flight)
    and read its reported pitch back (MOUNT_STATUS on 3.x / OpenSolo 4.0, GIMBAL_DEVICE_ATTITUDE_STATUS
    on 4.3+); then point it at its first picture's pitch.  Refused when it reports and does not get
    there (a stuck or unpowered gimbal); passed with a note when the firmware reports nothing
    (the pitch cannot be confirmed, in flight either)."""
    from .camera import DO_MOUNT_CONTROL, MOUNT_MODE_MAVLINK_TARGETING

    st = v.state
    asked = GIMBAL_TEST_PITCH_DEG
    try:
        await with_timeout(v.command_long(DO_MOUNT_CONTROL, asked, 0.0, 0.0, 0.0, 0.0, 0.0,
                                          float(MOUNT_MODE_MAVLINK_TARGETING)), 3.0)
        sent = flight_time.now()
        deadline = sent + GIMBAL_ANSWER_S
        while flight_time.now() < deadline:
            if st.last_gimbal > sent and abs(st.gimbal_pitch_deg - asked) <= GIMBAL_TOLERANCE_DEG:
                break
            await asyncio.sleep(0.1)
        await with_timeout(v.command_long(DO_MOUNT_CONTROL, first_pitch_deg, 0.0, 0.0, 0.0, 0.0, 0.0,
                                          float(MOUNT_MODE_MAVLINK_TARGETING)), 3.0)
    except Exception as exc:  # noqa: BLE001 - said in the item
        return CheckItem("gimbal answers", False, f"DO_MOUNT_CONTROL could not be sent ({exc or type(exc).__name__})",
                         v.sysid, st.label)
    if st.last_gimbal <= sent:
        return CheckItem("gimbal answers", True, f"asked {asked:.0f} deg; its pitch is not reported (neither "
                         "MOUNT_STATUS nor GIMBAL_DEVICE_ATTITUDE_STATUS): pointing cannot be confirmed",
                         v.sysid, st.label)
    got = st.gimbal_pitch_deg
    ok = abs(got - asked) <= GIMBAL_TOLERANCE_DEG
    return CheckItem("gimbal answers", ok, f"asked {asked:.0f} deg, reports {got:.1f} deg"
                     + ("" if ok else f" after {GIMBAL_ANSWER_S:.0f} s: it does not point where asked"), v.sysid, st.label)


async def brake_hover_item(v: VehicleCore, mp: MissionPlan, proof: ReturnProof) -> CheckItem:
    """What the vehicle does if the GCS dies in a brake window (:mod:`gcs.flight.brake_hover`): red when
    its own low-battery failsafe would then climb it into the overhead."""
    actions = []
    for key in ("BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT"):
        try:
            actions.append(int((await with_timeout(v.get_param(key), 8.0))[1]))
        except Exception:  # noqa: BLE001 - said as "not readable" in the item
            actions.append(None)
    x = mp.mission.execution
    by_slot = {o.cfg.slot: o.state.label for o in v.fleet.vehicles.values()}
    above, below = stacking(proof.hover_stacked, v.cfg.slot, lambda s: by_slot.get(s, f"UAV{s + 1}"))
    end = hover_end(v.sysid, v.state.label, proof.brake_windows, float(mp.trajectories.t[0]), v.state.battery_pct,
                    x.battery_use_pct_per_min, x.battery_critical_pct, *actions, above=above, below=below)
    v.fleet.event("brake_hover", sysid=v.sysid, vehicle=v.state.label, minutes=round(end.minutes, 1),
                  battery_at_window_pct=round(end.battery_at_window_pct, 1), low_action=end.low_action,
                  critical_action=end.critical_action, windows_s=[list(w) for w in end.windows],
                  above=list(above), below=list(below))
    return CheckItem("GCS lost under the deck", not end.refused, end.describe(), v.sysid, v.state.label)


async def configure_vehicles(link: FleetCore, mp: MissionPlan, proof: ReturnProof | None = None) -> list[CheckItem]:
    """Set and verify each vehicle's GCS id, failsafe and return parameters (all vehicles at once):
    RTL_ALT and FS_GCS_TIMEOUT per slot as the return proof chose them; then its fence, when the
    mission sets one (:func:`set_fence`)."""
    x = mp.mission.execution
    gcs = link.config.gcs_sysid
    proof = proof or mp.return_proof
    fence = fence_for(mp.mission)

    async def one(v: VehicleCore) -> list[CheckItem]:
        slot = v.cfg.slot
        ap = await v.read_autopilot()
        lacks = ap.missing()
        link_v = "MAVLink 1" if v.mavlink1 else "MAVLink 2"
        items = [CheckItem("autopilot", not lacks,
                           f"{ap.describe()}; {link_v} link" + (f"; lacks {', '.join(lacks)}, which the flight's GUIDED "
                                                               "setpoints need" if lacks else ""), v.sysid, v.state.label)]
        v.fleet.event("autopilot", sysid=v.sysid, vehicle=v.cfg.name, **ap.summary(), link_mavlink=1 if v.mavlink1 else 2)
        if v.cfg.signing_key is not None:
            items.append(await set_signing(v))
        want = [("gcs_sysid", gcs, True), ("FS_GCS_ENABLE", x.fs_gcs_enable, True),
                ("FS_GCS_TIMEOUT", proof.fs_gcs_timeouts[slot], False), ("GUID_TIMEOUT", x.guid_timeout, False),
                ("RTL_ALT", proof.heights[slot] * 100.0, True), ("RTL_SPEED", x.return_speed * 100.0, False)]
        items += [await _set_verified(v, key, value, required) for key, value, required in want]
        if proof.brake_windows:
            items.append(await brake_hover_item(v, mp, proof))
        if fence is not None:
            items += await set_fence(v, fence)
        items += await camera_items(v, mp)
        return items

    vehicles = [link.vehicles[s] for s in sorted(link.vehicles)]
    results = await asyncio.gather(*(one(v) for v in vehicles))
    return [i for r in results for i in r]


def check_states(link: FleetCore, mp: MissionPlan) -> list[CheckItem]:
    """Judge the live state of every vehicle and the plan; no I/O."""
    x = mp.mission.execution
    items = [CheckItem("plan feasible", mp.feasible,
                       "" if mp.feasible else "; ".join(mp.reasons[:5]) + (" ..." if len(mp.reasons) > 5 else ""))]
    slots = mp.trajectories.start_slots()
    need = battery_need_pct(mp)
    now = flight_time.now()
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
        down = st.armed is False and st.landed in ("ON_GROUND", "UNKNOWN")
        arming = {True: "armed", False: "disarmed", None: "arming state not reported"}[st.armed]
        add("on the ground, disarmed", down, f"{arming}, {st.landed.lower().replace('_', ' ')}"
            + ("" if down else ": its pilot must land and disarm it before the mission starts"))
        if st.enu is not None and st.slot < len(slots):
            d = float(np.hypot(*(st.enu[:2] - slots[st.slot][:2])))
            add("at its start slot", d <= x.start_slot_tolerance,
                f"{d:.1f} m from slot {st.slot} (limit {x.start_slot_tolerance:.1f} m)")
        else:
            add("at its start slot", False, "position unknown")
    return items


class PositioningWatch:
    """Each vehicle's fix, h_acc and EKF test ratio over the last ``sample_s`` seconds: preflight
    passes a vehicle only once its positioning has met the plan's need for that whole window."""

    def __init__(self, mp: MissionPlan):
        self.need = mp.positioning
        p = mp.mission.execution.positioning
        self.sample_s, self.max_ekf, self.max_age = p.sample_s, p.max_ekf_variance, p.max_corrections_age
        self.samples: dict[int, list[tuple[float, int, float, float, bool]]] = {}

    def sample(self, link: FleetCore, now: float) -> None:
        for st in link.states.values():
            if now - st.last_gps <= 1.5:
                buf = self.samples.setdefault(st.sysid, [])
                buf.append((now, st.fix_type, st.h_acc, st.ekf_pos_var, st.h_acc_assumed))
                del buf[: max(0, len(buf) - 400)]

    def items(self, link: FleetCore, now: float, corrections=None) -> list[CheckItem]:
        need = self.need
        out = []
        rows: list[bool] = []
        lacking: list[str] = []
        for st in link.by_slot():
            window = [x for x in self.samples.get(st.sysid, []) if now - x[0] <= self.sample_s]
            span = window[-1][0] - window[0][0] if len(window) > 1 else 0.0
            if not window:
                rows.append(False)
                lacking.append(st.label)
                out.append(CheckItem("positioning", False, "no GPS_RAW_INT report", st.sysid, st.label))
                continue
            worst_fix = min(w[1] for w in window)
            worst_h = max((w[2] for w in window), key=lambda h: h if math.isfinite(h) else math.inf)
            worst_ekf = max((w[3] for w in window if math.isfinite(w[3])), default=math.nan)
            if any(w[4] for w in window):  # over MAVLink 1 GPS_RAW_INT has no h_acc: judged, and said so
                h_text = (f"h_acc not reported (MAVLink 1 link has no h_acc): judged from its fix as "
                          f"{worst_h:.2f} m" if math.isfinite(worst_h) else "h_acc not reported and no fix to judge it by")
            else:
                h_text = f"h_acc up to {worst_h:.2f} m"
            measured = f"measured {fix_label(worst_fix)}, {h_text}, EKF test ratio {worst_ekf:.2f} over {span:.1f} s"
            ok = (need.flyable and span >= self.sample_s - 0.6 and worst_fix >= need.fix_level
                  and worst_h <= need.max_h_acc and not worst_ekf > self.max_ekf)
            rows.append(ok)
            if not ok:
                lacking.append(st.label)
            out.append(CheckItem("positioning", ok, f"{measured}; the plan needs {need.describe()}", st.sysid,
                                 st.label))
        if need.fix_level >= 5:
            if corrections is None:
                # vehicles that hold the fix already have corrections of their own (or, like
                # ArduPilot SITL, report RTK without any); the others need a source from here
                ok = bool(rows) and all(rows)
                out.append(CheckItem("RTK corrections", ok, "none from this GCS; the vehicles report the fix the "
                                     "plan needs without them" if ok else f"{', '.join(lacking)}: not the fix the plan "
                                     "needs, and no corrections source (give --rtk SOURCE or rtk: in the fleet file)"))
            else:
                age = corrections.stats.age(now)
                st = corrections.stats
                out.append(CheckItem("RTK corrections", age <= self.max_age,
                                     f"{corrections.source.text}: last frame {age:.1f} s ago, {st.rate(now):.0f} B/s, "
                                     f"base station {st.station_id}, {st.frames_bad} bad frames"
                                     if age != float("inf") else f"{corrections.source.text}: no frame yet"))
        return out


async def run_preflight(link: FleetCore, mp: MissionPlan, *, wait_s: float = 30.0,
                        corrections=None) -> PreflightReport:
    """Configure failsafe parameters, then re-check the live state until all of it passes or
    ``wait_s`` ends; a refusal of what is settled once (the return proof, a parameter not taken,
    the camera, the gimbal) comes as soon as the live state passes, not at the deadline.
    ``corrections`` is the RTK corrections feed when the fleet has one."""
    watch = PositioningWatch(mp)

    async def sample() -> None:  # the accuracy window fills while the rest of preflight runs
        while True:
            watch.sample(link, flight_time.now())
            await asyncio.sleep(0.25)

    sampler = asyncio.get_running_loop().create_task(sample(), name="positioning-sampler")
    try:
        return await _preflight(link, mp, wait_s, corrections, watch)
    finally:
        sampler.cancel()


async def _preflight(link: FleetCore, mp: MissionPlan, wait_s: float, corrections, watch) -> PreflightReport:
    await link.wait_discovered(min(wait_s, 10.0))
    await link.wait_telemetry(min(wait_s, 5.0))
    deadline = flight_time.now() + wait_s
    for sysid in sorted(link.vehicles):
        vl = link.vehicles[sysid]
        while vl.frame is None and flight_time.now() < deadline:
            if await vl.resolve_frame() is None:
                await asyncio.sleep(0.5)
    proof, proof_items = await prove_fleet_return(link, mp) if link.vehicles else (mp.return_proof, [])
    params = await configure_vehicles(link, mp, proof) if link.vehicles else []
    while True:
        for vl in link.vehicles.values():
            if vl.frame is None:
                await vl.resolve_frame()
        now = flight_time.now()
        watch.sample(link, now)
        items = check_states(link, mp) + watch.items(link, now, corrections)
        report = PreflightReport(items + proof_items + params, proof)
        # the proof and the parameters are settled once: when only they fail, waiting changes nothing
        if all(i.ok for i in items) or flight_time.now() >= deadline:
            break
        await asyncio.sleep(0.5)
    return report
