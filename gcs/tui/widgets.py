"""The field UI's panels.  Each renders a :class:`ViewModel`; none holds flight logic."""

from __future__ import annotations

import math
import time

import numpy as np
from rich.text import Text
from textual.widgets import DataTable, RichLog, Static

from wire.ardupilot import HOLD_OR_RETURN_MODES

from ..link.vehicle_state import GUIDED
from ..plan.mission_plan import MissionPlan
from .canvas import BrailleCanvas
from .view import ViewModel

GREEN, AMBER, RED, DIM = "bold green", "bold yellow", "bold red", "grey50"
UAV_STYLES = ["bold bright_cyan", "bold bright_magenta", "bold bright_yellow", "bold bright_green", "bold white"]


def _num(v: float, fmt: str = "{:.1f}", unit: str = "") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v) + unit


class FleetPanel(DataTable):
    """One row per vehicle: link age (coloured), its wire (MAVLink version, own system id, signed),
    round trip and packets lost, mode, armed, GPS fix and reported h_acc, age of the RTK
    corrections, battery, altitude, speed, tracking."""

    COLUMNS = ("UAV", "Link", "Wire", "RTT lost", "Mode", "Arm", "GPS hAcc", "RTK", "Batt", "Alt m", "m/s", "Trk m")

    def on_mount(self) -> None:
        self.cursor_type = "none"
        self.add_columns(*self.COLUMNS)

    def show(self, vm: ViewModel) -> None:
        self.clear()
        for v in vm.vehicles:
            age = v.link_age
            link_style = GREEN if age < 0.5 else AMBER if age < 1.5 else RED
            link = Text("none" if not math.isfinite(age) else f"{age:.1f} s", style=link_style)
            # ArduCopter's names (gcs.link.vehicle_state): GUIDED is the GCS flying it; the ways of holding
            # or coming down are amber; anything else is a pilot's or the firmware's own mode
            mode_style = GREEN if v.mode == GUIDED else AMBER if v.mode in HOLD_OR_RETURN_MODES else ""
            mode = {"STABILIZE": "STAB", "SMART_RTL": "SRTL"}.get(v.mode, v.mode)
            armed = Text("ARM" if v.armed else "safe" if v.armed is False else "?", style=RED if v.armed else "")
            fix_ok = v.gps_fix in ("FIX_3D", "FIX_DGPS", "RTK_FLOAT", "RTK_FIXED")
            short = {"FIX_3D": "3D", "FIX_DGPS": "DGPS", "RTK_FLOAT": "FLOAT", "RTK_FIXED": "FIXED"}.get(v.gps_fix, v.gps_fix)
            acc_style = (GREEN if v.h_acc <= 0.1 else AMBER if v.h_acc <= 0.5 else RED) if math.isfinite(v.h_acc) else ""
            gps = Text(f"{short} ", style=GREEN if fix_ok else RED)
            gps.append(_num(v.h_acc, "{:.2f}", "m"), style=acc_style)
            rtk = Text(_num(v.rtk_age, "{:.1f}", "s"), style=GREEN if v.rtk_age < 2 else AMBER if v.rtk_age < 3
                       else RED if math.isfinite(v.rtk_age) or v.rtk_age == math.inf else "")
            batt_style = RED if v.battery_pct < 25 else AMBER if v.battery_pct < 40 else GREEN
            batt = Text(_num(v.battery_pct, "{:.0f}", "%"), style=batt_style if math.isfinite(v.battery_pct) else "")
            trk_style = RED if v.tracking_error > 2.0 else AMBER if v.tracking_error > 1.0 else ""
            net = Text(_num(v.rtt_ms, "{:.0f}", "ms"), style=AMBER if v.rtt_ms > 200 else "")
            net.append(" " + _num(v.lost_pct, "{:.1f}", "%"), style=RED if v.lost_pct > 5 else AMBER if v.lost_pct > 1
                       else "")
            wire = Text(v.wire or "-", style=AMBER if "UNSIG" in v.wire else "")
            self.add_row(v.name, link, wire, net, Text(mode, style=mode_style), armed, gps, rtk, batt,
                         _num(v.altitude, "{:.1f}"), _num(v.ground_speed, "{:.1f}"),
                         Text(_num(v.tracking_error, "{:.1f}"), style=trk_style))


