"""``formation-gcs plan``: plan a mission and write its files."""

from __future__ import annotations

from pathlib import Path

from planning.mission_files import load_mission

from .common import EXIT_INFEASIBLE, EXIT_OK, print_refusal, writable_dir


def _cmd_plan(args) -> int:
    from ..plan.plan_bundle import plan_file, write_bundle
    from ..plan.plan_output import write_outputs

    load_mission(args.mission)  # bad input before the output folder is touched
    writable_dir(args.out, "--out")
    mp = plan_file(args.mission, seed=args.seed)
    mission = mp.mission
    files = write_outputs(mp, Path(args.out), plots=not args.no_plots)
    files.append(write_bundle(mp, Path(args.out), files))
    p = mp.plan
    print(f"mission {mission.name}: {'FEASIBLE' if mp.feasible else 'INFEASIBLE'}")
    print(f"  θ-PSO: {mission.planner.particles} particles x {mission.planner.iterations} iterations, "
          f"{p.layout.dimension} dimensions, planning time {p.planning_time_s:.3f} s")
    print("  cost J = {:.3f} (J1 {:.2f} m, J2 {:.3g}, J3 {:.3g} m, JR {:.2f} m, JT {:.2f} m)".format(
        p.cost, p.terms["J1"], p.terms["J2"], p.terms["J3"], p.terms["JR"], p.terms.get("JT", 0.0)))
    for g in p.layout.gaps:
        print(f"  IWP {'-'.join(g.labels)} at ENU ({g.iwp[0]:.2f}, {g.iwp[1]:.2f}) m, gap {g.width:.2f} m, "
              f"shape {g.shape.kind}")
    for tr in mp.trajectories.transitions:
        print(f"  transition {tr.shape.kind}: t1 {tr.t1:.2f} s, t2 {tr.t2:.2f} s, t3 {tr.t3:.2f} s, t4 {tr.t4:.2f} s")
    c = mp.check
    print(f"  trajectories: min separation {c.min_separation_m:.2f} m, max pair distance {c.max_pair_distance_m:.2f} m, "
          f"min obstacle clearance {c.min_obstacle_clearance_m:.2f} m, altitude {c.altitude_range_m[0]:.2f}-"
          f"{c.altitude_range_m[1]:.2f} m, max speed {c.max_speed_mps:.2f} m/s")
    rp = mp.return_proof
    pair, clear = rp.worst_pair, rp.worst_clearance
    print(f"  return proven from {rp.abort_points} abort points: RTL heights {', '.join(f'{h:g}' for h in rp.heights)} m, "
          f"FS_GCS_TIMEOUT {', '.join(f'{t:g}' for t in rp.fs_gcs_timeouts)} s; worst pair {rp.worst_pair_m:.2f} m "
          f"(UAV{pair['uavs'][0]} & UAV{pair['uavs'][1]}, {pair['scenario']} at t {pair['t_abort']:.1f} s; limit "
          f"{rp.pair_limit_m:.2f} m), worst obstacle clearance {rp.worst_clearance_m:.2f} m "
          f"(UAV{clear['uav']}, {clear['obstacle']!r}; limit {rp.obstacle_limit_m:.2f} m)" if pair and clear else
          f"  return proven from {rp.abort_points} abort points")
    if mp.repair.rounds:
        print(f"  return repair: {mp.repair.describe()} (planning.repair)")
    for w in rp.warnings[:5]:
        print(f"  WARNING (one vehicle's link lost): {w}")
    if rp.brake_windows:
        print("  brake windows (FS_GCS_ENABLE 7: a GCS lost there leaves every vehicle hovering under the overhead "
              f"for its own pilot): {', '.join(f'{a:.1f}-{b:.1f}' for a, b in rp.brake_windows)} s")
    for w in rp.hover_warnings[:5]:
        print(f"  WARNING (GCS lost in a brake window): {w}")
    cp = mp.capture
    if cp.surfaces:
        insp = mission.inspection
        per_uav = ", ".join(f"UAV{n} {len(cp.for_uav(n))}" for n in range(1, mp.trajectories.n_uavs + 1))
        print(f"  pictures: {len(cp.shots)} planned ({per_uav}), "
              f"every {insp.camera.interval_s:g} s within {insp.d_min + insp.standoff_margin:g}-"
              f"{insp.d_max - insp.standoff_margin:g} m of a surface, GSD <= {insp.gsd_max_mm:g} mm/px")
        for s in cp.surfaces:
            print(f"  surface {s.describe()}")
        for w in cp.warnings:
            print(f"  WARNING (coverage): {w.removeprefix('inspection: ')}")
        print("  note: in flight each vehicle yaws toward its surface, pitches its gimbal and triggers its camera "
              "at these pictures on the mission clock (photos.csv in the flight log); the coverage above is the "
              "plan's, not yet judged on the pictures taken")
    for note in p.problem.notes:
        print(f"  note: {note}")
    if not mp.feasible:
        print_refusal(mp)
        if mp.plan.feasible and mp.check.feasible and not mp.return_proof.feasible and not args.no_suggest:
            _suggest(mp, args)
    print(f"  plan digest {mp.provenance.digest} (fly this plan with: --plan {args.out})")
    print(f"  wrote {len(files)} files to {args.out}")
    return EXIT_OK if mp.feasible else EXIT_INFEASIBLE


def _suggest(mp, args) -> None:
    """The smallest single change that gives a provable plan (planning.suggest), on stderr with the refusal."""
    import sys

    from planning.suggest import suggest_change

    from ..plan.mission_plan import plan_mission

    def judge(variant):
        planned = plan_mission(variant, seed=args.seed)
        return [] if planned.feasible else planned.reasons or ["infeasible"]

    print(f"  searching for the smallest change that gives a provable plan (at most {args.suggest_s:g} s; "
          "--no-suggest skips it) ...", file=sys.stderr, flush=True)
    found = suggest_change(mp.mission, judge, budget_s=args.suggest_s)
    print(f"  to make it provable: {found.describe()}", file=sys.stderr)


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan a mission and write plan/report/trajectories/plots")
    p.add_argument("mission", type=Path)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--seed", type=int, default=None, help="override the mission's planner.seed")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-suggest", action="store_true",
                   help="when the return proof refuses the plan, do not search for the change that would pass")
    p.add_argument("--suggest-s", type=float, default=180.0, metavar="S",
                   help="at most this many seconds searching for that change (default 180)")
    p.set_defaults(func=_cmd_plan)
