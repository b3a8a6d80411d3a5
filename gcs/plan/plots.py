"""PNG figures of a plan, like the paper's: plan view, 3-D view, altitude/speed vs time,
convergence; and the inspected surfaces' coverage.  Uses matplotlib's non-interactive Agg backend."""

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
    cov = write_coverage_plot(mp, out)
    return files + ([cov] if cov else [])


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


def write_flown_coverage_plot(mp: MissionPlan, flown_views: list[np.ndarray], out: Path) -> Path | None:
    """coverage_flown.png: per inspected surface, its band unrolled (the way round against height)
    as planned and as flown, each cell coloured by the pictures that count it, the covered ones
    (enough views) ringed; ``flown_views``: the flight's views per cell of each surface."""
    cp = mp.capture
    if not cp.surfaces:
        return None
    k = len(cp.surfaces)
    fig, axes = plt.subplots(k, 2, figsize=(11, 3.0 * k), squeeze=False, sharey="row")
    for j, (row, s) in enumerate(zip(axes, cp.surfaces)):
        band, need = s.band, s.views_needed
        for a, views, what in ((row[0], s.views, "planned"), (row[1], flown_views[j], "flown")):
            cover = float(band.areas[views >= need].sum() / band.areas.sum()) if band.areas.sum() > 0 else 0.0
            sc = a.scatter(band.along, band.z, c=np.minimum(views, 2 * need), cmap="viridis", vmin=0, vmax=2 * need,
                           marker="s", s=18)
            ok = views >= need
            a.scatter(band.along[ok], band.z[ok], facecolors="none", edgecolors="w", marker="s", s=18, lw=0.4)
            a.set_title(f"{s.surface} {what}: {cover:.0%} covered", fontsize=9)
            a.set_xlabel("way round the band (m)")
        row[0].set_ylabel("height (m)")
        fig.colorbar(sc, ax=row[1], label=f"pictures (covered: >= {need})")
    return save_figure(fig, out / "coverage_flown.png")


def write_coverage_plot(mp: MissionPlan, out: Path) -> Path | None:
    """coverage.png: per inspected surface, its band unrolled (the way round against height), each
    cell coloured by the pictures that count it, the covered ones (enough views) ringed; beside
    it a plan view of the pictures' positions with a line to where each looks."""
    cp, m = mp.capture, mp.mission
    if not cp.surfaces:
        return None
    k = len(cp.surfaces)
    fig, axes = plt.subplots(k, 2, figsize=(11, 3.2 * k), squeeze=False,
                             gridspec_kw={"width_ratios": [1.6, 1]})
    for j, (row, s) in enumerate(zip(axes, cp.surfaces)):
        a, b = row
        band = s.band
        need = s.views_needed
        sc = a.scatter(band.along, band.z, c=np.minimum(s.views, 2 * need), cmap="viridis", vmin=0, vmax=2 * need,
                       marker="s", s=18)
        ok = s.views >= need
        a.scatter(band.along[ok], band.z[ok], facecolors="none", edgecolors="w", marker="s", s=18, lw=0.4)
        fig.colorbar(sc, ax=a, label=f"pictures (covered: >= {need})")
        a.set_xlabel("way round the band (m)")
        a.set_ylabel("height (m)")
        a.set_title(f"{s.surface}: {s.coverage:.0%} covered, {s.pictures} pictures", fontsize=9)
        shots = [x for x in cp.shots if x.target == j]  # this band's (a surface may be inspected twice)
        solid = band.solid
        draw_obstacles(b, m)
        for x in shots:
            yaw = np.radians(x.yaw_deg)
            b.plot([x.pos[0], x.pos[0] + x.range_m * np.sin(yaw)], [x.pos[1], x.pos[1] + x.range_m * np.cos(yaw)],
                   color=uav_colour(x.uav - 1), lw=0.5)
            b.plot(*x.pos[:2], ".", color=uav_colour(x.uav - 1), ms=4)
        x0, y0, x1, y1 = solid.bounds
        pad = m.inspection.d_max + 1.0
        b.set_xlim(x0 - pad, x1 + pad)
        b.set_ylim(y0 - pad, y1 + pad)
        b.set_aspect("equal")
        b.set_xlabel("east (m)")
        b.set_ylabel("north (m)")
        b.set_title(f"{s.surface}: where the pictures are taken", fontsize=9)
    return save_figure(fig, out / "coverage.png")