class MapView(Static):
    """Plan view of the workspace: obstacles and labels, IWPs, planned paths, live UAVs and shape."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.mp: MissionPlan | None = None
        self.vm: ViewModel | None = None
        self.zoom = 1.0
        self.center: np.ndarray | None = None

    def set_plan(self, mp: MissionPlan | None) -> None:
        self.mp = mp
        self.refresh()

    def show(self, vm: ViewModel) -> None:
        self.vm = vm
        self.refresh()

    def zoom_by(self, f: float) -> None:
        self.zoom = float(np.clip(self.zoom * f, 0.25, 40.0))
        self.refresh()

    def pan(self, dx: float, dy: float) -> None:
        """Pan by a fraction of the visible width/height (east, north)."""
        span = self._span()
        self.center = self._center() + np.array([dx * span[0], dy * span[1]])
        self.refresh()

    def reset_view(self) -> None:
        self.zoom, self.center = 1.0, None
        self.refresh()

    def _bounds(self):
        if self.mp is None:
            return (0.0, 100.0, 0.0, 100.0)
        return self.mp.mission.workspace.bounds_enu()

    def _center(self) -> np.ndarray:
        if self.center is not None:
            return self.center
        e0, e1, n0, n1 = self._bounds()
        return np.array([(e0 + e1) / 2, (n0 + n1) / 2])

    def _scale(self, w_dots: int, h_dots: int) -> float:
        e0, e1, n0, n1 = self._bounds()
        return max((e1 - e0) / max(w_dots - 2, 1), (n1 - n0) / max(h_dots - 2, 1)) / self.zoom  # m per dot

    def _span(self) -> tuple[float, float]:
        w, h = max(self.size.width, 10) * 2, max(self.size.height - 1, 4) * 4
        s = self._scale(w, h)
        return w * s, h * s

    def _background(self, cols: int, rows: int) -> tuple[BrailleCanvas, float, np.ndarray]:
        """Workspace, planned paths, obstacles and IWPs: drawn once per size / zoom / pan / plan."""
        c = self._center()
        key = (cols, rows, self.zoom, tuple(c), id(self.mp))
        if getattr(self, "_bg_key", None) == key:
            return self._bg, self._bg_scale, c
        cv = BrailleCanvas(cols, rows)
        s = self._scale(cv.width, cv.height)
        px = self._projector(cv, s, c)
        e0, e1, n0, n1 = self._bounds()
        cv.polyline([px(e0, n0), px(e1, n0), px(e1, n1), px(e0, n1), px(e0, n0)], DIM)
        mp = self.mp
        if mp is not None:
            tr = mp.trajectories
            solids = mp.mission.site().solids
            for o in solids:  # overhead slabs first: the paths under them are drawn over their outline
                if o.shape == "slab":
                    self._outline(cv, px, o, "dark_orange")
            step = max(1, tr.t.size // 400)
            for n in range(tr.n_uavs):
                pts = [px(*tr.pos[n, i, :2]) for i in range(0, tr.t.size, step)]
                cv.polyline(pts, "grey62" if n else "grey70")
            for o in solids:
                if o.shape == "cylinder":
                    x, y = px(*o.centre)
                    cv.circle(x, y, o.radius / s, "red", fill=True)
                    cv.text(x + max(o.radius / s, 1) + 1, y - 2, o.label, "bold red")
                elif o.shape == "prism":
                    self._outline(cv, px, o, "red")
            for g in mp.plan.layout.gaps:
                x, y = px(*g.iwp[:2])
                cv.text(x, y, "◆", "bold bright_blue")
                cv.text(x + 2, y + 4, f"IWP {'-'.join(g.labels)}", "bright_blue")
        self._bg_key, self._bg, self._bg_scale = key, cv, s
        return cv, s, c

    @staticmethod
    def _outline(cv: BrailleCanvas, px, o, style: str) -> None:
        """A polygon solid's footprint outline and its label at the first vertex."""
        pts = [px(x, y) for x, y in o.polygon.exterior.coords]
        cv.polyline(pts, style)
        x, y = pts[0]
        cv.text(x + 1, y - 2, o.label, f"bold {style}")

    @staticmethod
    def _projector(cv: BrailleCanvas, s: float, c: np.ndarray):
        def px(e, n):
            return (e - c[0]) / s + cv.width / 2, (c[1] - n) / s + cv.height / 2
        return px

    def render(self) -> Text:
        cols, rows = max(self.size.width, 10), max(self.size.height - 1, 4)
        bg, s, c = self._background(cols, rows)
        cv = bg.copy()
        px = self._projector(cv, s, c)
        vm = self.vm
        if vm is not None:
            live = [(i, v) for i, v in enumerate(vm.vehicles) if v.enu is not None]
            if len(live) >= 3:
                pts = [px(*v.enu[:2]) for _, v in live]
                cv.polyline(pts + [pts[0]], "bold white")
            for i, v in live:
                x, y = px(*v.enu[:2])
                style = UAV_STYLES[i % len(UAV_STYLES)] if v.link_age < 1.5 else "bold red"
                cv.text(x, y, str(v.sysid), "reverse " + style)
        out = cv.render()
        legend = Text(f" {s * 2:.1f} m/char  zoom x{self.zoom:.1f}  ", style=DIM)
        legend.append("● obstacle  ", style="red")
        legend.append("◆ IWP  ", style="bright_blue")
        legend.append("1 2 3 UAVs (live)  ", style="bold")
        legend.append("··· planned paths", style="grey62")
        out.append("\n")
        out.append(legend)
        return out


