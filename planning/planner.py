"""The formation centroid path planner: mission -> optimisation problem -> θ-PSO -> plan.

:func:`build_problem` turns a :class:`~planning.mission.Mission` into a :class:`PlanningProblem`
(search box, vectorised cost, IWPs, chosen shapes) that any box-constrained optimiser can
minimise; :func:`plan_path` runs θ-PSO (or the Cartesian baseline) on it and returns a
:class:`CentroidPlan`.  Pure and deterministic for a given seed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .costs import cost_terms, total_cost
from .formation import ShapeError, design_shape
from .iwp import GapGeometry, find_iwps, gap_geometry
from .mission import Mission, MissionError, MissionProblem
from .path import PathLayout, build_layout
from .pso import PSOResult, PSOState, cartesian_pso, theta_pso


@dataclass
class PlanningProblem:
    """A mission's path-planning problem in decision-vector form (see :mod:`planning.path`)."""

    mission: Mission
    layout: PathLayout
    obstacles: np.ndarray           # (K, 4) [east, north, radius, height]
    safe_radius_plan: np.ndarray    # (L, K) r^S_{l,k} with the planning margin (m)
    safe_radius_true: np.ndarray    # (L, K) r^S_{l,k} without it (m)
    z_band: tuple[float, float]     # centroid altitude band with the planning margin (m)
    z_band_true: tuple[float, float]  # ... and without it
    iwps_xy: np.ndarray             # (M, 2)
    candidate_gaps: list[GapGeometry]
    notes: list[str] = field(default_factory=list)

    @property
    def lower(self) -> np.ndarray:
        return self.layout.lower

    @property
    def upper(self) -> np.ndarray:
        return self.layout.upper

    def terms(self, x: np.ndarray, *, planning_margin: bool = True) -> dict[str, np.ndarray]:
        """J1, J2, J3, JR for decision vectors (n, d)."""
        sr = self.safe_radius_plan if planning_margin else self.safe_radius_true
        band = self.z_band if planning_margin else self.z_band_true
        return cost_terms(self.layout.sample(x), self.obstacles, sr, band, self.iwps_xy)

    def cost(self, x: np.ndarray) -> np.ndarray:
        """J (Eq. 9) for decision vectors (n, d) -> (n,)."""
        p = self.mission.planner
        return total_cost(self.terms(x), p.beta, p.beta_r)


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


