"""Mission model: a typed, validating view of ``missions/*.yaml``.

Units throughout: metres, seconds, metres per second, degrees for latitude/longitude only.
Positions in the mission are in the site's local ENU frame (east, north, up; ``up`` is height
above the ENU origin, i.e. above ground on a flat site) unless given as ``lat``/``lon``.

:func:`load_mission` is the only file I/O in :mod:`planning`.  Every problem is reported as a
:class:`MissionError` whose ``problems`` each name the YAML field, the value and the rule broken.
"""

from __future__ import annotations

import itertools
import math
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .fence import fence_problems
from .frames import LocalFrame
from .geojson import site_from_geojson
from .inspection import InspectTarget, Inspection, as_targets
from .problems import MissionError, MissionProblem
from .site import SiteGeometry, cylinder, polygon_solid

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Label = Annotated[str, Field(min_length=1, max_length=32)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GeoPoint(_Model):
    """A geodetic point: latitude and longitude in degrees, optional altitude in metres."""

    lat: Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)]
    lon: Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False)]
    alt: Finite = 0.0


class Workspace(_Model):
    """The flight area: a geodetic rectangle (two opposite corners) and the ENU origin."""

    corners: tuple[GeoPoint, GeoPoint]
    origin: GeoPoint | None = Field(
        default=None, description="ENU origin; default: the south-west corner at altitude 0"
    )

    @property
    def frame(self) -> LocalFrame:
        if self.origin is not None:
            return LocalFrame(self.origin.lat, self.origin.lon, self.origin.alt)
        lat = min(c.lat for c in self.corners)
        lon = min(c.lon for c in self.corners)
        return LocalFrame(lat, lon, 0.0)

    def bounds_enu(self) -> tuple[float, float, float, float]:
        """(east_min, east_max, north_min, north_max) of the rectangle in the ENU frame, metres."""
        f = self.frame
        e, n, _ = f.to_enu([c.lat for c in self.corners], [c.lon for c in self.corners])
        return float(min(e)), float(max(e)), float(min(n)), float(max(n))


class HorizontalPoint(_Model):
    """A horizontal position, either ``east``/``north`` (m, ENU) or ``lat``/``lon`` (deg)."""

    east: Finite | None = None
    north: Finite | None = None
    lat: Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)] | None = None
    lon: Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False)] | None = None

    @model_validator(mode="after")
    def _one_form(self):
        enu = self.east is not None and self.north is not None
        geo = self.lat is not None and self.lon is not None
        partial = [k for k in ("east", "north", "lat", "lon") if getattr(self, k) is not None]
        if enu == geo or len(partial) != 2:
            raise ValueError("give exactly east+north (metres, ENU) or lat+lon (degrees)")
        return self


class Obstacle(HorizontalPoint):
    """A vertical cylinder standing on the ground: centre, radius (m) and height (m)."""

    label: Label
    kind: Literal["pier", "pole", "light_pole", "power_pole", "tree", "other"]
    radius: Positive
    height: Positive


StructureKind = Literal["deck", "wall", "pier", "building", "roof", "other"]


class Structure(_Model):
    """A polygonal solid: a ``prism`` standing from ``base`` (default 0, the ground) to ``top``
    (walls, box piers, buildings), or an overhead ``slab`` from ``base`` > 0 to ``top`` (a bridge
    deck: the flight may pass under it).  Footprint vertices are ENU metres or lat/lon degrees,
    in order around the outline (either way round); heights are metres above the ENU origin."""

    label: Label
    kind: StructureKind = "other"
    shape: Literal["prism", "slab"]
    footprint: list[HorizontalPoint] = Field(min_length=3, max_length=256)
    base: NonNeg = 0.0
    top: Positive

    @model_validator(mode="after")
    def _heights(self):
        if self.top <= self.base:
            raise ValueError(f"top ({self.top} m) must be above base ({self.base} m)")
        if self.shape == "slab" and self.base <= 0.0:
            raise ValueError("a slab is overhead: its base must be above the ground (a solid standing on "
                             "the ground is a prism)")
        return self


class Point3(HorizontalPoint):
    """A 3-D point: horizontal position plus ``up`` (m above the ENU origin)."""

    up: Finite