class Timeline(Static):
    """Progress along the mission with t1..t4 of each transition, the phase and clock vs plan."""

    def show(self, vm: ViewModel) -> None:
        self.vm = vm
        self.refresh()

    def render(self) -> Text:
        vm: ViewModel | None = getattr(self, "vm", None)
        out = Text(no_wrap=True, overflow="ellipsis")
        if vm is None or vm.plan_end <= vm.plan_start:
            out.append("no plan yet", style=DIM)
            return out
        width = max(self.size.width - 2, 20)
        t0, t1 = vm.plan_start, vm.plan_end

        def col(t):
            return int(np.clip((t - t0) / (t1 - t0) * (width - 1), 0, width - 1))

        bar = [("─", DIM)] * width
        if math.isfinite(vm.clock):
            for i in range(col(vm.clock) + 1):
                bar[i] = ("━", "bold green")
        bar[col(0.0)] = ("┃", "bold")
        for k, tr in enumerate(vm.transitions):
            for key, t in tr.planned.items():
                bar[col(t)] = (key[1], "bold bright_blue" if key in tr.actual else "bright_blue")
        if math.isfinite(vm.clock):
            bar[col(vm.clock)] = ("▲", "bold yellow" if vm.paused else "bold white")
        for ch, st in bar:
            out.append(ch, style=st)
        out.append("\n")
        phase = vm.phase.upper() + (" (PAUSED)" if vm.paused else "")
        out.append(f"phase {phase}", style="bold yellow" if vm.paused else "bold")
        out.append(f"   plan phase {vm.mission_phase}")
        clock = "-" if not math.isfinite(vm.clock) else f"{vm.clock:.1f}"
        out.append(f"   mission clock {clock} / {t1:.1f} s")
        if vm.mission_elapsed is not None and math.isfinite(vm.clock) and vm.clock >= 0:
            lag = vm.mission_elapsed - vm.clock
            out.append(f"   elapsed {vm.mission_elapsed:.1f} s ({lag:+.1f} s vs plan)",
                       style=AMBER if lag > 1.5 else "")
        out.append(f"   rate {vm.rate_factor * 100:.0f} %")
        for tr in vm.transitions:
            out.append("\n")
            out.append(f"{tr.shape} at {tr.gap}: ", style="bold")
            for key, t in tr.planned.items():
                act = tr.actual.get(key)
                out.append(f"{key} {t:.1f}" + (f"/{act:.1f}" if act is not None else "/-") + " s  ",
                           style=("bold red" if act is not None and abs(act - t) > 1.5 else "green") if act is not None else DIM)
        for line in vm.pictures:
            out.append("\n")
            out.append(line, style="cyan")
        return out


