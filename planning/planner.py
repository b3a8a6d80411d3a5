"""The formation centroid path planner: mission -> optimisation problem -> θ-PSO -> plan.

:func:`build_problem` turns a :class:`~planning.mission.Mission` into a :class:`PlanningProblem`
(search box, vectorised cost, IWPs, chosen shapes) that any box-constrained optimiser can
minimise; :func:`plan_path` runs θ-PSO (or the Cartesian baseline) on it and returns a
:class:`CentroidPlan`.  Pure and deterministic for a given seed.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import numpy as np
from shapely.geometry import LineString

from .costs import CostModel, CylinderClearance, Segments, SiteScreen, StructureClearance, TurnLimits, total_cost
from .formation import ShapeError, design_shape
from .iwp import GapGeometry, find_iwps, gap_geometry
from .mission import Mission
from .problems import MissionError, MissionProblem
from .path import PathLayout, build_layout
from .pso import PSOResult, PSOState, cartesian_pso, theta_pso
from .scratch import Scratch
from .time_law import FILL, TURN_SHARE


@dataclass
class PlanningProblem:
    """A mission's path-planning problem in decision-vector form (see :mod:`planning.path`)."""

    mission: Mission
    layout: PathLayout
    obstacles: np.ndarray           # (Kc, 4) the cylinders' [east, north, radius, height]
    safe_radius_plan: np.ndarray    # (L, K) r^S_{l,k} with the planning margin (m)
    safe_radius_true: np.ndarray    # (L, K) r^S_{l,k} without it (m)
    z_band: tuple[float, float]     # centroid altitude band with the planning margin (m)
    z_band_true: tuple[float, float]  # ... and without it
    iwps_xy: np.ndarray             # (M, 2)
    candidate_gaps: list[GapGeometry]
    notes: list[str] = field(default_factory=list)
    turns: TurnLimits | None = None  # what J_T needs (None: no turn cost)
    box: tuple[float, float, float, float] | None = None  # where the centroid's waypoints may lie (ENU m)
    structures_plan: StructureClearance | None = None  # the prisms' and slabs' clearances with the margin
    structures_true: StructureClearance | None = None  # ... and without it
    screen: SiteScreen | None = None  # where J2 need not look (built from the planning-margin clearances)

    @property
    def lower(self) -> np.ndarray:
        return self.layout.lower

    @property
    def upper(self) -> np.ndarray:
        return self.layout.upper

    def cost_model(self, planning_margin: bool = True) -> CostModel:
        """What J needs, prepared once (with the planning margin, or without it)."""
        return self._model_plan if planning_margin else self._model_true

    def _model(self, planning_margin: bool) -> CostModel:
        p = self.mission.planner
        sr = self.safe_radius_plan if planning_margin else self.safe_radius_true
        return CostModel(CylinderClearance.of(self.obstacles, sr, sr.shape[0]),
                         self.structures_plan if planning_margin else self.structures_true,
                         self.z_band if planning_margin else self.z_band_true, self.iwps_xy, self.turns, self.screen,
                         p.beta, p.beta_r, p.beta_t)

    _model_plan = cached_property(lambda self: self._model(True))
    _model_true = cached_property(lambda self: self._model(False))

    def segments(self, x: np.ndarray, scratch: Scratch | None = None) -> Segments:
        """The segments of the paths of decision vectors (n, d) (in ``scratch``'s arrays if given)."""
        return Segments.from_samples(self.layout.sample_major(x, scratch), scratch)

    def terms(self, x: np.ndarray, *, planning_margin: bool = True) -> dict[str, np.ndarray]:
        """J1, J2, J3, JR, JT for decision vectors (n, d)."""
        return self.cost_model(planning_margin).terms(self.segments(x))

    def path_terms(self, paths: np.ndarray | None, *, planning_margin: bool = True,
                   seg: Segments | None = None) -> dict[str, np.ndarray]:
        """The cost terms of sampled paths (n, L+1, 3), or of their segments ``seg``."""
        return self.cost_model(planning_margin).terms(seg or Segments.of(paths))

    def cost(self, x: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
        """J (Eq. 9, + J_T) for decision vectors (n, d) -> (n,).

        With ``bound`` ((n,), e.g. the particles' personal bests): J where it is below the
        bound, and some value >= the bound elsewhere, for less work (:meth:`CostModel.total`).
        Computed by the compiled kernel (:meth:`CostModel.total_of_samples`)."""
        return self.cost_model().total_of_samples(self.layout.sample_path_major(x), bound)

    def swarm_cost(self) -> Callable[..., np.ndarray]:
        """:meth:`cost` for one optimiser run, the same values for less: the swarm's samples are
        made in an array it keeps from call to call (:mod:`planning.scratch`).  Not for
        sharing between threads.  Loads the compiled kernel now (the first time in a process:
        about half a second), so that the run's time is the run's own."""
        scratch, model = Scratch(), self.cost_model()
        model.total_of_samples(self.layout.sample_path_major(self.layout.lower[None]))

        def cost(x: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
            return model.total_of_samples(self.layout.sample_path_major(x, scratch), bound)

        return cost

    def cost_of_nodes(self, nodes: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
        """J for path nodes (n, n_nodes, 3) put anywhere (another encoding than the layout's, e.g.
        SPSO's), through the same spline basis -> (n,); ``bound`` as in :meth:`cost`."""
        p = np.matmul(np.asarray(nodes, dtype=float).transpose(2, 0, 1), self.layout.basis.T)  # (3, n, L+1)
        return self.cost_model().total_of_samples(p, bound)


@dataclass
class CentroidPlan:
    """A planned centroid path (ENU metres) and how it was found."""

    problem: PlanningProblem
    x: np.ndarray
    nodes: np.ndarray           # (n_nodes, 3)
    samples: np.ndarray         # (L+1, 3)
    terms: dict[str, float]     # J1..JR at the plan (with the planning margin)
    cost: float
    history: np.ndarray
    planning_time_s: float
    optimiser: str
    feasible: bool
    reasons: list[str]
    result: PSOResult

    @property
    def layout(self) -> PathLayout:
        return self.problem.layout

    def spline(self):
        return self.layout.spline(self.x)


def _gap_problem(field_name: str, value, rule: str) -> MissionProblem:
    return MissionProblem(field=field_name, value=value, rule=rule)


def _window_problems(gaps: list[dict], rsf: float) -> list[MissionProblem]:
    """Two gaps whose reshaping windows (the straight A..D legs, ENU) come closer than the
    formation's safe diameter: the formation would reshape for both at once, or cross its own
    track while reshaped (a gap flown twice, back and forth, is such a case)."""
    out = []
    legs = [LineString([g["iwp"] - g["approach"] * g["axis"], g["iwp"] + g["departure"] * g["axis"]]) for g in gaps]
    for j, k in itertools.combinations(range(len(gaps)), 2):
        d = legs[j].distance(legs[k])
        if d < 2.0 * rsf:
            gj, gk = gaps[j], gaps[k]
            out.append(_gap_problem(f"{gk['field']}", list(gk["labels"]),
                                    f"its reshaping window (approach {gk['approach']:g} m, departure {gk['departure']:g} m "
                                    f"about the IWP) comes within {d:.2f} m of gap {'-'.join(gj['labels'])}'s "
                                    f"({gj['field']}); the windows must stay 2 r^S_F = {2 * rsf:.2f} m apart: shorten "
                                    "the approach/departure distances or fly the gaps in another order"))
    return out


def build_problem(m: Mission) -> PlanningProblem:
    """Set up the optimisation for a validated mission.

    Raises :class:`MissionError` when a requested gap cannot be flown (too narrow for one UAV,
    no admissible shape, approach/departure points outside the workspace).
    """
    c = m.constraints
    rc = m.reconfiguration
    obstacles = m.obstacle_array()
    site = m.site()
    start, goal = m.enu_xyz(m.start), m.enu_xyz(m.goal)
    rsf = m.formation_safe_radius
    e0, e1, n0, n1 = m.workspace.bounds_enu()
    rf = m.formation_radius
    # the centroid's region: the workspace less the formation radius and, with a fence, less the
    # fence's own inset and FENCE_MARGIN (the checker keeps every UAV that far inside it)
    fence = m.execution.fence
    inset = rf + (2.0 * fence.margin if fence.enabled else 0.0)
    box = (e0 + inset, e1 - inset, n0 + inset, n1 - inset)
    problems: list[MissionProblem] = []
    notes: list[str] = []
    vertical_room = (c.z_max - c.z_min) / 2.0

    gaps = []
    for gi, g in enumerate(rc.gaps):
        where = f"reconfiguration.gaps[{gi}]"
        p, q = m.obstacle_index(g.between[0]), m.obstacle_index(g.between[1])
        try:
            geo = gap_geometry(site, p, q)
        except ValueError as exc:
            problems.append(_gap_problem(f"{where}.between", list(g.between), f"{exc}: there is no gap to fly"))
            continue
        if geo.width < 2 * c.r_q:
            problems.append(_gap_problem(f"{where}.between", list(g.between),
                                         f"the gap is {geo.width:.2f} m wide, narrower than one UAV (2*r_q = {2 * c.r_q} m)"))
            continue
        if geo.width >= 2 * rsf:
            notes.append(f"gap {g.between[0]}-{g.between[1]} is {geo.width:.2f} m wide: the nominal formation "
                         f"fits (2 r^S_F = {2 * rsf:.2f} m); reshaping anyway as the mission asks")
        # photographed surfaces need every UAV at least d_min away, not only r_Q + margin
        margin = c.planning_margin + (max(0.0, m.inspection.d_min - c.r_q) if g.inspect else 0.0)
        one = 2.0 * (c.r_q + margin)
        if geo.width < one:
            why = (f"one UAV needs {one:.2f} m: 2 x (d_min {m.inspection.d_min:g} m + planning margin "
                   f"{c.planning_margin:g} m), as the gap inspects {', '.join(g.inspected)}" if g.inspect and
                   m.inspection.d_min > c.r_q else
                   f"one UAV needs {one:.2f} m: 2 x (r_q {c.r_q:g} m + planning margin {c.planning_margin:g} m)")
            problems.append(_gap_problem(f"{where}.between", list(g.between), f"the gap is {geo.width:.2f} m wide; {why}"))
            continue
        try:
            shape = design_shape(g.shape.value, m.offsets, gap_width=geo.width, r_q=c.r_q,
                                 spacing=m.min_spacing, margin=margin,
                                 rotation_angle=np.radians(rc.rotation_angle_deg), vertical_room=vertical_room)
        except ShapeError as exc:
            problems.append(_gap_problem(f"{where}.shape", g.shape.value, str(exc)))
            continue
        gaps.append({"geo": geo, "labels": g.between, "shape": shape,
                     "inspect": [m.obstacle_index(s) for s in g.inspected], "field": where, "own": g,
                     "approach": g.approach_distance or rc.approach_distance,
                     "departure": g.departure_distance or rc.departure_distance, "heading_deg": g.heading_deg})
    if problems:
        raise MissionError(m.name, problems)

    # flown in the order listed; each axis points the way of travel: as the mission says, or from
    # the previous gap (or the start) towards the next (or the goal)
    prev = start[:2]
    for j, g in enumerate(gaps):
        nxt = gaps[j + 1]["geo"].iwp if j + 1 < len(gaps) else goal[:2]
        axis = g["geo"].axis
        if g["heading_deg"] is not None:
            want = np.array([np.sin(np.radians(g["heading_deg"])), np.cos(np.radians(g["heading_deg"]))])
            if abs(float(np.dot(axis, want))) < np.cos(np.radians(45.0)):
                problems.append(_gap_problem(f"{g['field']}.heading_deg", g["heading_deg"],
                                             f"is more than 45 degrees off the gap's passage axis (it runs "
                                             f"{np.degrees(np.arctan2(axis[0], axis[1])) % 180:.0f} / "
                                             f"{(np.degrees(np.arctan2(axis[0], axis[1])) % 180) + 180:.0f} degrees)"))
            if np.dot(axis, want) < 0:
                axis = -axis
        elif np.dot(axis, nxt - prev) < 0:
            axis = -axis
        g["axis"] = axis
        g["iwp"] = g["geo"].iwp
        g["width"] = g["geo"].width
        prev = g["iwp"]
        for name, pt in (("approach", g["iwp"] - g["approach"] * axis),
                         ("departure", g["iwp"] + g["departure"] * axis)):
            if not (box[0] <= pt[0] <= box[1] and box[2] <= pt[1] <= box[3]):
                own = getattr(g["own"], f"{name}_distance")
                problems.append(_gap_problem(f"{g['field']}.{name}_distance" if own else f"reconfiguration.{name}_distance",
                                             g[name], f"puts the {name} point of gap {'-'.join(g['labels'])} at "
                                             f"({pt[0]:.1f}, {pt[1]:.1f}) m, outside the region the formation's centre "
                                             f"may fly ({inset:.1f} m inside the workspace"
                                             + (": formation radius + 2 x fence margin)" if fence.enabled else ")")))
    problems += _window_problems(gaps, m.formation_safe_radius)
    if problems:
        raise MissionError(m.name, problems)

    v = max([0.0] + [float(np.max(np.abs(m.offsets[:, 2])))] + [g["shape"].vertical_half_extent for g in gaps])
    z_band_true = (c.z_min + v, c.z_max - v)
    z_band = (c.z_min + v + c.planning_margin, c.z_max - v - c.planning_margin)
    if z_band[0] >= z_band[1]:
        raise MissionError(m.name, [MissionProblem(
            field="constraints.z_max", value=c.z_max,
            rule=f"the altitude band [{c.z_min}, {c.z_max}] m leaves no room for the centroid once the shapes' "
                 f"vertical extent ({v:.2f} m) and the planning margin ({c.planning_margin} m) are taken off")])

    layout = build_layout(start=start, goal=goal,
                          gaps=[{k: g[k] for k in ("iwp", "axis", "width", "labels", "shape", "inspect", "approach",
                                                   "departure")} for g in gaps],
                          waypoints=m.planner.waypoints, z_band=z_band, box=box,
                          lateral_range=m.planner.lateral_range, transition=rc.transition_distance,
                          sample_spacing=m.planner.sample_spacing)

    # r^S_{l,k}: obstacle radius + UAV safe radius + the formation's half-width at sample l
    half_width = np.full(layout.u_samples.size, rf)
    for j, gp in enumerate(layout.gaps):
        half_width += layout.blend[j] * (gp.shape.lateral_half_width - rf)
    hw_mid = 0.5 * (half_width[1:] + half_width[:-1])
    true = obstacles[None, :, 2] + c.r_q + hw_mid[:, None] if obstacles.size else np.zeros((hw_mid.size, 0))
    plan_sr = true + c.planning_margin
    # prisms and slabs: the same clearances from the true surface (horizontal), and the formation's
    # vertical half-extent v + r_Q above or below it
    structs = site.structures
    st_true = StructureClearance(structs, c.r_q + hw_mid, c.r_q + v) if structs else None
    st_plan = StructureClearance(structs, c.r_q + hw_mid + c.planning_margin, c.r_q + v + c.planning_margin) \
        if structs else None

    candidates = find_iwps(site, c.r_q, rsf) if len(site) else []
    iwps = np.array([g.iwp for g in layout.gaps]).reshape(-1, 2)
    turns = TurnLimits(v_nom=c.ground_speed, v_outer=FILL * c.max_speed, a_turn=TURN_SHARE * FILL * c.max_accel,
                       r_f=rf, a_ramp=c.ramp_accel)
    return PlanningProblem(mission=m, layout=layout, obstacles=obstacles, safe_radius_plan=plan_sr,
                           safe_radius_true=true, z_band=z_band, z_band_true=z_band_true, iwps_xy=iwps, candidate_gaps=candidates,
                           notes=notes, turns=turns, box=box, structures_plan=st_plan, structures_true=st_true,
                           screen=SiteScreen.build(obstacles, plan_sr.max(axis=0) if obstacles.size else np.zeros(0),
                                                   (e0, e1, n0, n1), structures=st_plan)
                           if obstacles.size or st_plan is not None else None)


OPTIMISERS = {"theta": theta_pso, "cartesian": cartesian_pso}


def optimiser_settings(p, optimiser: str) -> dict:
    """The keyword arguments the mission's planner section (``p``) gives ``optimiser``: θ-PSO's
    weights, step bound, neighbourhood and centre particle; the Cartesian PSO takes its defaults."""
    if optimiser != "theta":
        return {}
    return {"w": p.w, "c1": p.c1, "c2": p.c2, "w_end": p.w_end, "dtheta_max": p.dtheta_max,
            "neighbourhood_growth": p.neighbourhood_growth, "centre_start": p.centre_particle}


def plan_path(m: Mission, *, seed: int | None = None, rng: np.random.Generator | None = None,
              optimiser: str = "theta", callback: Callable[[PSOState], bool | None] | None = None,
              problem: PlanningProblem | None = None) -> CentroidPlan:
    """Plan the centroid path of mission ``m``.

    ``rng`` wins over ``seed``; with neither, the mission's ``planner.seed`` is used, so a plan
    is reproducible from the mission file alone.  ``optimiser`` is "theta" (the paper's θ-PSO)
    or "cartesian" (baseline).  ``planning_time_s`` covers the optimisation only.
    """
    if optimiser not in OPTIMISERS:
        raise ValueError(f"optimiser must be one of {sorted(OPTIMISERS)}, got {optimiser!r}")
    problem = problem or build_problem(m)
    if rng is None:
        rng = np.random.default_rng(m.planner.seed if seed is None else seed)
    p = m.planner
    kwargs = optimiser_settings(p, optimiser)
    cost = problem.swarm_cost()
    t0 = time.perf_counter()
    res = OPTIMISERS[optimiser](cost, problem.lower, problem.upper, particles=p.particles,
                                iterations=p.iterations, rng=rng, bounded=True, callback=callback, **kwargs)
    elapsed = time.perf_counter() - t0
    return finish_plan(problem, res.x, res, elapsed, optimiser)


def finish_plan(problem: PlanningProblem, x: np.ndarray, res: PSOResult, elapsed: float,
                optimiser: str) -> CentroidPlan:
    """Evaluate a decision vector into a :class:`CentroidPlan` with its feasibility verdict."""
    m = problem.mission
    x = np.asarray(x, dtype=float)
    terms = {k: float(v[0]) for k, v in problem.terms(x[None]).items()}
    true = problem.terms(x[None], planning_margin=False)
    reasons = []
    if true["J2"][0] > 0:
        reasons.append(f"the centroid path enters an obstacle's safe radius (J2 = {true['J2'][0]:.3g} without margin)")
    if true["J3"][0] > 0:
        reasons.append(f"the centroid path leaves the altitude band {problem.z_band_true} m (J3 = {true['J3'][0]:.3g} m)")
    samples = problem.layout.sample(x[None])[0]
    return CentroidPlan(problem=problem, x=x, nodes=problem.layout.decode(x[None])[0], samples=samples,
                        terms=terms, cost=float(total_cost({k: np.array([v]) for k, v in terms.items()},
                                                           m.planner.beta, m.planner.beta_r, m.planner.beta_t)[0]),
                        history=res.history, planning_time_s=elapsed, optimiser=optimiser,
                        feasible=not reasons, reasons=reasons, result=res)
