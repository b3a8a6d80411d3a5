"""The field terminal UI: plan, connect, preflight, take off, start, watch, pause, abort, RTL, land.

Everything it does goes through :class:`gcs.runs.operator_session.OperatorSession` (the same flight
session, executor and safety monitor as the headless runner); slow steps run in workers and the
panels are redrawn from a :class:`ViewModel` at most ``refresh_hz`` (≤ 10) times a second, so
the setpoint stream and the safety monitor are never starved.  Abort is a priority binding: it
works from every screen and never asks.
"""

from __future__ import annotations

import gc
import logging
import time

from textual import work
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Footer, Header, Label, ProgressBar, Static

from planning.problems import MissionError

from ..flight.executor import FlightError
from ..link.telemetry_streams import WARNING_OR_WORSE
from ..runs.operator_session import OperatorSession
from .view import ViewModel, build_view
from .widgets import EventLog, FleetPanel, MapView, SafetyPanel, Timeline


class ConfirmScreen(ModalScreen[bool]):
    """A yes/no question; y confirms, n or Escape cancels.  (Abort still works from here.)"""

    BINDINGS = [Binding("y", "answer(True)", "Yes"), Binding("n", "answer(False)", "No"),
                Binding("escape", "answer(False)", "Cancel", show=False)]
    DEFAULT_CSS = """
    ConfirmScreen { align: center middle; }
    ConfirmScreen > Vertical { width: 70; height: auto; border: thick $warning; background: $surface; padding: 1 2; }
    ConfirmScreen Label { width: 100%; }
    """

    def __init__(self, question: str):
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label(self.question)
            yield Label("[b]y[/b] yes    [b]n[/b] no    ([b]a[/b] aborts at any time)")

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


class ErrorScreen(ModalScreen[None]):
    """A mission (or fleet) file that cannot be flown: what is wrong, field by field."""

    BINDINGS = [Binding("q", "app.quit_now", "Quit"), Binding("escape", "dismiss", "Close")]
    DEFAULT_CSS = """
    ErrorScreen { align: center middle; }
    ErrorScreen > Vertical { width: 90%; height: auto; max-height: 90%; border: thick $error; background: $surface; padding: 1 2; }
    """

    def __init__(self, title: str, text: str):
        super().__init__()
        self.title_text, self.text = title, text

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label(f"[b red]{self.title_text}[/b red]")
            yield Static(self.text, id="error-text", markup=False)
            yield Label("Fix the file and re-plan ([b]p[/b]), or [b]q[/b] to quit.")


class _UILogHandler(logging.Handler):
    """Warnings from the GCS and MAVSDK go to the event log, never to the terminal."""

    def __init__(self, app: "FormationApp"):
        super().__init__(logging.INFO)
        self.app = app

    def emit(self, record: logging.LogRecord) -> None:
        if record.levelno >= logging.WARNING or record.name.startswith("gcs"):
            self.app.post_from_any_thread("log", {"t": record.created, "level": record.levelname,
                                                  "src": record.name, "msg": record.getMessage()})


def freeze_heap() -> None:
    """Collect once, then move everything alive to the permanent generation.

    A full (generation 2) collection of the UI's heap takes 100+ ms and stops every thread,
    the flight's included; afterwards full collections only walk objects made since."""
    gc.collect()
    gc.freeze()
    g0, g1, _ = gc.get_threshold()
    gc.set_threshold(g0, g1, 200)  # and full collections 20x rarer than by default