class Constraints(_Model):
    """Flight constraints (metres, m/s, m/s^2)."""

    z_min: Positive = 7.0
    z_max: Positive = 15.0
    r_q: Positive = Field(0.5, description="safe radius of one UAV")
    d_com: Positive = Field(30.0, description="communication range between UAVs")
    formation_safe_radius: Positive | None = Field(
        None, description="safe radius of the formation; default r_F + r_Q"
    )
    ground_speed: Positive = 3.0
    max_speed: Positive = 5.0
    max_accel: Positive = 2.5
    separation_margin: NonNeg = Field(
        1.0, description="spacing kept beyond 2 r_Q when shapes are designed"
    )
    planning_margin: NonNeg = Field(
        0.25, description="margin added to every safe radius and altitude limit while planning"
    )
    speed_ramp_s: Positive = Field(4.0, description="time to accelerate 0 -> ground speed")

    @property
    def ramp_accel(self) -> float:
        """The path acceleration the formation speeds up and slows down at (m/s^2): ground
        speed over speed_ramp_s (the time law's A, and J_T's braking term)."""
        return self.ground_speed / self.speed_ramp_s


class Formation(_Model):
    """Nominal offsets Delta T_n of each UAV from the centroid, formation frame (m).

    Formation frame: x to the right of the direction of travel, y along it, z up.
    """

    offsets: list[tuple[Finite, Finite, Finite]] = Field(
        default_factory=lambda: [(0.0, 2.0, 0.0), (-2.0, -1.0, 0.0), (2.0, -1.0, 0.0)],
        min_length=2,
        max_length=64,
    )


class ShapeKind(str, Enum):
    alignment = "alignment"
    rotation = "rotation"
    shrink = "shrink"
    auto = "auto"


class Gap(_Model):
    """A passage between two obstacles that the formation flies through, reshaped."""

    between: tuple[Label, Label]
    shape: ShapeKind = ShapeKind.auto
    inspect: list[InspectTarget] = Field(
        default_factory=list,
        description="surfaces photographed while the formation passes the gap (a label, or a surface with "
                    "its band); the standoff is checked while the shape is held",
    )
    approach_distance: Positive | None = Field(None, description="this gap's t1 waypoint before its IWP (m); "
                                                                 "default: reconfiguration.approach_distance")
    departure_distance: Positive | None = Field(None, description="this gap's t4 waypoint after its IWP (m); "
                                                                  "default: reconfiguration.departure_distance")
    heading_deg: Annotated[float, Field(ge=0, lt=360)] | None = Field(
        None, description="compass direction of travel through the gap (0 north, 90 east); default: the way "
                          "from the previous gap (or the start) to the next (or the goal)")

    @field_validator("inspect", mode="before")
    @classmethod
    def labels_are_targets(cls, v):
        return as_targets(v)

    @property
    def inspected(self) -> list[str]:
        """The labels of the surfaces this gap inspects."""
        return [t.surface for t in self.inspect]


class Reconfiguration(_Model):
    """Where and how the formation reshapes (distances in metres along the path)."""

    transition_distance: Positive = Field(1.0, description="t2 before / t3 after the IWP")
    approach_distance: Positive = Field(15.0, description="waypoint before the IWP (t1)")
    departure_distance: Positive = Field(15.0, description="waypoint after the IWP (t4)")
    rotation_angle_deg: Annotated[float, Field(gt=0, le=90)] = 90.0
    gaps: list[Gap] = Field(default_factory=list, description="flown in the order listed")


class PlannerParams(_Model):
    """theta-PSO parameters (paper: swarm 100, waypoints 7, iterations 150).  The paper gives no
    w, c1, c2; these defaults, the step bound and the growing neighbourhood were chosen by
    ``benchmarks/theta_sweep.py`` (docs/method.md)."""

    particles: Annotated[int, Field(ge=2, le=100000)] = 100
    waypoints: Annotated[int, Field(ge=1, le=100)] = 7
    iterations: Annotated[int, Field(ge=1, le=100000)] = 150
    w: Annotated[float, Field(ge=0, le=2, allow_inf_nan=False)] = 0.7
    w_end: Annotated[float, Field(ge=0, le=2, allow_inf_nan=False)] | None = Field(
        0.4, description="inertia at the last iteration (linear decrease from w); null: constant w")
    c1: Annotated[float, Field(ge=0, le=5, allow_inf_nan=False)] = 1.5
    c2: Annotated[float, Field(ge=0, le=5, allow_inf_nan=False)] = 2.0
    dtheta_max: Annotated[float, Field(gt=0, le=1.5707963267948966, allow_inf_nan=False)] = Field(
        0.3, description="bound on each phase-angle increment |Δθ| (rad; the paper's π/2 leaves the swarm "
        "no velocity limit)")
    neighbourhood_growth: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] | None = Field(
        0.85, description="share of the iterations over which each particle's social attractor grows from its "
        "ring neighbours' best to the swarm's (null: the paper's global best throughout)")
    beta: tuple[NonNeg, NonNeg, NonNeg] = (1.0, 1.0e5, 100.0)
    beta_r: NonNeg = 1.0
    beta_t: NonNeg = Field(1.0, description="weight of J_T, the metres the turns cost in time (0: the paper's J)")
    sample_spacing: Annotated[float, Field(gt=0.05, le=10, allow_inf_nan=False)] = 1.0
    lateral_range: Positive = Field(40.0, description="max sideways excursion of a waypoint")
    seed: Annotated[int, Field(ge=0)] = 1


