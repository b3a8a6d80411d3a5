"""Where the fleet starts: the home of each vehicle below its start slot, and the vehicle
specs (sysid, home, GCS port, truth log) of a simulated or SITL fleet.  Used by the flight code
(``gcs.mission_run``), the ``sitl`` and ``rehearse`` commands and the tests alike."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planning.mission import Mission
from sitl.fleet import VehicleSpec, free_udp_ports


def start_slot_homes(mission: Mission, count: int | None = None, *, mp=None) -> list[tuple[float, float, float, float]]:
    """Home (lat, lon, alt AMSL, heading deg) of each vehicle: the ground below its start slot.

    The slots are the planned trajectories' positions at mission time 0, so the take-off is the
    vertical climb the plan expects (``mp``: an existing :class:`MissionPlan`, else the mission is
    planned here).  Vehicles beyond the formation's size stand 5 m apart in a row behind the start."""
    from .mission_plan import plan_mission

    mp = mp or plan_mission(mission)
    tr = mp.trajectories
    i0 = tr.start_index
    slots = tr.start_slots()
    xy = [slots[n, :2] for n in range(tr.n_uavs)]
    count = count or tr.n_uavs
    for k in range(tr.n_uavs, count):
        xy.append(slots[0, :2] + np.array([5.0 * (k - tr.n_uavs + 1), -8.0]))
    d = tr.pos[0, min(i0 + 20, tr.t.size - 1), :2] - tr.pos[0, i0, :2]
    heading = float(np.degrees(np.arctan2(d[0], d[1])) % 360)
    f = mission.frame
    homes = []
    for p in xy[:count]:
        lat, lon, alt = f.to_geodetic(p[0], p[1], 0.0)
        homes.append((float(lat), float(lon), float(alt), heading))
    return homes


def build_specs(homes, *, base_port: int | None = None, truth_dir: Path | None = None) -> list[VehicleSpec]:
    ports = [base_port + i + 1 for i in range(len(homes))] if base_port else free_udp_ports(len(homes))
    specs = []
    for i, home in enumerate(homes):
        truth = str(truth_dir / f"truth-{i + 1}.csv") if truth_dir else None
        specs.append(VehicleSpec(sysid=i + 1, home=home, gcs_port=ports[i], slot=i, truth_log=truth))
    return specs
