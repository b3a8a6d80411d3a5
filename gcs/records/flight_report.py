"""The figures of a flight from its logs, as the paper shows its results: planned and flown paths,
inter-UAV distances over time against 2 r_Q, the abort limit and d_com, tracking error, altitude,
with t1-t4 (planned and actual) and the abort marked; PNGs and one self-contained HTML page.

Reads a ``--log`` folder (``events.jsonl``, ``telemetry-<sysid>.csv``, ``summary.json``) and, for
the simulated fleet, the vehicles' truth CSVs the session event names.  The plan is the one the
flight's digest names: its bundle, or its mission file planned again (used only if that gives the
same digest).  Times are seconds since the mission clock started (wall time), ENU metres.

With the flight's pictures (``photos.csv``, :mod:`gcs.flight.camera`) and its plan, the report adds each
inspected surface's coverage: planned, and achieved by the confirmed pictures where their vehicles
said they were and faced; the bands to fly again where the achieved coverage falls below the
mission's target; and ``coverage_flown.png``, each band unrolled as planned and as flown.  With
the pictures' files (a simulated flight's camera cards, or ``photos tag``'s ``images.csv``), a
contact sheet a surface (:mod:`gcs.records.contact_sheet`).
"""

from __future__ import annotations

import csv
import html
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planning.capture import band_coverage, band_views, where_short

from ..flight.camera import pictures_from_feedback
from .contact_sheet import write_contact_sheets
from .ground_truth import read_truth
from ..plan.mission_plan import MissionPlan
from ..plan.plots import (draw_obstacles, draw_obstacles_3d, finish_plan_view, plt, save_figure, uav_colour,
                    write_flown_coverage_plot)


class ReportError(ValueError):
    """A log folder that cannot be reported; the message names the folder and what is missing."""


@dataclass
class FlightLog:
    folder: Path
    summary: dict
    events: list[dict]
    telemetry: dict[int, dict[str, np.ndarray]]  # sysid -> column -> values (rows with a position)
    mission_start: float | None                  # epoch s
    truth: dict[int, object] = field(default_factory=dict)  # sysid -> ground_truth.Truth
    plan: MissionPlan | None = None
    plan_note: str = ""


def _float(v: str) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def read_log(folder: Path) -> FlightLog:
    folder = Path(folder)
    if not (folder / "summary.json").is_file():
        raise ReportError(f"{folder}: no summary.json (a --log folder of formation-gcs run or tui)")
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{folder}/summary.json cannot be read ({exc})") from None
    events = []
    if (folder / "events.jsonl").is_file():
        for line in (folder / "events.jsonl").read_text().splitlines():
            try:
                events.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    telemetry = {}
    for p in sorted(folder.glob("telemetry-*.csv")):
        with open(p, newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if r.get("east")]
        cols = ("t", "mission_t", "east", "north", "up", "sp_east", "sp_north", "sp_up", "tracking_error")
        telemetry[int(p.stem.split("-")[1])] = {c: np.array([_float(r.get(c)) for r in rows]) for c in cols}
    start = next((e["t"] for e in events if e.get("kind") == "mission_start"), None)
    return FlightLog(folder, summary, events, telemetry, start)


def attach_plan(log: FlightLog) -> None:
    """The plan the flight flew, found by its digest (bundle first, then the mission file)."""
    from ..plan.plan_bundle import PlanBundleError, load_bundle, plan_file

    prov = log.summary.get("plan") or {}
    digest = log.summary.get("plan_digest")
    tried = []
    if prov.get("bundle") and not prov.get("replaced"):
        try:
            log.plan = load_bundle(prov["bundle"])
            return
        except PlanBundleError as exc:
            tried.append(str(exc))
    path = ((prov.get("inputs") or {}).get("mission") or {}).get("path")
    if path and Path(path).is_file():
        mp = plan_file(path, seed=prov["inputs"]["planner"]["seed"])
        if mp.provenance.digest == digest:
            log.plan = mp
            return
        tried.append(f"the mission file {path} now plans to digest {mp.provenance.short}, the flight flew "
                     f"{str(digest)[:12]}")
    log.plan_note = "planned paths not drawn: " + ("; ".join(tried) if tried else "the flight's plan is not found")


