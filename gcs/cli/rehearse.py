"""``formation-gcs rehearse``: N simulated flights of one plan in the day's conditions.

``--fast`` flies them on simulated time (a run a core), ``--cluster ADDRESS`` on a Dask cluster's
workers (:mod:`gcs.rehearsal.fast_runs`); every run is judged on ground truth alike, and each
record's replay command flies it again in real time.

Exit 0: every run flew and none failed (aborts are results, not failures); 6: a run failed on
ground truth (true separation below 2 r_Q, an obstacle struck, a crash) or could not be flown;
2 bad input; 3 the mission's plan is infeasible.
"""

from __future__ import annotations

import asyncio
import sys
import time
from pathlib import Path

from .common import (EXIT_INFEASIBLE, EXIT_OK, BadInput, add_conditions_arguments, add_plan_arguments,
                     add_positioning_arguments, check_plan_arguments, conditions_from, print_refusal, writable_dir)


def _faults(args, n_uavs: int) -> list[str] | str | None:
    from ..sim.simulator import check_base_faults, check_fault_vehicles, parse_fault

    specs = args.faults or []
    if not specs:
        return None
    if "random" in specs:
        if len(specs) > 1:
            raise BadInput("--faults random draws one fault a run; it does not go with other --faults specs")
        return "random"
    faults = [parse_fault(s) for s in specs]
    check_fault_vehicles(faults, n_uavs)
    check_base_faults(faults, args.rtk_base)
    return [f.to_spec() for f in faults]


def _plan(args, out: Path):
    """The plan every run flies and the bundle folder it is in (written under OUT/plan from a
    mission file, so the runs and their replay commands name one bundle)."""
    from ..plan.plan_bundle import load_bundle, plan_file, write_bundle
    from ..plan.plan_output import write_outputs

    if args.plan is not None:
        if args.replan:
            raise BadInput("rehearse --plan DIR flies the bundle as it is; plan it again to rehearse a new plan")
        return load_bundle(args.plan), Path(args.plan)
    mp = plan_file(args.mission)
    folder = out / "plan"
    files = write_outputs(mp, folder, plots=not args.no_plots)
    write_bundle(mp, folder, files)
    return mp, folder