class TrajectoryParams(_Model):
    rate_hz: Annotated[float, Field(ge=10, le=100, allow_inf_nan=False)] = 20.0
    takeoff_speed: Positive = 1.5


class Positioning(_Model):
    """The positioning the flight needs (:mod:`planning.positioning`).  Metres, seconds."""

    required_fix: Literal["3d", "dgps", "rtk_float", "rtk_fixed"] | None = Field(
        None, description="least fix every vehicle must hold; default: derived from the plan's spacing")
    max_h_acc: Positive | None = Field(None, description="largest reported 1-sigma h_acc accepted (m); default derived")
    sigma: Positive = Field(3.0, description="how many sigma of relative position uncertainty separations keep")
    expected_h_acc: Positive | None = Field(
        None, description="plan for receivers this accurate (m, 1 sigma): shapes and the checker keep the extra "
                          "spacing; set it (1.2 for standalone GPS) to plan for a fleet without RTK")
    max_corrections_age: Positive = Field(
        3.0, description="in flight: RTK corrections older than this break the rule (s; a receiver keeps RTK fixed "
                         "for a few seconds without them, so the GCS holds before the positions degrade)")
    hold_s: NonNeg = Field(5.0, description="in flight: hold this long for positioning to recover before aborting")
    sample_s: Positive = Field(3.0, description="preflight reads every vehicle's accuracy this long")
    max_ekf_variance: Positive = Field(0.8, description="EKF position test ratio above this fails (FS_EKF_THRESH)")


class FenceSettings(_Model):
    """The fence preflight sets on every vehicle (ArduCopter AC_Fence), the on-board backstop to
    the GCS's own checks.  Metres.

    The inclusion polygon is the workspace rectangle shrunk by ``margin`` on every side; the
    plan must keep every UAV ``margin`` inside it (FENCE_MARGIN); FENCE_ALT_MAX is ``alt_max``,
    by default the higher of z_max and the highest staggered RTL height, plus ``margin`` and 1 m
    (ArduCopter lowers an RTL that would climb above FENCE_ALT_MAX - FENCE_MARGIN, which would
    undo the staggered return heights)."""

    enabled: bool = Field(True, description="upload and enable the fence in preflight")
    margin: Annotated[float, Field(ge=0.5, le=20, allow_inf_nan=False)] = Field(
        2.0, description="FENCE_MARGIN, and how far the fence polygon lies inside the workspace (m)")
    alt_max: Positive | None = Field(None, description="FENCE_ALT_MAX above home (m); default: see above")
    action: Literal["rtl", "land"] = Field(
        "rtl", description="FENCE_ACTION on a breach: rtl (1: RTL, LAND if RTL is not possible) or land (2)")
    at_end: Literal["keep", "disable"] = Field(
        "keep", description="after the flight: keep the fence, or disable it (FENCE_ENABLE 0, polygon cleared) "
                            "on every vehicle that is down and disarmed")