def build_problem(m: Mission) -> PlanningProblem:
    """Set up the optimisation for a validated mission.

    Raises :class:`MissionError` when a requested gap cannot be flown (too narrow for one UAV,
    no admissible shape, approach/departure points outside the workspace).
    """
    c = m.constraints
    rc = m.reconfiguration
    obstacles = m.obstacle_array()
    start, goal = m.enu_xyz(m.start), m.enu_xyz(m.goal)
    rsf = m.formation_safe_radius
    e0, e1, n0, n1 = m.workspace.bounds_enu()
    rf = m.formation_radius
    box = (e0 + rf, e1 - rf, n0 + rf, n1 - rf)
    problems: list[MissionProblem] = []
    notes: list[str] = []
    vertical_room = (c.z_max - c.z_min) / 2.0

    gaps = []
    for gi, g in enumerate(rc.gaps):
        where = f"reconfiguration.gaps[{gi}]"
        p, q = m.obstacle_index(g.between[0]), m.obstacle_index(g.between[1])
        geo = gap_geometry(obstacles, p, q)
        if geo.width < 2 * c.r_q:
            problems.append(_gap_problem(f"{where}.between", list(g.between),
                                         f"the gap is {geo.width:.2f} m wide, narrower than one UAV (2*r_q = {2 * c.r_q} m)"))
            continue
        if geo.width >= 2 * rsf:
            notes.append(f"gap {g.between[0]}-{g.between[1]} is {geo.width:.2f} m wide: the nominal formation "
                         f"fits (2 r^S_F = {2 * rsf:.2f} m); reshaping anyway as the mission asks")
        # photographed surfaces need every UAV at least d_min away, not only r_Q + margin
        margin = c.planning_margin + (max(0.0, m.inspection.d_min - c.r_q) if g.inspect else 0.0)
        try:
            shape = design_shape(g.shape.value, m.offsets, gap_width=geo.width, r_q=c.r_q,
                                 spacing=m.min_spacing, margin=margin,
                                 rotation_angle=np.radians(rc.rotation_angle_deg), vertical_room=vertical_room)
        except ShapeError as exc:
            problems.append(_gap_problem(f"{where}.shape", g.shape.value, str(exc)))
            continue
        gaps.append({"geo": geo, "labels": g.between, "shape": shape,
                     "inspect": [m.obstacle_index(s) for s in g.inspect], "field": where})
    if problems:
        raise MissionError(m.name, problems)

    # order along start -> goal, point each axis the way of travel
    sg = goal[:2] - start[:2]
    gaps.sort(key=lambda g: float(np.dot(g["geo"].iwp - start[:2], sg)))
    prev = start[:2]
    for j, g in enumerate(gaps):
        nxt = gaps[j + 1]["geo"].iwp if j + 1 < len(gaps) else goal[:2]
        axis = g["geo"].axis
        if np.dot(axis, nxt - prev) < 0:
            axis = -axis
        g["axis"] = axis
        g["iwp"] = g["geo"].iwp
        g["width"] = g["geo"].width
        prev = g["iwp"]
        for name, pt in (("approach", g["iwp"] - rc.approach_distance * axis),
                         ("departure", g["iwp"] + rc.departure_distance * axis)):
            if not (box[0] <= pt[0] <= box[1] and box[2] <= pt[1] <= box[3]):
                problems.append(_gap_problem(f"reconfiguration.{name}_distance", getattr(rc, f"{name}_distance"),
                                             f"puts the {name} point of gap {'-'.join(g['labels'])} at "
                                             f"({pt[0]:.1f}, {pt[1]:.1f}) m, outside the workspace"))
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
                          gaps=[{k: g[k] for k in ("iwp", "axis", "width", "labels", "shape", "inspect")} for g in gaps],
                          waypoints=m.planner.waypoints, z_band=z_band, box=box,
                          lateral_range=m.planner.lateral_range, approach=rc.approach_distance,
                          departure=rc.departure_distance, transition=rc.transition_distance,
                          sample_spacing=m.planner.sample_spacing)

    # r^S_{l,k}: obstacle radius + UAV safe radius + the formation's half-width at sample l
    half_width = np.full(layout.u_samples.size, rf)
    for j, gp in enumerate(layout.gaps):
        half_width += layout.blend[j] * (gp.shape.lateral_half_width - rf)
    hw_mid = 0.5 * (half_width[1:] + half_width[:-1])
    true = obstacles[None, :, 2] + c.r_q + hw_mid[:, None] if obstacles.size else np.zeros((hw_mid.size, 0))
    plan_sr = true + c.planning_margin

    candidates = find_iwps(obstacles, c.r_q, rsf) if obstacles.size else []
    iwps = np.array([g.iwp for g in layout.gaps]).reshape(-1, 2)
    return PlanningProblem(mission=m, layout=layout, obstacles=obstacles, safe_radius_plan=plan_sr,
                           safe_radius_true=true, z_band=z_band, z_band_true=z_band_true, iwps_xy=iwps, candidate_gaps=candidates,
                           notes=notes)


OPTIMISERS = {"theta": theta_pso, "cartesian": cartesian_pso}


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
    kwargs = {"w": p.w, "c1": p.c1, "c2": p.c2, "w_end": p.w_end} if optimiser == "theta" else {}
    t0 = time.perf_counter()
    res = OPTIMISERS[optimiser](problem.cost, problem.lower, problem.upper, particles=p.particles,
                                iterations=p.iterations, rng=rng, callback=callback, **kwargs)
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
                                                           m.planner.beta, m.planner.beta_r)[0]),
                        history=res.history, planning_time_s=elapsed, optimiser=optimiser,
                        feasible=not reasons, reasons=reasons, result=res)