def attach_truth(log: FlightLog) -> None:
    """The simulated vehicles' truth CSVs the session names (when they are still there)."""
    if log.plan is None:
        return
    session = next((e for e in log.events if e.get("kind") == "session"), {})
    for v in session.get("vehicles", []):
        p = v.get("truth_log")
        if p and Path(p).is_file():
            log.truth[int(v["sysid"])] = read_truth(Path(p), int(v["sysid"]), log.plan.mission)


def _marks(ax, log: FlightLog, with_labels: bool = False) -> None:
    """t1-t4 planned (dotted) and as flown (solid), and the abort, on a time axis."""
    s0 = log.mission_start
    for tr in log.summary.get("transitions", []):
        for k, v in tr.get("planned", {}).items():
            ax.axvline(v, color="tab:purple", ls=":", lw=0.8)
            if with_labels:
                ax.annotate(f"{k} plan", (v, 1.0), xycoords=("data", "axes fraction"), fontsize=6, rotation=90,
                            va="top", color="tab:purple")
    for e in log.events:
        if e.get("kind") == "transition" and s0 is not None:
            ax.axvline(e["t"] - s0, color="tab:purple", lw=0.8)
        if e.get("kind") == "abort" and s0 is not None:
            ax.axvline(e["t"] - s0, color="tab:red", lw=2)
            ax.annotate(f"ABORT ({e.get('rule')})", (e["t"] - s0, 0.02), xycoords=("data", "axes fraction"),
                        fontsize=7, color="tab:red", rotation=90, va="bottom")