class SafetyPanel(Static):
    """Separation and comm-range bars, the preflight checklist and the abort reason."""

    def show(self, vm: ViewModel) -> None:
        self.vm = vm
        self.refresh()

    @staticmethod
    def _bar(value: float, full: float, style: str, width: int) -> Text:
        n = 0 if not math.isfinite(value) else int(np.clip(value / full, 0, 1) * width)
        t = Text("█" * n, style=style)
        t.append("░" * (width - n), style=DIM)
        return t

    def render(self) -> Text:
        vm: ViewModel | None = getattr(self, "vm", None)
        out = Text()
        if vm is None:
            return out
        w = int(np.clip(self.size.width - 50, 8, 20))
        sep = vm.min_separation
        st = RED if sep < vm.separation_abort else AMBER if sep < vm.separation_abort + 1.0 else GREEN
        out.append("min separation ", style="bold")
        out.append(self._bar(sep, 3 * vm.separation_abort, st if math.isfinite(sep) else DIM, w))
        out.append(f" {_num(sep, '{:.2f}', ' m'):>7} (2rQ {vm.separation_floor:.1f}, abort <{vm.separation_abort:.1f})\n",
                   style=st if math.isfinite(sep) else DIM)
        pair = vm.max_pair_distance
        st = RED if pair > vm.d_com else AMBER if pair > 0.8 * vm.d_com else GREEN
        out.append("max pair dist  ", style="bold")
        out.append(self._bar(pair, vm.d_com, st if math.isfinite(pair) else DIM, w))
        out.append(f" {_num(pair, '{:.1f}', ' m'):>7} (d_com {vm.d_com:.0f} m)\n", style=st if math.isfinite(pair) else DIM)
        for line in vm.left_armed:  # stays for the session: the run left this vehicle armed
            out.append(f"STILL ARMED - {line}\n", style="bold white on red")
        if vm.abort_reason:
            out.append(f"ABORT: {vm.abort_reason}\n", style="bold white on red")
        elif vm.outcome == "completed" and not vm.left_armed:
            out.append("MISSION COMPLETED\n", style="bold black on green")
        out.append(f"plan: {vm.plan_status or ('planning...' if vm.planning else 'none')}   link: {vm.connection}\n",
                   style=DIM)
        if vm.plan_digest:
            out.append(f"plan digest {vm.plan_digest}\n", style=DIM)
        if vm.rehearsed:
            out.append(f"rehearsed: {vm.rehearsed}\n",
                       style=RED if vm.rehearsed.startswith("FAILED") else GREEN if vm.rehearsed.startswith("ok")
                       else AMBER)
        if vm.positioning_hold:
            out.append("HOLDING: positioning below what the plan needs\n", style="bold black on yellow")
        if vm.corrections:
            out.append(vm.corrections + "\n", style=AMBER if "DOWN" in vm.corrections else DIM)
        if vm.positioning_need:
            out.append(f"positioning needed: {vm.positioning_need}\n", style=DIM)
        if not vm.preflight:
            out.append("preflight: not run yet (f)", style=DIM)
            return out
        bad = [c for c in vm.preflight if not c.ok]
        out.append(f"preflight: {'GO' if not bad else f'NO-GO ({len(bad)} red)'}\n", style=GREEN if not bad else RED)
        for c in bad:
            out.append("✘ ", style=RED)
            out.append(f"{c.who + ': ' if c.who else ''}{c.name}", style="bold red")
            out.append(f" - {c.reason}\n" if c.reason else "\n", style="red")
        groups: dict[str, int] = {}
        for c in vm.preflight:
            if c.ok:
                groups[c.who or "plan"] = groups.get(c.who or "plan", 0) + 1
        for who, n in groups.items():
            out.append("✔ ", style=GREEN)
            out.append(f"{who}: {n} check{'s' if n > 1 else ''} green\n")
        for c in vm.preflight:  # before take-off: what a dead GCS under the deck leaves to each pilot
            if c.ok and c.name == "GCS lost under the deck":
                out.append(f"{c.who}: {c.reason}\n", style=AMBER)
        return out


class EventLog(RichLog):
    """Commands, acks, transitions, warnings and safety events, with their times."""

    SKIP = {"preflight_item"}

    def add(self, kind: str, record: dict, clock=time.time) -> None:
        if kind in self.SKIP:
            return
        t = record.get("t", clock())
        stamp = time.strftime("%H:%M:%S", time.localtime(t)) + f".{int((t % 1) * 10)}"
        body = {k: v for k, v in record.items() if k not in ("t", "kind")}
        style = ("bold red" if kind in ("safety", "abort") or (kind == "command" and not body.get("ok", True))
                 else "bold yellow" if kind in ("phase", "transition", "pause", "resume", "operator")
                 else "")
        text = Text(f"{stamp} ", style=DIM)
        text.append(f"{kind:<13}", style=style or "bold")
        text.append(" " + ", ".join(f"{k}={v}" for k, v in body.items())[:300], style=style)
        self.write(text)
