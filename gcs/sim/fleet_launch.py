"""Where the fleet starts: the home of each vehicle below its start slot, and the vehicle
specs (sysid, home, GCS port, truth log) of a simulated or SITL fleet.  Used by the flight code
(``gcs.runs.mission_run``), the ``sitl`` and ``rehearse`` commands and the tests alike."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planning.mission import Mission
from sitl.fleet import VehicleSpec, free_udp_ports
from sitl.scene import Scene, SceneCamera, SceneSolid


def start_slot_homes(mission: Mission, count: int | None = None, *, mp=None) -> list[tuple[float, float, float, float]]:
    """Home (lat, lon, alt AMSL, heading deg) of each vehicle: the ground below its start slot.

    The slots are the planned trajectories' positions at mission time 0, so the take-off is the
    vertical climb the plan expects (``mp``: an existing :class:`MissionPlan`, else the mission is
    planned here).  Vehicles beyond the formation's size stand 5 m apart in a row behind the start."""
    from ..plan.mission_plan import plan_mission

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


def build_specs(homes, *, base_port: int | None = None, truth_dir: Path | None = None,
                images_dir: Path | None = None) -> list[VehicleSpec]:
    """A spec per home: its truth CSV ``truth_dir/truth-N.csv`` and, for a simulated vehicle,
    its camera's card ``images_dir/camera-N/`` (each None without the folder)."""
    ports = [base_port + i + 1 for i in range(len(homes))] if base_port else free_udp_ports(len(homes))
    specs = []
    for i, home in enumerate(homes):
        truth = str(truth_dir / f"truth-{i + 1}.csv") if truth_dir else None
        images = str(images_dir / f"camera-{i + 1}") if images_dir else None  # its GoPro's card (simulated)
        specs.append(VehicleSpec(sysid=i + 1, home=home, gcs_port=ports[i], slot=i, truth_log=truth, images=images))
    return specs


def scene_of(mission: Mission) -> Scene:
    """What the simulated cameras see (:mod:`sitl.scene`): the mission's site solids (ENU m) and
    its camera, images written at a tenth of the camera's size (a HERO4's 4000 x 3000 as 400 x 300)."""
    f, cam = mission.frame, mission.inspection.camera
    solids = tuple(SceneSolid(label=s.label, kind=s.kind, shape=s.shape, base=float(s.base), top=float(s.top),
                              centre=tuple(map(float, s.centre)) if s.centre is not None else None,
                              radius=float(s.radius),
                              footprint=tuple((float(x), float(y)) for x, y in s.polygon.exterior.coords[:-1])
                              if s.polygon is not None else ())
                   for s in mission.site().solids)
    px = (max(1, cam.image_width_px // 10), max(1, cam.image_height_px // 10))
    return Scene(origin=(f.lat0, f.lon0, f.alt0), solids=solids,
                 camera=SceneCamera(sensor_mm=(cam.sensor_width_mm, cam.sensor_height_mm),
                                    focal_mm=cam.focal_length_mm, image_px=px))