def _flown(log: FlightLog, sysid: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(time since mission start, ENU (T, 3)) of what a vehicle flew: ground truth when there is
    one, else the GCS's telemetry."""
    s0 = log.mission_start or 0.0
    if sysid in log.truth:
        tr = log.truth[sysid]
        return tr.t - s0, tr.enu, "true"
    tel = log.telemetry[sysid]
    return tel["t"] - s0, np.stack([tel["east"], tel["north"], tel["up"]], axis=1), "GCS"


def write_figures(log: FlightLog, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = []
    mp = log.plan
    sysids = sorted(log.telemetry)
    flown = {s: _flown(log, s) for s in sysids}  # (time, ENU, kind) of each vehicle, read once
    # plan view
    fig, ax = plt.subplots(figsize=(9, 7))
    if mp is not None:
        m = mp.mission
        e0, e1, n0, n1 = m.workspace.bounds_enu()
        ax.add_patch(plt.Rectangle((e0, n0), e1 - e0, n1 - n0, fill=False, ls="--", color="0.5"))
        draw_obstacles(ax, m)
        for g in mp.plan.problem.layout.gaps:
            ax.plot(*g.iwp, "m*", ms=12, label=f"IWP {'-'.join(g.labels)} ({g.shape.kind})")
    for n, sysid in enumerate(sysids):
        if mp is not None and n < mp.trajectories.n_uavs:
            ax.plot(mp.trajectories.pos[n, :, 0], mp.trajectories.pos[n, :, 1], color=uav_colour(n), lw=0.8, ls="--",
                    label=f"UAV{n + 1} planned")
        _, p, kind = flown[sysid]
        ax.plot(p[:, 0], p[:, 1], color=uav_colour(n), lw=1.2, label=f"UAV{n + 1} flown ({kind})")
    for e in log.events:
        if e.get("kind") == "abort" and sysids:
            t = e["t"] - (log.mission_start or 0.0)
            pts = [np.array([np.interp(t, tt, p[:, k]) for k in range(2)]) for tt, p, _ in flown.values()]
            c = np.mean(pts, axis=0)
            ax.plot(*c, "rx", ms=12, mew=2, label=f"abort ({e.get('rule')})")
    files.append(finish_plan_view(fig, ax, f"{log.summary.get('mission')}: planned and flown", out / "plan_view.png"))
    # 3-D
    fig = plt.figure(figsize=(9, 7))
    ax3 = fig.add_subplot(projection="3d")
    for n, sysid in enumerate(sysids):
        if mp is not None and n < mp.trajectories.n_uavs:
            q = mp.trajectories.pos[n]
            ax3.plot(q[:, 0], q[:, 1], q[:, 2], color=uav_colour(n), lw=0.6, ls="--")
        _, p, _ = flown[sysid]
        ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=uav_colour(n), lw=1.0, label=f"UAV{n + 1}")
    if mp is not None:
        draw_obstacles_3d(ax3, mp.mission)
    ax3.set_xlabel("east (m)")
    ax3.set_ylabel("north (m)")
    ax3.set_zlabel("up (m)")
    ax3.set_title("3-D view (dashed: planned)")
    ax3.legend(fontsize=7)
    files.append(save_figure(fig, out / "view_3d.png"))
    # inter-UAV distances
    fig, ax = plt.subplots(figsize=(10, 4.5))
    series = flown
    if series:
        lo = max(v[0][0] for v in series.values())
        hi = min(v[0][-1] for v in series.values())
        grid = np.arange(lo, hi, 0.1)
        for a, b in itertools.combinations(sysids, 2):
            pa = np.stack([np.interp(grid, series[a][0], series[a][1][:, k]) for k in range(3)], axis=1)
            pb = np.stack([np.interp(grid, series[b][0], series[b][1][:, k]) for k in range(3)], axis=1)
            ax.plot(grid, np.linalg.norm(pa - pb, axis=1), lw=1, label=f"UAV{a}-UAV{b} ({series[a][2]})")
    if mp is not None:
        c, x = mp.mission.constraints, mp.mission.execution
        ax.axhline(2 * c.r_q, color="tab:red", lw=1.5, label=f"2 r_Q {2 * c.r_q:.2f} m")
        ax.axhline(2 * c.r_q + x.separation_abort_margin, color="tab:orange", ls="--",
                   label=f"abort below {2 * c.r_q + x.separation_abort_margin:.2f} m")
        ax.axhline(c.d_com, color="tab:blue", ls="--", label=f"d_com {c.d_com:.0f} m")
    _marks(ax, log, with_labels=True)
    ax.set_xlabel("time since the mission clock started (s)")
    ax.set_ylabel("distance (m)")
    ax.set_yscale("log")
    ax.set_ylim(bottom=0.5)
    ax.set_title("inter-UAV distances")
    ax.legend(fontsize=7, loc="upper right")
    files.append(save_figure(fig, out / "distances.png"))
    # tracking error and altitude
    for name, col, ylabel in (("tracking.png", "tracking_error", "tracking error (m)"), ("altitude.png", "up", "altitude (m)")):
        fig, ax = plt.subplots(figsize=(10, 4))
        s0 = log.mission_start or 0.0
        for n, sysid in enumerate(sysids):
            tel = log.telemetry[sysid]
            if col == "up":
                t, p, kind = flown[sysid]
                ax.plot(t, p[:, 2], color=uav_colour(n), lw=1, label=f"UAV{n + 1} flown ({kind})")
                if mp is not None and n < mp.trajectories.n_uavs:
                    ax.plot(mp.trajectories.t, mp.trajectories.pos[n, :, 2], color=uav_colour(n), ls="--", lw=0.8)
            else:
                ax.plot(tel["t"] - s0, tel[col], color=uav_colour(n), lw=1, label=f"UAV{n + 1}")
        if col == "up" and mp is not None:
            c = mp.mission.constraints
            ax.axhspan(c.z_min, c.z_max, color="tab:green", alpha=0.08, label="altitude band")
        _marks(ax, log)
        ax.set_xlabel("time since the mission clock started (s)")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7, loc="upper right")
        files.append(save_figure(fig, out / name))
    return files