class Execution(_Model):
    """How the GCS flies the plan: setpoint stream, tolerances, safety limits, failsafes.

    Distances in metres, times in seconds, battery in percent."""

    setpoint_rate_hz: Annotated[float, Field(ge=5, le=50, allow_inf_nan=False)] = 20.0
    takeoff_altitude: Positive = Field(2.5, description="NAV_TAKEOFF height before the climb to the start slots")
    start_slot_tolerance: Positive = Field(3.0, description="preflight: max horizontal distance vehicle-start slot")
    tracking_tolerance: Positive = Field(1.0, description="the clock slows beyond this; transitions wait for it")
    tracking_abort: Positive = Field(3.0, description="abort when any UAV is farther than this from its setpoint")
    lag_timeout: Positive = Field(10.0, description="abort once the clock is this many seconds behind the plan")
    link_timeout: Positive = Field(1.5, description="link lost after this long without telemetry")
    prediction_horizon: NonNeg = Field(1.0, description="separation predicted this far ahead from velocities")
    separation_abort_margin: NonNeg = Field(0.2, description="abort below 2 r_q + this (measured or predicted)")
    altitude_tolerance: NonNeg = Field(1.0, description="abort outside [z_min - this, z_max + this] in flight")
    geofence_margin: NonNeg = Field(0.0, description="abort beyond the workspace rectangle by more than this")
    battery_reserve_pct: Annotated[float, Field(ge=0, le=100)] = 30.0
    battery_use_pct_per_min: Annotated[float, Field(ge=0, le=100)] = 5.0
    battery_critical_pct: Annotated[float, Field(ge=0, le=100)] = 20.0
    abort_action: Literal["rtl", "land"] = "rtl"
    abort_hold_s: NonNeg = Field(2.0, description="hold (brake) this long before the abort RTL/land")
    abort_split: NonNeg = Field(1.5, description="separation abort: the pair parts by this much up/down (m)")
    end_action: Literal["rtl", "land", "hold"] = "rtl"
    rtl_altitude: Positive = Field(20.0, description="RTL_ALT of formation slot 0; must clear every obstacle")
    rtl_altitude_step: Positive = Field(3.0, description="RTL_ALT added per formation slot (staggered returns)")
    fs_gcs_enable: Literal[1, 3, 4, 5] = Field(1, description="FS_GCS_ENABLE: 1 RTL, 3 SmartRTL/RTL, 4 SmartRTL/land, 5 land")
    fs_gcs_timeout: Annotated[float, Field(ge=2, le=120, allow_inf_nan=False)] = 5.0
    fs_gcs_stagger: Annotated[float, Field(ge=0, le=60, allow_inf_nan=False)] = Field(
        8.0, description="FS_GCS_TIMEOUT added per place in the failsafe departure order (s): on a lost GCS the "
                         "vehicles set off home one after another, the highest RTL height first")
    guid_timeout: Annotated[float, Field(ge=0.1, le=5, allow_inf_nan=False)] = Field(
        0.5, description="GUID_TIMEOUT: a vehicle that hears no setpoint runs on with its last velocity this long, "
                         "then brakes (short: the run-on of a lost GCS's last setpoints stays near the plan)")
    return_margin: NonNeg = Field(0.2, description="the return proof keeps pairs 2 r_q + this apart (m)")
    vehicle_accel: Positive = Field(2.5, description="WPNAV_ACCEL the return proof assumes the vehicles brake at "
                                                     "(m/s^2); preflight reads the vehicles' own")
    vehicle_jerk: Positive = Field(5.0, description="PSC_JERK_XY the return proof assumes (m/s^3)")
    return_speed: Positive = Field(5.0, description="RTL_SPEED the vehicles return home at (m/s); set in preflight")
    return_climb_speed: Positive = Field(2.5, description="WPNAV_SPEED_UP assumed by the return proof (m/s)")
    return_descent_speed: Positive = Field(1.5, description="WPNAV_SPEED_DN assumed by the return proof (m/s)")
    land_speed: Positive = Field(0.5, description="LAND_SPEED assumed by the return proof (m/s)")
    landed_timeout: Positive = Field(240.0, description="how long to wait for every vehicle to be on the ground")
    positioning: Positioning = Positioning()
    fence: FenceSettings = FenceSettings()


