"""PNG figures of a plan, like the paper's: plan view, 3-D view, altitude/speed vs time,
convergence.  Uses matplotlib's non-interactive Agg backend."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .mission_plan import MissionPlan  # noqa: E402

COLOURS = ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown"]


def uav_colour(n: int) -> str:
    return COLOURS[n % len(COLOURS)]


def draw_obstacles(ax, m) -> None:
    """Plan view of every solid: cylinders filled, prisms filled lighter, slabs (overhead) hatched."""
    for o in m.site().solids:
        label = o.label
        if o.shape == "cylinder":
            ax.add_patch(plt.Circle(o.centre, o.radius, color="0.35", zorder=2))
            at = o.centre
        else:
            xy = np.asarray(o.polygon.exterior.coords)
            slab = o.shape == "slab"
            ax.add_patch(plt.Polygon(xy, closed=True, zorder=1 if slab else 2, fill=not slab, color="0.6",
                                     hatch="//" if slab else None, lw=0.8, alpha=0.8))
            at = tuple(xy[:-1].mean(axis=0))
            if slab:
                label = f"{o.label} ({o.base:g}-{o.top:g} m)"
        ax.annotate(label, at, xytext=(4, 4), textcoords="offset points", fontsize=8)


def draw_obstacles_3d(ax3, m) -> None:
    """3-D outline of every solid: a cylinder's axis and rims, a polygon's top and base outlines and
    its vertical edges."""
    th = np.linspace(0, 2 * np.pi, 24)
    for o in m.site().solids:
        if o.shape == "cylinder":
            x, y = o.centre
            for z in (0.0, o.top):
                ax3.plot(x + o.radius * np.cos(th), y + o.radius * np.sin(th), z, color="0.5", lw=0.5)
            ax3.plot([x, x], [y, y], [0, o.top], color="0.4", lw=1.5)
            continue
        xy = np.asarray(o.polygon.exterior.coords)
        for z in (o.base, o.top):
            ax3.plot(xy[:, 0], xy[:, 1], z, color="0.45", lw=0.8)
        for x, y in xy[:-1]:
            ax3.plot([x, x], [y, y], [o.base, o.top], color="0.45", lw=0.8)


def write_plots(mp: MissionPlan, out: Path) -> list[Path]:
    m, traj, plan = mp.mission, mp.trajectories, mp.plan
    e0, e1, n0, n1 = m.workspace.bounds_enu()
    files = []

    fig, ax = plt.subplots(figsize=(9, 7))
    ax.add_patch(plt.Rectangle((e0, n0), e1 - e0, n1 - n0, fill=False, ls="--", color="0.5"))
    draw_obstacles(ax, m)
    ax.plot(plan.samples[:, 0], plan.samples[:, 1], "k-", lw=1, label="centroid path")
    ax.plot(plan.nodes[:, 0], plan.nodes[:, 1], "k.", ms=6, label="waypoints")
    for n in range(traj.n_uavs):
        ax.plot(traj.pos[n, :, 0], traj.pos[n, :, 1], color=uav_colour(n), lw=0.8, label=f"UAV{n + 1}")
    for g in plan.problem.layout.gaps:
        ax.plot(*g.iwp, "m*", ms=12, label=f"IWP {'-'.join(g.labels)} ({g.shape.kind})")
    files.append(finish_plan_view(fig, ax, f"{m.name}: plan view", out / "plan_view.png"))

    fig = plt.figure(figsize=(9, 7))
    ax3 = fig.add_subplot(projection="3d")
    draw_obstacles_3d(ax3, m)
    for n in range(traj.n_uavs):
        ax3.plot(traj.pos[n, :, 0], traj.pos[n, :, 1], traj.pos[n, :, 2], color=uav_colour(n), lw=0.8, label=f"UAV{n + 1}")
    ax3.set_xlabel("east (m)")
    ax3.set_ylabel("north (m)")
    ax3.set_zlabel("up (m)")
    ax3.set_title(f"{m.name}: 3-D view")
    ax3.legend(fontsize=7)
    files.append(save_figure(fig, out / "view_3d.png"))

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for n in range(traj.n_uavs):
        a1.plot(traj.t, traj.pos[n, :, 2], color=uav_colour(n), label=f"UAV{n + 1}")
        a2.plot(traj.t, np.linalg.norm(traj.vel[n, :, :2], axis=-1), color=uav_colour(n), label=f"UAV{n + 1}")
    for tr in traj.transitions:
        for name, tv in tr.times.items():
            for a in (a1, a2):
                a.axvline(tv, color="0.5", ls=":", lw=0.8)
            a1.annotate(name, (tv, a1.get_ylim()[1]), fontsize=7, ha="center", va="bottom")
    a1.axhline(m.constraints.z_min, color="k", ls="--", lw=0.6)
    a1.axhline(m.constraints.z_max, color="k", ls="--", lw=0.6)
    a1.set_ylabel("altitude (m)")
    a2.set_ylabel("ground speed (m/s)")
    a2.set_xlabel("mission time (s)")
    a1.legend(fontsize=7)
    a1.set_title(f"{m.name}: altitude and ground speed")
    files.append(save_figure(fig, out / "altitude_speed.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(np.arange(plan.history.size), plan.history)
    ax.set_xlabel("iteration")
    ax.set_ylabel("best cost J")
    ax.set_title(f"{m.name}: {plan.optimiser}-PSO convergence")
    files.append(save_figure(fig, out / "convergence.png"))
    return files


def finish_plan_view(fig, ax, title: str, path: Path) -> Path:
    """Equal-axes ENU plan view: labels, title, legend, saved to ``path``."""
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="best")
    return save_figure(fig, path)


def save_figure(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