def picture_coverage(log: FlightLog) -> list[dict] | None:
    """Per surface of the flight's capture plan: pictures planned and confirmed, coverage planned
    and achieved (0..1), where to fly again ("" when the target is met), and the flown views per
    cell; None without photos.csv or the plan."""
    path = log.folder / "photos.csv"
    if log.plan is None or not path.is_file():
        return None
    mp = log.plan
    cp, m = mp.capture, mp.mission
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("confirmed") == "1" and r.get("lat") and r.get("yaw_deg")]
    shots = {(s.uav, s.number): s for s in cp.shots}
    items, confirmed = [], {}
    for r in rows:
        shot = shots.get((int(r["uav"]), int(r["number"])))
        if shot is None:
            continue
        pitch = float(r["gimbal_pitch_asked_deg"]) if r.get("gimbal_pitch_asked_deg") else shot.pitch_deg
        items.append((shot.target, float(r["lat"]), float(r["lon"]), float(r["alt_rel_m"]), float(r["yaw_deg"]), pitch))
        confirmed[shot.target] = confirmed.get(shot.target, 0) + 1
    pictures = pictures_from_feedback(m, items)
    site = m.site()
    out = []
    for j, sc in enumerate(cp.surfaces):
        views, _ = band_views(m, site, sc.band, m.obstacle_index(sc.surface), pictures.get(j, []))
        cov, _seen = band_coverage(sc.band, views, sc.views_needed)
        again = where_short(sc.band, views >= sc.views_needed) or "all of it" if cov < cp.target - 1e-12 else ""
        out.append({"surface": sc.surface, "where": sc.where, "pictures_planned": sc.pictures,
                    "pictures_confirmed": confirmed.get(j, 0), "coverage_planned": round(sc.coverage, 4),
                    "coverage_achieved": round(cov, 4), "fly_again": again, "views": views})
    return out


def _cell(key: str, value, fmt: str = "{:.4g}") -> str:
    shown = "-" if value is None else fmt.format(value) if isinstance(value, (int, float)) else html.escape(str(value))
    raw = "" if value is None else html.escape(json.dumps(value))
    return f'<td data-key="{html.escape(key)}" data-value="{raw}">{shown}</td>'