class Mission(_Model):
    """A whole mission, validated.  Build with :func:`load_mission` or :func:`parse_mission`."""

    name: Label
    description: str = ""
    workspace: Workspace
    obstacles: list[Obstacle] = Field(default_factory=list)
    structures: list[Structure] = Field(default_factory=list)
    start: Point3
    goal: Point3
    constraints: Constraints = Constraints()
    inspection: Inspection = Inspection()
    formation: Formation = Formation()
    reconfiguration: Reconfiguration = Reconfiguration()
    planner: PlannerParams = PlannerParams()
    trajectory: TrajectoryParams = TrajectoryParams()
    execution: Execution = Execution()
    inspect: list[InspectTarget] = Field(
        default_factory=list, description="surfaces photographed along the path wherever a UAV passes within "
                                          "the standoff band (not only in a gap)")

    @field_validator("inspect", mode="before")
    @classmethod
    def labels_are_targets(cls, v):
        return as_targets(v)

    def inspect_targets(self) -> list[tuple[str, int | None, InspectTarget]]:
        """Every surface to photograph: (YAML field, gap index or None for the path, target)."""
        out = [(f"reconfiguration.gaps[{gi}].inspect[{k}]", gi, t)
               for gi, g in enumerate(self.reconfiguration.gaps) for k, t in enumerate(g.inspect)]
        return out + [(f"inspect[{k}]", None, t) for k, t in enumerate(self.inspect)]

    # -- derived quantities (all ENU metres) ------------------------------------------------
    @property
    def frame(self) -> LocalFrame:
        return self.workspace.frame

    def enu_xy(self, p: HorizontalPoint) -> np.ndarray:
        if p.east is not None:
            return np.array([p.east, p.north], dtype=float)
        e, n, _ = self.frame.to_enu(p.lat, p.lon)
        return np.array([float(e), float(n)])

    def enu_xyz(self, p: Point3) -> np.ndarray:
        return np.append(self.enu_xy(p), p.up)

    def obstacle_array(self) -> np.ndarray:
        """(Kc, 4) array of the cylinders' [east, north, radius, height] in metres."""
        if not self.obstacles:
            return np.zeros((0, 4))
        return np.array([[*self.enu_xy(o), o.radius, o.height] for o in self.obstacles])

    def site(self) -> SiteGeometry:
        """Every obstacle as a solid (ENU m): the cylinders in order, then the structures."""
        solids = [cylinder(o.label, o.kind, *self.enu_xy(o), o.radius, o.height) for o in self.obstacles]
        solids += [polygon_solid(s.label, s.kind, s.shape, [self.enu_xy(v) for v in s.footprint], s.base, s.top)
                   for s in self.structures]
        return SiteGeometry(tuple(solids))

    @property
    def labels(self) -> list[str]:
        """Every obstacle's label, in :meth:`site` order."""
        return [o.label for o in self.obstacles] + [s.label for s in self.structures]

    def obstacle_index(self, label: str) -> int:
        """Index of an obstacle or structure in :meth:`site` order."""
        return self.labels.index(label)

    @property
    def offsets(self) -> np.ndarray:
        """(N, 3) nominal offsets of the UAVs from the centroid, formation frame, metres."""
        return np.asarray(self.formation.offsets, dtype=float)

    @property
    def formation_radius(self) -> float:
        """r_F = max_n |Delta T_n| (m)."""
        return float(np.max(np.linalg.norm(self.offsets, axis=1)))

    @property
    def formation_safe_radius(self) -> float:
        """r^S_F: the formation's safe radius (default r_F + r_Q), metres."""
        c = self.constraints
        return c.formation_safe_radius or (self.formation_radius + c.r_q)

    @property
    def min_spacing(self) -> float:
        """The spacing reshaped formations keep between UAVs: 2 r_Q + margin, plus the room for the
        expected position uncertainty when the mission plans for one (m)."""
        p = self.execution.positioning
        extra = p.sigma * math.sqrt(2.0) * p.expected_h_acc if p.expected_h_acc else 0.0
        return 2 * self.constraints.r_q + self.constraints.separation_margin + extra


