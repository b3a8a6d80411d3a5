"""Figures of a rehearsal: the distribution of every run's true minimum separation against
2 r_Q and the abort limit, and the plan view with each run's true centroid track and where the
aborts happened.  PNG, matplotlib's Agg backend; ENU metres."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..records.ground_truth import read_truth
from ..plan.mission_plan import MissionPlan
from ..plan.plots import draw_obstacles, finish_plan_view, plt, save_figure


def write_rehearsal_plots(mp: MissionPlan, report: dict, out: Path) -> list[Path]:
    runs = report["runs"]
    lim = report["totals"]["limits"]
    files = []

    fig, ax = plt.subplots(figsize=(8, 4.5))
    seps = [(r["run"], (r.get("truth") or {}).get("min_separation_m"), r) for r in runs]
    seps = [(i, s, r) for i, s, r in seps if s is not None]
    if seps:
        vals = np.array([s for _, s, _ in seps])
        bins = max(5, min(30, len(vals)))
        ax.hist(vals, bins=bins, color="tab:blue", alpha=0.6, label=f"true min separation ({len(vals)} runs)")
        for i, s, r in seps:
            ax.plot(s, 0, "|", ms=18, color="tab:red" if r.get("failures") else "k")
    ax.axvline(lim["two_r_q_m"], color="tab:red", lw=2, label=f"2 r_Q = {lim['two_r_q_m']:.2f} m (contact)")
    ax.axvline(lim["abort_separation_m"], color="tab:orange", lw=2, ls="--",
               label=f"abort limit {lim['abort_separation_m']:.2f} m")
    ax.axvline(lim["planned_min_separation_m"], color="0.3", lw=1, ls=":",
               label=f"planned min {lim['planned_min_separation_m']:.2f} m")
    ax.set_xlabel("smallest true distance between two UAVs in the run (m)")
    ax.set_ylabel("runs")
    ax.set_title(f"{mp.mission.name}: rehearsal, {len(runs)} runs, {report['conditions']['wind_spec']} wind")
    ax.legend(fontsize=8)
    files.append(save_figure(fig, out / "separation.png"))

    m, traj = mp.mission, mp.trajectories
    e0, e1, n0, n1 = m.workspace.bounds_enu()
    fig, ax = plt.subplots(figsize=(9, 7))
    ax.add_patch(plt.Rectangle((e0, n0), e1 - e0, n1 - n0, fill=False, ls="--", color="0.5"))
    draw_obstacles(ax, m)
    ax.plot(traj.centroid[:, 0], traj.centroid[:, 1], "k-", lw=1.5, label="planned centroid")
    for r in runs:
        folder = Path(r["folder"]) / "truth"
        truths = [read_truth(p, int(p.stem.split("-")[1]), m) for p in sorted(folder.glob("truth-*.csv"))]
        if len(truths) >= 2:
            t0 = max(tr.t[0] for tr in truths)
            t1 = min(tr.t[-1] for tr in truths)
            grid = np.arange(t0, t1, 0.5)
            c = np.mean([np.stack([np.interp(grid, tr.t, tr.enu[:, k]) for k in range(2)], axis=1) for tr in truths],
                        axis=0)
            ax.plot(c[:, 0], c[:, 1], lw=0.6, color="tab:red" if r.get("failures") else "0.6", alpha=0.8)
        if r.get("abort_at_enu"):
            x, y = r["abort_at_enu"][:2]
            ax.plot(x, y, "x", ms=10, mew=2, color="tab:orange")
            ax.annotate(f"run {r['run']}: {r.get('abort_rule')}", (x, y), xytext=(5, -10 - 9 * (r["run"] % 4)),
                        textcoords="offset points",
                        fontsize=7, color="tab:orange")
    ax.plot([], [], "x", color="tab:orange", label="abort (true centroid)")
    ax.plot([], [], color="0.6", label="true centroid of a run")
    files.append(finish_plan_view(fig, ax, f"{m.name}: where the rehearsal's runs flew and aborted",
                                  out / "aborts.png"))
    return files
