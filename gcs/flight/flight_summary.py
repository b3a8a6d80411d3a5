"""What a flight's ``summary.json`` holds: the outcome and abort, the figures the safety monitor
and the stream kept, t1–t4 as planned and as flown, the return, positioning, preflight, fence,
overhead failsafe and every vehicle's link and firmware."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..link.fleet_core import FleetCore
    from .executor import MissionExecutor


def link_summary(link: "FleetCore") -> dict:
    """Per vehicle (GCS id): who it is on its own wire (name, system id, URL, interface, MAVLink
    version configured and heard), its link's health (gcs.link.link_adapter), how late its positions
    arrived (gcs.link.sample_clock) and its firmware (AUTOPILOT_VERSION: gcs.link.autopilot)."""
    health = link.link_health()
    out = {}
    for v in link.config.vehicles:
        st = link.states[v.sysid]
        ap = st.autopilot
        out[str(v.sysid)] = {"name": v.name, "label": v.label, "wire_sysid": v.wire_sysid, "url": v.url,
                             "interface": v.interface, "mavlink": v.mavlink_version, **health.get(v.name, {}),
                             "position_delay": st.sample_clock.delay_summary(),
                             "autopilot": ap.summary() if ap is not None else None}
    return out


def flight_summary(ex: "MissionExecutor") -> dict:
    """The executor's flight so far, as ``summary.json`` holds it (metres, seconds, ms)."""
    m = ex.monitor
    crashes = ex.endings.crashes
    outcome = ex.outcome
    if crashes and outcome == "completed":
        outcome = "crashed"  # the mission's clock ran out, but not every vehicle came home whole
    prov = ex.mp.provenance
    guard, stream, rec = ex.home.guard, ex.stream, ex.recorder
    return {
        "mission": ex.mission.name,
        "plan_digest": prov.digest if prov is not None else None,
        "plan": prov.to_dict() if prov is not None else None,
        "outcome": outcome,
        "crashed": {str(s): td.to_dict() for s, td in crashes.items()},
        "abort_reason": ex.abort_reason,
        "abort_rule": ex.abort_rule,
        "abort_vehicles": ex.abort_vehicles,
        "abort_latency_ms": ex.abort_latency_ms,
        "photos": ex.camera.summary(),
        "min_separation_m": m.min_separation if math.isfinite(m.min_separation) else None,
        "max_pair_distance_m": m.max_pair_distance,
        "max_tracking_error_m": m.max_tracking_error,
        "transitions": [r.to_dict() for r in ex.transitions],
        **stream.figures(),
        "setpoint_ticks": len(stream.tick_times),
        "setpoint_ticks_skipped": stream.ticks_skipped,
        "mission_clock_s": ex.clock,
        "mission_elapsed_s": ex.mission_elapsed,
        "behind_plan_s": ex.mclock.lag_s,
        "stalled_s": round(ex.mclock.stalled_s, 3),
        "gate_waits": ex.gate_waits,
        "return_min_separation_m": guard.min_separation if math.isfinite(guard.min_separation) else None,
        "return_guard_actions": guard.actions,
        "return_proof": ex.return_proof.to_dict(),
        "vehicles": {str(s): r for s, r in ex.endings.results.items()},
        "left_armed": {str(s): r for s, r in ex.endings.left_armed.items()},
        "left_armed_with_pilot": {str(s): r for s, r in ex.endings.left_armed_with_pilot.items()},
        "positioning": {
            "need": ex.positioning_need.to_dict(),
            "vehicles": {str(s): {"fix_types_seen": sorted(rec.fixes_seen.get(s, ())),
                                  "worst_h_acc_m": (round(rec.worst_h_acc[s], 3) if s in rec.worst_h_acc else None),
                                  "fix_type": st.fix_type, "h_acc_m": st.h_acc if math.isfinite(st.h_acc) else None,
                                  "h_acc_judged_from_fix": st.h_acc_assumed}
                         for s, st in sorted(ex.link.states.items())},
            "holds": m.positioning_events,
            "corrections": ex.corrections.stats.to_dict() if ex.corrections is not None else None},
        "preflight": ex.preflight_report.to_list() if ex.preflight_report else [],
        "fence": ex.fence.summary(),
        "overhead_failsafe": ex.overhead.summary(),
        "links": link_summary(ex.link),
    }