def _semantic_problems(m: Mission) -> list[MissionProblem]:
    """Rules that involve more than one field."""
    p: list[MissionProblem] = []
    c = m.constraints
    if c.z_min >= c.z_max:
        p.append(MissionProblem(field="constraints.z_min", value=c.z_min,
                                rule=f"must be below constraints.z_max ({c.z_max})"))
    if c.d_com < 2 * c.r_q:
        p.append(MissionProblem(field="constraints.d_com", value=c.d_com,
                                rule=f"must be at least 2*constraints.r_q ({2 * c.r_q})"))
    if c.ground_speed > c.max_speed:
        p.append(MissionProblem(field="constraints.ground_speed", value=c.ground_speed,
                                rule=f"must not exceed constraints.max_speed ({c.max_speed})"))
    if m.inspection.d_min >= m.inspection.d_max:
        p.append(MissionProblem(field="inspection.d_min", value=m.inspection.d_min,
                                rule=f"must be below inspection.d_max ({m.inspection.d_max})"))
    if c.formation_safe_radius is not None and c.formation_safe_radius < m.formation_radius + c.r_q:
        p.append(MissionProblem(
            field="constraints.formation_safe_radius", value=c.formation_safe_radius,
            rule=f"must be at least r_F + r_Q = {m.formation_radius + c.r_q:.3f} m"))

    # formation: centroid at the origin, UAVs apart, within communication range
    off = m.offsets
    centroid = off.mean(axis=0)
    if np.linalg.norm(centroid) > 1e-6:
        p.append(MissionProblem(field="formation.offsets", value=[list(o) for o in off],
                                rule=f"must have their centroid at [0,0,0] (is {centroid.round(3).tolist()})"))
    for i, j in itertools.combinations(range(len(off)), 2):
        d = float(np.linalg.norm(off[i] - off[j]))
        if d < 2 * c.r_q:
            p.append(MissionProblem(field=f"formation.offsets[{j}]", value=list(off[j]),
                                    rule=f"is {d:.2f} m from UAV{i + 1}; must be at least 2*r_q = {2 * c.r_q} m"))
        if d > c.d_com:
            p.append(MissionProblem(field=f"formation.offsets[{j}]", value=list(off[j]),
                                    rule=f"is {d:.2f} m from UAV{i + 1}; must be within d_com = {c.d_com} m"))

    e0, e1, n0, n1 = m.workspace.bounds_enu()
    if e1 - e0 < 1 or n1 - n0 < 1:
        p.append(MissionProblem(field="workspace.corners", value=None,
                                rule="the rectangle must be at least 1 m on each side"))
    labels = m.labels
    for i, o in enumerate(m.obstacles):
        x, y = m.enu_xy(o)
        if labels.count(o.label) > 1 and labels.index(o.label) != i:
            p.append(MissionProblem(field=f"obstacles[{i}].label", value=o.label, rule="labels must be unique"))
        if not (e0 <= x <= e1 and n0 <= y <= n1):
            p.append(MissionProblem(
                field=f"obstacles[{i}]", value={"label": o.label, "east": round(float(x), 2), "north": round(float(y), 2)},
                rule=f"centre must lie inside the workspace (east {e0:.1f}..{e1:.1f}, north {n0:.1f}..{n1:.1f} m)"))

    site = m.site()
    p += _structure_problems(m, site, labels, (e0, e1, n0, n1))

    rs = m.formation_safe_radius
    for name in ("start", "goal"):
        pt: Point3 = getattr(m, name)
        x, y = m.enu_xy(pt)
        margin = m.formation_radius
        if not (e0 + margin <= x <= e1 - margin and n0 + margin <= y <= n1 - margin):
            p.append(MissionProblem(
                field=name, value={"east": round(float(x), 2), "north": round(float(y), 2)},
                rule=f"the whole formation (radius {margin:.2f} m) must fit inside the workspace"))
        if not (c.z_min <= pt.up <= c.z_max):
            p.append(MissionProblem(field=f"{name}.up", value=pt.up,
                                    rule=f"must lie in [z_min, z_max] = [{c.z_min}, {c.z_max}]"))
        for o in m.obstacles:
            ox, oy = m.enu_xy(o)
            d = math.hypot(x - ox, y - oy)
            if d < o.radius + rs and pt.up <= o.height + rs:
                p.append(MissionProblem(
                    field=name, value={"east": round(float(x), 2), "north": round(float(y), 2)},
                    rule=f"is inside obstacle {o.label!r}'s safe radius ({d:.2f} m from its centre, "
                         f"needs {o.radius + rs:.2f} m)"))
        for st in site.structures:
            d = float(st.surface_distance(np.array([x, y, pt.up])))
            if d < rs:
                p.append(MissionProblem(
                    field=name, value={"east": round(float(x), 2), "north": round(float(y), 2), "up": pt.up},
                    rule=f"is {d:.2f} m from structure {st.label!r} ({st.shape}); the formation needs its safe "
                         f"radius {rs:.2f} m"))

    x = m.execution
    tallest = max([o.height for o in m.obstacles] + [st.top for st in m.structures], default=0.0)
    if x.rtl_altitude < max(tallest, c.z_max) + 2.0:
        p.append(MissionProblem(field="execution.rtl_altitude", value=x.rtl_altitude,
                                rule=f"must clear the tallest obstacle and z_max by 2 m (at least "
                                     f"{max(tallest, c.z_max) + 2.0:.1f} m): returns fly straight home at it"))
    if x.tracking_abort <= x.tracking_tolerance:
        p.append(MissionProblem(field="execution.tracking_abort", value=x.tracking_abort,
                                rule=f"must exceed execution.tracking_tolerance ({x.tracking_tolerance})"))
    if x.battery_critical_pct >= x.battery_reserve_pct:
        p.append(MissionProblem(field="execution.battery_critical_pct", value=x.battery_critical_pct,
                                rule=f"must be below execution.battery_reserve_pct ({x.battery_reserve_pct})"))

    p += _inspection_problems(m, labels)

    p += [MissionProblem(field=f, value=v, rule=r) for f, v, r in fence_problems(m)]

    for gi, g in enumerate(m.reconfiguration.gaps):
        for lbl in g.between:
            if lbl not in labels:
                p.append(MissionProblem(field=f"reconfiguration.gaps[{gi}]", value=lbl,
                                        rule=f"names no obstacle (known: {', '.join(labels)})"))
        for lbl in g.between:
            st = next((x for x in m.structures if x.label == lbl), None)
            if st is not None and st.shape == "slab":
                p.append(MissionProblem(field=f"reconfiguration.gaps[{gi}].between", value=lbl,
                                        rule=f"is an overhead slab (base {st.base:g} m): a gap is flown between two "
                                             "obstacles standing on the ground; the path passes under a slab anyway"))
        if g.between[0] == g.between[1]:
            p.append(MissionProblem(field=f"reconfiguration.gaps[{gi}].between", value=list(g.between),
                                    rule="must name two different obstacles"))
    return p


