"""Mission model: the schema of ``missions/*.yaml``, typed and validated field by field (pydantic).

Units throughout: metres, seconds, metres per second, degrees for latitude/longitude only.
Positions in the mission are in the site's local ENU frame (east, north, up; ``up`` is height
above the ENU origin, i.e. above ground on a flat site) unless given as ``lat``/``lon``.

The rules that involve more than one field, and :func:`parse_mission`, are
:mod:`planning.mission_checks`'; reading a mission and its site file (the only file I/O in
:mod:`planning`) is :mod:`planning.mission_files`'.  Every problem is reported as a
:class:`MissionError` whose ``problems`` each name the YAML field, the value and the rule broken.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .frames import LocalFrame
from .inspection import InspectTarget, Inspection, as_targets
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
    centre_particle: bool = Field(True, description="one particle of θ-PSO's first swarm starts on the straight "
                                  "path (every waypoint on its leg, each altitude mid-band); false: all random")
    beta: tuple[NonNeg, NonNeg, NonNeg] = (1.0, 1.0e5, 100.0)
    beta_r: NonNeg = 1.0
    beta_t: NonNeg = Field(1.0, description="weight of J_T, the metres the turns cost in time (0: the paper's J)")
    sample_spacing: Annotated[float, Field(gt=0.05, le=10, allow_inf_nan=False)] = 1.0
    lateral_range: Positive = Field(40.0, description="max sideways excursion of a waypoint")
    seed: Annotated[int, Field(ge=0)] = 1
    repair_return: bool = Field(True, description="a plan the return proof refuses is flown slower where its "
                                "return binds, and proven again (planning.repair); false: refused as planned")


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
    """A whole mission, validated.  Build with :func:`planning.mission_files.load_mission` or
    :func:`planning.mission_checks.parse_mission`."""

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