def write_html(log: FlightLog, figures: list[Path], out: Path, pictures: list[dict] | None = None,
               sheets: list[tuple[str, Path, int]] | None = None) -> Path:
    s = log.summary
    rows = [("outcome", s.get("outcome")), ("abort_reason", s.get("abort_reason")), ("abort_rule", s.get("abort_rule")),
            ("abort_latency_ms", s.get("abort_latency_ms")), ("min_separation_m", s.get("min_separation_m")),
            ("max_pair_distance_m", s.get("max_pair_distance_m")), ("max_tracking_error_m", s.get("max_tracking_error_m")),
            ("return_min_separation_m", s.get("return_min_separation_m")), ("setpoint_rate_hz", s.get("setpoint_rate_hz")),
            ("setpoint_jitter_p99_ms", s.get("setpoint_jitter_p99_ms")), ("plan_digest", s.get("plan_digest"))]
    fence = s.get("fence") or {}
    if fence.get("described"):
        rows.append(("fence", fence["described"]))
        rows += [(f"fence_breach.{i}", f"{b['vehicle']}: {b['text']}" + (f", then {b['mode_after']}" if b.get("mode_after")
                                                                         else ""))
                 for i, b in enumerate(x for x in fence.get("breaches", []) if not x["cleared"])]
    summary_rows = "\n".join(f"<tr><th>{html.escape(k)}</th>{_cell(k, v)}</tr>" for k, v in rows)
    tr_rows = []
    for i, tr in enumerate(s.get("transitions", [])):
        for k, planned in tr.get("planned", {}).items():
            actual = tr.get("actual", {}).get(k)
            dev = None if actual is None else actual - planned
            tr_rows.append(f"<tr><th>{html.escape(tr['shape'])} {html.escape(tr['gap'])} {k}</th>"
                           f"{_cell(f'transitions.{i}.planned.{k}', planned, '{:.3f}')}"
                           f"{_cell(f'transitions.{i}.actual.{k}', actual, '{:.3f}')}"
                           f"<td>{'-' if dev is None else f'{dev:+.2f}'}</td></tr>")
    vehicles = "\n".join(f"<tr><th>{html.escape(k)}</th>{_cell(f'vehicles.{k}', v)}</tr>"
                         for k, v in (s.get("vehicles") or {}).items())
    pic_rows = ""
    for p in pictures or []:
        key = f"pictures.{p['surface']}"
        pic_rows += (f"<tr><th>{html.escape(p['surface'])} ({html.escape(p['where'])})</th>"
                     f"{_cell(key + '.planned', p['pictures_planned'])}{_cell(key + '.confirmed', p['pictures_confirmed'])}"
                     f"{_cell(key + '.coverage_planned', p['coverage_planned'], '{:.1%}')}"
                     f"{_cell(key + '.coverage_achieved', p['coverage_achieved'], '{:.1%}')}"
                     f"{_cell(key + '.fly_again', p['fly_again'] or None)}</tr>")
    pic_table = ("<h2>Pictures and coverage (achieved: the confirmed pictures, where their vehicles said they were)</h2>"
                 "<table><tr><th>surface</th><th>planned</th><th>confirmed</th><th>coverage planned</th>"
                 f"<th>coverage achieved</th><th>fly again</th></tr>{pic_rows}</table>") if pictures else ""
    sheet_html = "".join(f'<h3 data-key="contact_sheet.{html.escape(surf)}" data-value="{n}">{html.escape(surf)}: '
                         f'{n} picture(s)</h3><img src="{html.escape(p.name)}" alt="contact sheet {html.escape(surf)}">'
                         for surf, p, n in sheets or [])
    if sheet_html:
        sheet_html = "<h2>Contact sheet (the pictures as the cameras took them)</h2>" + sheet_html
    imgs = "\n".join(f'<figure><img src="{html.escape(p.name)}" alt="{html.escape(p.stem)}">'
                     f"<figcaption>{html.escape(p.stem.replace('_', ' '))}</figcaption></figure>" for p in figures)
    note = f"<p class=note>{html.escape(log.plan_note)}</p>" if log.plan_note else ""
    truth = ("ground truth of the simulated vehicles" if log.truth else "the GCS's telemetry (no ground truth found)")
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(str(s.get('mission')))}: flight report</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:1em auto}}table{{border-collapse:collapse;margin:1em 0}}
th,td{{border:1px solid #bbb;padding:3px 8px;text-align:left}}img{{max-width:100%}}.note{{color:#a60}}</style></head>
<body><h1>{html.escape(str(s.get('mission')))}: {html.escape(str(s.get('outcome')).upper())}</h1>
<p>Flown paths from {truth}; log folder {html.escape(str(log.folder))}.</p>{note}
<h2>Summary</h2><table>{summary_rows}</table>
<h2>t1&ndash;t4, planned and actual (mission clock, s)</h2>
<table><tr><th>point</th><th>planned</th><th>actual</th><th>deviation</th></tr>{''.join(tr_rows)}</table>
<h2>Vehicles</h2><table>{vehicles}</table>
{pic_table}
{sheet_html}
<h2>Figures</h2>{imgs}
</body></html>
"""
    path = out / "report.html"
    path.write_text(page)
    return path


def report_flight(folder: Path, out: Path) -> list[Path]:
    """Figures and report.html of one flight's log folder into ``out``."""
    log = read_log(folder)
    if not log.telemetry:
        raise ReportError(f"{folder}: no telemetry-<sysid>.csv with positions: nothing flew")
    attach_plan(log)
    attach_truth(log)
    figures = write_figures(log, out)
    pictures = picture_coverage(log)
    if pictures:
        flown = write_flown_coverage_plot(log.plan, [p["views"] for p in pictures], out)
        if flown is not None:
            figures.append(flown)
    sheets = write_contact_sheets(folder, out)
    return [*figures, *(p for _, p, _ in sheets), write_html(log, figures, out, pictures, sheets)]


def report_rehearsal(folder: Path, out: Path) -> list[Path]:
    """Every run of a rehearsal folder (its rehearsal.json) reported, and an index page."""
    data = json.loads((folder / "rehearsal.json").read_text())
    written, items = [], []
    for r in data.get("runs", []):
        log = Path(r["folder"]) / "log"
        if not (log / "summary.json").is_file():
            items.append(f"<li>run {r['run']}: {html.escape(str(r.get('outcome')))} (no log to report)</li>")
            continue
        dest = out / f"run-{r['run']:03d}"
        files = report_flight(log, dest)
        written += files
        items.append(f'<li><a href="{dest.name}/report.html">run {r["run"]}</a>: {html.escape(str(r.get("outcome")))}'
                     + (f" ({html.escape(str(r.get('abort_rule')))})" if r.get("abort_rule") else "")
                     + (" <b>FAILED</b>" if r.get("failures") else "") + "</li>")
    index = out / "index.html"
    index.write_text(f"<!doctype html><html lang=en><head><meta charset=utf-8><title>rehearsal</title></head><body>"
                     f"<h1>rehearsal of {html.escape(str(data.get('mission')))} ({len(items)} runs)</h1>"
                     f"<ul>{''.join(items)}</ul></body></html>\n")
    return [*written, index]