def _inspection_problems(m: Mission, labels: list[str]) -> list[MissionProblem]:
    """The surfaces to photograph exist, their bands lie on them, and pictures have room."""
    p: list[MissionProblem] = []
    insp = m.inspection
    if insp.d_min < insp.d_max and insp.d_min + 2 * insp.standoff_margin >= insp.d_max:
        p.append(MissionProblem(field="inspection.standoff_margin", value=insp.standoff_margin,
                                rule=f"leaves no standoff for pictures: d_min + 2 x margin must stay below d_max "
                                     f"({insp.d_min:g} + 2 x {insp.standoff_margin:g} >= {insp.d_max:g} m)"))
    site = None
    for where, _gi, t in m.inspect_targets():
        if t.surface not in labels:
            p.append(MissionProblem(field=f"{where}.surface", value=t.surface,
                                    rule=f"names no obstacle or structure of the site (known: {', '.join(labels)})"))
            continue
        site = site or m.site()
        solid = site.solids[m.obstacle_index(t.surface)]
        if t.heights is not None and (t.heights[0] >= solid.top or t.heights[1] <= solid.base):
            p.append(MissionProblem(field=f"{where}.heights", value=list(t.heights),
                                    rule=f"lies off {t.surface!r}, whose walls run from {solid.base:g} to "
                                         f"{solid.top:g} m"))
        if t.faces is not None:
            if solid.shape == "cylinder":
                p.append(MissionProblem(field=f"{where}.faces", value=t.faces,
                                        rule=f"{t.surface!r} is a cylinder: choose its side with bearings_deg"))
            else:
                n = len(solid.edges)
                bad = [f for f in t.faces if f >= n]
                if bad:
                    p.append(MissionProblem(field=f"{where}.faces", value=t.faces,
                                            rule=f"{t.surface!r} has walls 0..{n - 1} (wall k from footprint "
                                                 "vertex k to k + 1)"))
    return p


def _structure_problems(m: Mission, site: SiteGeometry, labels: list[str], bounds) -> list[MissionProblem]:
    """Structures: unique labels, a simple polygon footprint of some area, inside the workspace."""
    from shapely.validation import explain_validity

    e0, e1, n0, n1 = bounds
    out = []
    kc = len(m.obstacles)
    for i, st in enumerate(m.structures):
        where = f"structures[{i}]"
        if labels.index(st.label) != kc + i:
            out.append(MissionProblem(field=f"{where}.label", value=st.label,
                                      rule="labels must be unique among obstacles and structures"))
        xy = np.array([m.enu_xy(v) for v in st.footprint])
        poly = site.solids[kc + i].polygon
        if not poly.is_valid or poly.area < 0.01:
            why = explain_validity(poly) if not poly.is_valid else f"area {poly.area:.3f} m^2"
            out.append(MissionProblem(field=f"{where}.footprint", value=xy.round(2).tolist(),
                                      rule=f"must be a simple polygon of at least 0.01 m^2 ({why})"))
        bad = [k for k, (x, y) in enumerate(xy) if not (e0 <= x <= e1 and n0 <= y <= n1)]
        if bad:
            k = bad[0]
            out.append(MissionProblem(
                field=f"{where}.footprint[{k}]", value={"east": round(float(xy[k, 0]), 2), "north": round(float(xy[k, 1]), 2)},
                rule=f"must lie inside the workspace (east {e0:.1f}..{e1:.1f}, north {n0:.1f}..{n1:.1f} m)"))
    return out