class FormationApp(App):
    TITLE = "formation-gcs"
    CSS = """
    #top { height: 1fr; }
    #map { width: 1fr; height: 100%; border: round $primary; }
    #side { width: 96; }
    #fleet { height: 7; border: round $primary; }
    #safety { height: 1fr; border: round $primary; padding: 0 1; }
    #timeline { height: auto; min-height: 6; max-height: 10; border: round $primary; padding: 0 1; }
    #events { height: 9; border: round $primary; }
    #planbar { height: 1; display: none; }
    #planbar.busy { display: block; }
    """
    BINDINGS = [
        Binding("a", "abort", "ABORT", priority=True),
        Binding("c", "connect", "Connect"),
        Binding("p", "plan", "Plan"),
        Binding("f", "preflight", "Preflight"),
        Binding("t", "takeoff", "Take off"),
        Binding("s", "start", "Start"),
        Binding("space", "pause", "Pause/Resume"),
        Binding("r", "rtl", "RTL"),
        Binding("l", "land", "Land"),
        Binding("q", "quit_safely", "Quit"),
        Binding("ctrl+q", "quit_safely", "Quit", show=False, priority=True),
        Binding("ctrl+c", "quit_safely", "Quit", show=False, priority=True),
        Binding("plus,equals_sign", "zoom(1.5)", "Zoom in", show=False),
        Binding("minus", "zoom(0.6667)", "Zoom out", show=False),
        Binding("left", "pan(-0.2, 0)", "Pan", show=False),
        Binding("right", "pan(0.2, 0)", "Pan", show=False),
        Binding("up", "pan(0, 0.2)", "Pan", show=False),
        Binding("down", "pan(0, -0.2)", "Pan", show=False),
        Binding("0", "reset_view", "Fit map", show=False),
    ]

    def __init__(self, session: OperatorSession, *, refresh_hz: float = 10.0, frozen_view: ViewModel | None = None,
                 load_error: MissionError | None = None, clock=time.time):
        super().__init__()
        self.session = session
        self.refresh_hz = min(float(refresh_hz), 10.0)
        self.frozen_view = frozen_view
        self.load_error = load_error
        self.clock = clock
        self.session.listeners.append(self.post_from_any_thread)
        self._ui_loop = None
        self._log_handler = _UILogHandler(self)
        self.last_view: ViewModel | None = None
        self.refreshes = 0
        self._panels: list = []
        self._planbar = None
        self._events: EventLog | None = None

    # -- layout ----------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield Header(show_clock=self.frozen_view is None)
        with Horizontal(id="top"):
            yield MapView(id="map")
            with Vertical(id="side"):
                yield FleetPanel(id="fleet")
                yield SafetyPanel(id="safety")
        yield Timeline(id="timeline")
        yield ProgressBar(id="planbar", total=1.0, show_eta=False)
        yield EventLog(id="events", max_lines=500, wrap=False)
        yield Footer()

    def post_from_any_thread(self, kind: str, record: dict) -> None:
        """Flight events arrive on the flight thread: hand them to the UI loop, never block."""
        loop = self._ui_loop
        if loop is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(self.on_flight_event, kind, record)
        except RuntimeError:  # the UI loop is shutting down
            pass

    def on_mount(self) -> None:
        import asyncio
        self._ui_loop = asyncio.get_running_loop()
        # the main screen's panels, kept by reference: redraws work while a question is on top
        self._panels = [self.query_one(FleetPanel), self.query_one(MapView), self.query_one(Timeline),
                        self.query_one(SafetyPanel)]
        self._planbar = self.query_one("#planbar", ProgressBar)
        self._events = self.query_one(EventLog)
        root = logging.getLogger()
        root.addHandler(self._log_handler)
        self._saved_handlers = [h for h in root.handlers if isinstance(h, logging.StreamHandler)
                                and not isinstance(h, logging.FileHandler)]
        for h in self._saved_handlers:
            root.removeHandler(h)
        for panel, title in (("#map", "plan view"), ("#fleet", "fleet"), ("#safety", "safety"),
                             ("#timeline", "mission timeline"), ("#events", "events")):
            self.query_one(panel).border_title = title
        self.sub_title = self.session.mission.name if self.session.mission else "no mission"
        self._panels[1].set_plan(self.session.mp)
        if self.load_error is not None:
            self.show_error("The mission cannot be flown as written", str(self.load_error))
        elif self.frozen_view is None and self.session.mp is None:
            self.action_plan()
        self.redraw()
        freeze_heap()
        if self.frozen_view is None:
            self.set_interval(1.0 / self.refresh_hz, self.redraw)

    def on_unmount(self) -> None:
        root = logging.getLogger()
        root.removeHandler(self._log_handler)
        for h in getattr(self, "_saved_handlers", []):
            root.addHandler(h)

    # -- drawing ---------------------------------------------------------------------------
    def view(self) -> ViewModel:
        if self.frozen_view is not None:
            return self.frozen_view
        s = self.session
        ex = s.executor
        return build_view(s.mission.name if s.mission else "-", s.mp, ex.link if ex else None, ex,
                          connection=s.connection, planning=s.planning, plan_progress=s.plan_progress,
                          rehearsed=s.rehearsed)

    def redraw(self) -> None:
        if not self._panels:
            return
        vm = self.view()
        self.last_view = vm
        self.refreshes += 1
        for panel in self._panels:
            panel.show(vm)
        bar = self._planbar
        bar.set_class(vm.planning, "busy")
        if vm.planning:
            bar.update(progress=vm.plan_progress)
        self.title = (f"formation-gcs - {vm.phase.upper()}" + (" - ABORTED" if vm.abort_reason else "")
                      + (" - STILL ARMED" if vm.left_armed else ""))

    def on_flight_event(self, kind: str, record: dict) -> None:
        log_widget = self._events
        if log_widget is None or not log_widget.is_attached:  # before mount / after exit: the flight logs keep it
            return
        log_widget.add(kind, record, self.clock)
        if kind == "safety":
            self.notify(record.get("message", ""), title="SAFETY", severity="error", timeout=10)
        elif kind == "abort":
            self.notify(record.get("reason", ""), title="ABORT", severity="error", timeout=15)
        elif kind == "fence_breach" and not record.get("cleared"):
            self.notify(f"{record.get('vehicle')}: {record.get('text')}; its own fence action takes it",
                        title="FENCE BREACH", severity="error", timeout=20)
        elif kind == "crash":
            self.notify(f"{record.get('name')}: {record.get('why')}", title="CRASH", severity="error", timeout=30)
        elif kind == "climb_blocked" or (kind == "hold_out_from_under" and not record.get("ok", True)):
            self.notify(str(record.get("reason") or record.get("why", "")), title="PILOT: below an overhead",
                        severity="error", timeout=60)
        elif kind == "gcs_failsafe" and record.get("held") != record.get("want"):
            self.notify(f"{record.get('vehicle')}: FS_GCS_ENABLE is {record.get('held')}, not {record.get('want')} "
                        f"({record.get('why')})", title="GCS FAILSAFE", severity="error", timeout=15)
        elif kind == "statustext" and record.get("severity") in WARNING_OR_WORSE:
            self.notify(str(record.get("text", "")), title=f"sysid {record.get('sysid')} says",
                        severity="error" if record.get("severity") != "warning" else "warning", timeout=8)
        elif kind == "command" and not record.get("ok", True):
            self.notify(f"sysid {record.get('sysid')}: {record.get('command')} failed: {record.get('error')}",
                        title="vehicle command failed", severity="error", timeout=8)
        elif kind == "log" and record.get("level") in ("WARNING", "ERROR", "CRITICAL"):
            if record.get("src") != "mavsdk":
                self.notify(record.get("msg", ""), title=record.get("src", "log"), severity="warning")

    def note(self, text: str, **fields) -> None:
        self.on_flight_event("ui", {"t": self.clock(), "msg": text, **fields})

    def show_error(self, title: str, text: str) -> None:
        self.push_screen(ErrorScreen(title, text))

    # -- steps (workers) -------------------------------------------------------------------
    async def _step(self, name: str, coro) -> None:
        """Run one operator step; failures become notifications naming the vehicle and reason."""
        try:
            result = await coro
        except MissionError as exc:
            self.show_error("The mission cannot be flown as written", str(exc))
            return None
        except FlightError as exc:
            self.notify(str(exc), title=f"{name} refused", severity="error", timeout=8)
            self.note(f"{name} refused: {exc}")
            return None
        except Exception as exc:  # noqa: BLE001 - shown to the operator, never a traceback on screen
            logging.getLogger("gcs.tui").exception("%s failed", name)
            self.notify(f"{type(exc).__name__}: {exc}", title=f"{name} failed", severity="error", timeout=10)
            return None
        self.redraw()
        return result

    @work(group="plan", exclusive=True)
    async def action_plan(self) -> None:
        self.note("planning...")
        mp = await self._step("plan", self.session.plan())
        if mp is not None:
            self._panels[1].set_plan(mp)
            self.sub_title = mp.mission.name
            self.note(f"plan {'feasible' if mp.feasible else 'INFEASIBLE'}: cost {mp.plan.cost:.1f}, "
                      f"{mp.trajectories.duration_s:.0f} s, {len(mp.trajectories.transitions)} transition(s)")
            if not mp.feasible:
                self.notify("; ".join(mp.reasons[:3]), title="plan infeasible", severity="error", timeout=15)

    @work(group="flight")
    async def action_connect(self) -> None:
        self.note("connecting...")
        ex = await self._step("connect", self.session.connect())
        freeze_heap()  # the fleet link, MAVSDK and the plan live for the whole flight
        if ex is not None:
            missing = [s.label for s in ex.link.states.values() if not s.discovered]
            self.note("connected" + (f"; not heard: {', '.join(missing)}" if missing else ""))

    @work(group="flight")
    async def action_preflight(self) -> None:
        self.note("preflight...")
        report = await self._step("preflight", self.session.preflight())
        if report is not None:
            if report.ok:
                self.notify("all items green", title="preflight GO")
            else:
                self.notify("\n".join(str(i) for i in report.failures[:6]), title="preflight NO-GO",
                            severity="error", timeout=15)

    @work(group="flight")
    async def action_takeoff(self) -> None:
        if not await self.push_screen_wait(ConfirmScreen("ARM and TAKE OFF all vehicles?")):
            return
        await self._step("take-off", self.session.takeoff())

    @work(group="flight")
    async def action_start(self) -> None:
        if not await self.push_screen_wait(ConfirmScreen("START the mission (climb to the start slots and fly)?")):
            return
        await self._step("start", self.session.start())

    @work(group="pause")
    async def action_pause(self) -> None:
        try:
            self.notify(await self.session.pause_resume(), title="formation")
        except FlightError as exc:
            self.notify(str(exc), title="pause", severity="warning")

    @work(group="abort")
    async def action_abort(self) -> None:
        """Never asks, works in every state."""
        self.notify("abort sent", title="ABORT", severity="error")
        if not await self._step("abort", self.session.abort("operator abort (key a)")):
            self.note("abort: nothing is flying")

    @work(group="flight")
    async def action_rtl(self) -> None:
        await self._step("RTL", self.session.return_to_launch())

    @work(group="flight")
    async def action_land(self) -> None:
        await self._step("land", self.session.land())

    @work(group="quit", exclusive=True)
    async def action_quit_safely(self) -> None:
        armed = self.session.left_armed
        if armed:
            ok = await self.push_screen_wait(ConfirmScreen(
                f"The flight left {len(armed)} vehicle(s) STILL ARMED ({', '.join(str(s) for s in sorted(armed))}). "
                "Disarm them from their controllers before anyone approaches. Quit anyway?"))
            if not ok:
                return
        elif self.session.airborne:
            ok = await self.push_screen_wait(ConfirmScreen(
                "Vehicles are AIRBORNE. Quit anyway? They hold together, then their own failsafe brings them home one by one."))
            if not ok:
                return
        await self._step("quit", self.session.close())
        self.exit()

    async def action_quit_now(self) -> None:
        await self.session.close()
        self.exit()

    def action_zoom(self, f: float) -> None:
        self._panels[1].zoom_by(float(f))

    def action_pan(self, dx: float, dy: float) -> None:
        self._panels[1].pan(float(dx), float(dy))

    def action_reset_view(self) -> None:
        self._panels[1].reset_view()