class _Progress:
    """Runs done, running and the running tally: a rich progress bar on a terminal, else a line a run."""

    def __init__(self, total: int):
        self.bar = None
        if sys.stdout.isatty():
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self.bar = Progress(TextColumn("rehearsal"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                TextColumn("{task.description}"))
            self.task = self.bar.add_task("starting", total=total)
            self.bar.start()

    def say(self, text: str) -> None:
        if self.bar is not None:
            self.bar.console.print(text, markup=False, highlight=False)
        else:
            print(text, flush=True)

    def started(self, spec, tally) -> None:
        fault = f", fault {spec.fault}" if spec.fault else ""
        if self.bar is not None:
            self.bar.update(self.task, description=tally.text())
        self.say(f"run {spec.index} started (seed {spec.seed}{fault}); {tally.text()}")

    def done(self, spec, rec, tally) -> None:
        t = rec.get("truth") or {}
        sep, clr = t.get("min_separation_m"), t.get("min_clearance_m")
        what = rec["outcome"] + (f" ({rec.get('abort_rule')})" if rec.get("outcome") == "aborted" else "")
        figs = (f", true min separation {sep:.2f} m, clearance {clr:.2f} m" if sep is not None and clr is not None
                else f": {rec.get('error')}" if rec.get("error") else "")
        lead = "FAILED " if rec.get("failures") else ""
        if self.bar is not None:
            self.bar.update(self.task, advance=1, description=tally.text())
        self.say(f"{lead}run {spec.index}: {what}{figs}; {tally.text()}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def _print_report(report: dict, out: Path) -> None:
    tot = report["totals"]
    for f in report["failures"]:
        print(f"FAILED run {f['run']}: " + "; ".join(str(w) for w in f["why"]))
        print(f"  replay alone: {f['replay']}")
    print(f"rehearsal of {report['mission']} (plan digest {str(report['plan_digest'])[:12]}), {tot['runs']} runs in "
          f"{report['wall_time_s']:.0f} s, {report['parallel']} at a time on {report.get('engine', 'real time')}, wind "
          f"{report['conditions']['wind_spec']}, GNSS {report['conditions']['gnss']}, battery "
          f"{report['conditions']['battery_pct']:g} %")
    flown = [r["sim_s"] for r in report["runs"] if r.get("sim_s")]
    if flown and report["wall_time_s"] > 0:
        print(f"  {sum(flown):.0f} simulated s flown in {report['wall_time_s']:.0f} s: "
              f"{sum(flown) / report['wall_time_s']:.0f}x real time over the campaign")
    print(f"  completed {tot['completed']}, aborted {tot['aborted']}"
          + (f" ({', '.join(f'{k} {v}' for k, v in tot['abort_rules'].items())})" if tot["abort_rules"] else "")
          + f", refused {tot['refused']}, crashed {tot['crashed']}, errors {tot['errors']}; FAILED {tot['failures']}")
    if tot.get("failure_rate_upper_95") is not None:
        print(f"  failure rate {tot['failures']}/{tot['runs']} = {100 * tot['failure_rate']:.1f} %; at 95 % confidence "
              f"below {100 * tot['failure_rate_upper_95']:.2f} % (one-sided Clopper-Pearson)")
    for key, label in (("true_min_separation_m", "true min separation"), ("true_min_clearance_m", "true min clearance"),
                       ("true_max_tracking_error_m", "true max tracking error")):
        p = tot.get(key)
        if p:
            print(f"  {label}: min {p['min']:.2f}, p5 {p['p5']:.2f}, median {p['p50']:.2f}, max {p['max']:.2f} m")
    lim = tot["limits"]
    print(f"  limits: 2 r_Q {lim['two_r_q_m']:.2f} m, abort below {lim['abort_separation_m']:.2f} m, strike below "
          f"{lim['strike_clearance_m']:.2f} m clearance")
    if tot.get("max_abs_t_deviation_s") is not None:
        print(f"  t1-t4: largest deviation from plan {tot['max_abs_t_deviation_s']:.2f} s")
    if tot["not_real_time_runs"]:
        print(f"  WARNING: runs {tot['not_real_time_runs']} streamed setpoints below 18 Hz (the machine was too "
              "busy: lower --parallel)")
    for key, label, fig in (("worst_by_separation", "closest pair", "min_separation_m"),
                            ("worst_by_clearance", "closest to a surface", "min_clearance_m")):
        for w in (tot.get(key) or [])[:1]:  # the worst; rehearsal.json lists the next ones too
            print(f"  {label}: run {w['run']} {w[fig]:.2f} m ({w['outcome']}"
                  + (f", {w['abort_rule']}" if w.get("abort_rule") else "") + ")")
            print(f"    replay: {w['replay']}")
            print(f"    in the UI: {w['replay_tui']}")
    print(f"  report {out / 'rehearsal.json'}")


CONNECT_S = 20.0  # s a Dask scheduler has to answer


def _connect(address: str):
    """A Dask client of the scheduler at ``address`` (``tcp://HOST:PORT``); BadInput when none answers."""
    try:
        from distributed import Client
    except ImportError:
        raise BadInput("--cluster needs Dask's distributed package (pip install distributed)") from None
    try:
        return Client(address, timeout=CONNECT_S)
    except (OSError, TimeoutError) as exc:
        raise BadInput(f"--cluster {address}: no Dask scheduler answered within {CONNECT_S:.0f} s ({exc})") from None


def _rehearse_fast(mp, bundle, specs, conditions, parallel: int, client, progress) -> list[dict]:
    """The runs on simulated time: on this machine's cores (a process pool), or on the cluster of
    ``client`` (the bundle's files scattered once to every worker)."""
    from ..rehearsal.fast_runs import ShippedBundle, bundle_files, local_executor, rehearse_fast

    if client is not None:
        files = ShippedBundle(client, bundle_files(bundle))
        return asyncio.run(rehearse_fast(mp, bundle, specs, conditions, client.get_executor(), parallel=parallel,
                                         files=files, on_start=progress.started, on_done=progress.done))
    with local_executor(parallel, plan=mp, bundle=bundle) as pool:  # the plan checked here: not again a process
        return asyncio.run(rehearse_fast(mp, bundle, specs, conditions, pool, parallel=parallel,
                                         on_start=progress.started, on_done=progress.done))


def _cmd_rehearse(args) -> int:
    from ..link.mavsdk_runtime import exit_now_if_left_alive
    from ..exit_codes import EXIT_REHEARSAL_FAILED, EXIT_SIGINT
    from ..rehearsal.campaign import max_parallel, plan_runs, rehearse, usable_cores, write_report

    check_plan_arguments(args)
    if args.runs < 1:
        raise BadInput(f"--runs {args.runs}: at least 1 run")
    if args.parallel is not None and args.parallel < 1:
        raise BadInput(f"--parallel {args.parallel}: at least 1")
    fast = args.fast or args.cluster is not None
    if fast and args.rtk_base:
        raise BadInput("--fast and --cluster fly on simulated time, which has no simulated RTK base: drop --rtk-base "
                       "(or rehearse RTK corrections in real time, without --fast)")
    if args.cluster is None:
        cap = usable_cores() if fast else max_parallel()
        parallel = args.parallel if args.parallel is not None else (cap if fast else 1)
        if parallel > cap:
            how = "a run a core on simulated time" if fast else "1.5 runs a core in real time"
            print(f"warning: --parallel {parallel} is more than this machine flies at once ({cap}: {how}); flying "
                  f"{cap} at a time", file=sys.stderr)
            parallel = cap
        parallel = min(parallel, args.runs)
    conditions = conditions_from(args)
    out = writable_dir(args.out, "--out")
    if args.plan is None and args.faults:
        # bad --faults are bad input now, not after the planning and the return proof (seconds),
        # as run says them; a bundle's vehicles are counted once it is checked, below
        from planning.mission_files import load_mission

        _faults(args, load_mission(args.mission).offsets.shape[0])
    mp, bundle = _plan(args, out)
    if not mp.feasible:
        print_refusal(mp, "; nothing to rehearse", limit=20)
        return EXIT_INFEASIBLE
    faults = _faults(args, mp.trajectories.n_uavs)
    specs = plan_runs(args.runs, args.seed, faults, mp, out, args.sim_param)
    client = _connect(args.cluster) if args.cluster is not None else None
    if client is not None:
        parallel = min(args.runs, max(1, sum(client.nthreads().values())))
    engine = (f"cluster {args.cluster}" if client is not None else "simulated time on this machine" if fast
              else "real time")
    print(f"rehearsing {mp.mission.name} (plan digest {mp.provenance.short}, bundle {bundle}): {args.runs} run(s), "
          f"{parallel} at a time on {engine}, wind {conditions.wind.to_spec()}, GNSS {conditions.gnss}, battery "
          f"{conditions.battery_pct:g} %" + (f", faults {faults if faults == 'random' else ' '.join(faults)}"
                                              if faults else ""), flush=True)
    progress = _Progress(len(specs))
    t0 = time.monotonic()
    try:
        if fast:
            if client is None:
                from ..runs.fast_flight import yield_cpu_to_real_time

                yield_cpu_to_real_time()  # the pool's processes start from this one, as nice as it
            records = _rehearse_fast(mp, bundle, specs, conditions, parallel, client, progress)
        else:
            records = asyncio.run(rehearse(mp, bundle, specs, conditions, parallel=parallel, rtk_base=args.rtk_base,
                                           on_start=progress.started, on_done=progress.done))
    except KeyboardInterrupt:
        progress.close()
        print("interrupted: the runs under way were aborted and landed" if not fast else
              "interrupted: the runs under way were given up", file=sys.stderr)
        return EXIT_SIGINT
    finally:
        if client is not None:
            client.close()
    progress.close()
    report = write_report(out, mp, bundle, records, conditions, faults=faults, seed=args.seed, parallel=parallel,
                          wall_s=time.monotonic() - t0, engine=engine)
    if not args.no_plots:
        from ..rehearsal.plots import write_rehearsal_plots

        for p in write_rehearsal_plots(mp, report, out):
            print(f"  figure {p}")
    _print_report(report, out)
    code = EXIT_REHEARSAL_FAILED if report["failures"] else EXIT_OK
    exit_now_if_left_alive(code)
    return code


def register(sub) -> None:
    p = sub.add_parser("rehearse", help="fly one plan N times on the simulated fleet in the day's conditions, "
                                        "judged on ground truth")
    add_plan_arguments(p)
    p.add_argument("--runs", type=int, required=True, help="number of simulated flights")
    p.add_argument("--parallel", type=int, default=None,
                   help="flights at once (default 1 in real time, a core each with --fast; capped at what the machine "
                        "flies: 1.5 a core in real time, 1 a core on simulated time)")
    p.add_argument("--fast", action="store_true",
                   help="fly the runs on simulated time, the simulated fleet in each worker's process: as fast as the "
                        "cores allow (the same GCS logic through pymavlink instead of MAVSDK and UDP); each run's "
                        "replay command flies it again in real time")
    p.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="fly the runs on simulated time on the workers of the Dask scheduler at ADDRESS "
                        "(tcp://HOST:PORT): the plan bundle is sent to each worker once, results come back as they "
                        "finish, a run whose worker dies is flown again elsewhere")
    p.add_argument("--faults", action="append", default=[], metavar="SPEC|random",
                   help="a fault every run gets (KIND:SYSID@T[+D],…, T on the mission clock; repeatable), or "
                        "'random': one fault a run drawn from a stated list at a random time")
    p.add_argument("--seed", type=int, default=1, help="run i flies with --sim-seed SEED+i-1 (wind, GNSS noise) and "
                                                       "draws its random fault from (SEED, i)")
    p.add_argument("--out", type=Path, required=True, help="folder for rehearsal.json, the figures and every run")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--sim-param", action="append", default=[], metavar="NAME=VALUE",
                   help="simulated vehicles' parameter at boot (as the real fleet has it), e.g. LAND_SPEED=150")
    add_positioning_arguments(p, flying=False)
    add_conditions_arguments(p)
    p.set_defaults(func=_cmd_rehearse)