def _format_loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "<root>"


def parse_mission(data: Any, source: str = "<mission>") -> Mission:
    """Validate an already-parsed YAML document and return the :class:`Mission`.

    Raises :class:`MissionError` listing every problem (field, value, rule).
    """
    if not isinstance(data, dict):
        raise MissionError(source, [MissionProblem(field="<root>", value=type(data).__name__,
                                                   rule="a mission must be a YAML mapping")])
    try:
        m = Mission.model_validate(data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            loc = tuple(x for x in err["loc"] if not (isinstance(x, str) and x.startswith("function-")))
            rule = err["msg"]
            if err["type"] == "extra_forbidden":
                rule = "unknown key (check spelling; see missions/README.md for the schema)"
            problems.append(MissionProblem(field=_format_loc(loc), value=err.get("input"), rule=rule))
        raise MissionError(source, problems) from None
    problems = _semantic_problems(m)
    if problems:
        raise MissionError(source, problems)
    return m


def load_mission(path: str | Path, *, site_path: str | Path | None = None) -> Mission:
    """Read and validate a mission YAML file (``yaml.safe_load``).  ``site_path`` reads the site
    from that file instead of the one the mission's ``site:`` names (a plan bundle's copy)."""
    path = Path(path)
    data = load_yaml_file(path)
    if isinstance(data, dict) and "site" in data:
        data = _merge_site(path, data, Path(site_path) if site_path is not None else None)
    return parse_mission(data, source=str(path))


def site_file(path: str | Path) -> Path | None:
    """The site file a mission file names (``site:``, relative to the mission), or None."""
    path = Path(path)
    data = load_yaml_file(path)
    if not isinstance(data, dict) or "site" not in data:
        return None
    return _site_path(path, data["site"])


def _site_path(path: Path, site_ref) -> Path:
    if not isinstance(site_ref, str):
        raise MissionError(str(path), [MissionProblem(field="site", value=site_ref,
                                                      rule="must be the path of a site file")])
    return path.parent / site_ref


SITE_KEYS = ("workspace", "obstacles", "structures")


def _merge_site(path: Path, data: dict, site_path: Path | None = None) -> dict:
    """Resolve ``site: FILE`` (relative to the mission): the site file gives ``workspace``,
    ``obstacles`` and ``structures``, which the mission itself must then not repeat.  A
    ``.geojson`` (or ``.json``) site file is read as GeoJSON (:mod:`planning.geojson`)."""
    site_ref = data["site"]
    named = _site_path(path, site_ref)  # also checks that site: is a path
    site_at = site_path if site_path is not None else named
    if site_at.suffix.lower() in (".geojson", ".json"):
        site = site_from_geojson(load_yaml_file(site_at, "GeoJSON site"), str(site_at))
    else:
        site = load_yaml_file(site_at)
    problems = []
    if not isinstance(site, dict):
        problems.append(MissionProblem(field="site", value=site_ref, rule="the site file must be a YAML mapping"))
        site = {}
    for k in site:
        if k not in SITE_KEYS + ("description",):
            problems.append(MissionProblem(field=f"site:{k}", value=k,
                                           rule="unknown key in site file (allowed: workspace, obstacles, structures, "
                                                "description)"))
    for k in SITE_KEYS:
        if k in data and k in site:
            problems.append(MissionProblem(field=k, value="(both)", rule=f"is given by the site file {site_ref!r}; remove it from the mission"))
    if problems:
        raise MissionError(str(path), problems)
    merged = {k: v for k, v in data.items() if k != "site"}
    for k in SITE_KEYS:
        if k in site:
            merged[k] = site[k]
    return merged


def load_yaml_file(path: Path, kind: str = "mission"):
    """``yaml.safe_load`` a file, turning I/O, encoding and syntax errors into :class:`MissionError`
    (``kind`` says what the file is meant to be, for the message)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise MissionError(str(path), [MissionProblem(
            field="<file>", value=None,
            rule=f"is not a text file (byte 0x{exc.object[exc.start]:02x} at offset {exc.start} is not UTF-8)")],
            kind) from None
    except OSError as exc:
        raise MissionError(str(path), [MissionProblem(field="<file>", value=None,
                                                      rule=f"cannot be read: {exc.strerror}")], kind) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "<file>"
        raise MissionError(str(path), [MissionProblem(field=where, value=None,
                                                      rule=f"is not valid YAML: {getattr(exc, 'problem', exc)}")],
                           kind) from None
