"""What the headless runner says while it flies: one line per thing an operator must know, as it
happens (phase, each t1-t4, positioning holds, RTK corrections lost or back, vehicle warnings,
safety violations, the abort, crashes, touchdowns), and every ``STATUS_EVERY_S`` seconds of the
mission a status line (clock against the plan, smallest separation, largest tracking error, age
of the corrections).  On a terminal that status is one live line at the bottom (rich), redrawn
four times a second below the event lines; elsewhere it is a plain line every 10 s.  It listens
to the flight's event log (:class:`gcs.records.mission_log.MissionLog`), so it says exactly what the log
records; it never touches the flight.

:class:`JsonLines` is the ``--json`` form for scripts: every event of the log as one JSON object
per line (the records of ``events.jsonl``), then one ``result`` line."""

from __future__ import annotations

import asyncio
import json
import math
import sys
from typing import TextIO

from ..flight import flight_time

STATUS_EVERY_S = 10.0
WARN = {"warning", "error", "critical", "alert", "emergency"}


class ProgressPrinter:
    def __init__(self, ex, out: TextIO = sys.stdout, live: bool | None = None):
        self.ex, self.out = ex, out
        self.t0 = flight_time.now()
        self._task: asyncio.Task | None = None
        self._live = None
        if live if live is not None else _isatty(out):
            from rich.console import Console
            from rich.live import Live
            from rich.text import Text

            self._console = Console(file=out, highlight=False, markup=False)
            self._live = Live(console=self._console, refresh_per_second=4, transient=True, redirect_stdout=False,
                              redirect_stderr=False, get_renderable=lambda: Text(self.status_text(), style="bold"))
            self._live.start()
        ex.log.listeners.append(self.on_event)

    def _stamp(self) -> str:
        mt = self.ex.mission_time
        return f"[{flight_time.now() - self.t0:6.1f} s" + (f" | t {mt:5.1f}]" if mt is not None else "        ]")

    def say(self, text: str) -> None:
        if self._live is not None:
            self._console.print(f"{self._stamp()} {text}", soft_wrap=True)
        else:
            print(f"{self._stamp()} {text}", file=self.out, flush=True)

    def figures(self) -> str:
        """Clock against the plan, smallest separation, largest tracking error, corrections age,
        the worst link's round trip and losses."""
        ex = self.ex
        sep = ex.monitor.latest.get("min_separation", math.nan)
        rtk = ""
        if ex.corrections is not None:
            age = ex.corrections.stats.age()
            rtk = f", RTK {age:.1f} s old" if math.isfinite(age) else ", RTK none yet"
        return (f"clock {ex.clock:5.1f}/{ex.t_end:.0f} s{' (held)' if ex.mclock.factor < 0.05 else ''}, "
                f"min separation {sep:.2f} m, tracking {ex.stream.tracking_error:.2f} m{rtk}{self.links()}")

    def links(self) -> str:
        """The worst link: its round trip and the packets it lost (empty without an adapter)."""
        health = self.ex.link.link_health()
        rtts = [(h["rtt_ms"], n) for n, h in health.items() if h.get("rtt_ms") is not None]
        lost = [(h["lost_in_pct"], n) for n, h in health.items() if h.get("lost_in_pct") is not None]
        parts = []
        if rtts:
            ms, name = max(rtts)
            parts.append(f"RTT {ms:.0f} ms ({name})")
        if lost:
            pct, name = max(lost)
            parts.append(f"lost {pct:.1f} % ({name})")
        return ", worst link " + ", ".join(parts) if parts else ""

    def status_text(self) -> str:
        """The live status line: phase, then (in flight) :meth:`figures`."""
        ex = self.ex
        head = f"[{flight_time.now() - self.t0:6.1f} s] {getattr(ex, 'phase', '?')}"
        return head if ex.mission_time is None else f"{head} | {self.figures()}"

    def line(self, kind: str, r: dict) -> str | None:
        """The operator's line for one logged event (None: not worth a line)."""
        if kind == "phase":
            phase = str(r.get("phase"))
            shown = phase.upper() if phase in ("aborting", "refused") else phase  # what must catch the eye
            return f"phase {shown}" + (f" ({r['reason']})" if r.get("reason") else "")
        if kind == "preflight":
            return "preflight GO" if r.get("ok") else f"preflight NO: {len(r.get('failures', []))} item(s) red"
        if kind == "brake_hover":  # said before take-off: what a dead GCS under the deck leaves to each pilot
            return (f"if the GCS dies under the deck (plan {', '.join(f'{a:.1f}-{b:.1f}' for a, b in r['windows_s'])} s), "
                    f"{r['vehicle']} brakes and hovers for its own pilot: about {r['minutes']:.0f} min, then "
                    f"BATT_FS_LOW_ACT {r['low_action'] if r['low_action'] is not None else 'unknown'}"
                    + (f"; hovers over {', '.join(r['below'])}: wait until it is out" if r.get("below") else "")
                    + (f"; {', '.join(r['above'])} hovers over it: take it out sideways first" if r.get("above") else ""))
        if kind == "transition":
            return (f"{r.get('point')} of the {r.get('shape')} at {r.get('gap')}: {r.get('actual', math.nan):.1f} s "
                    f"(planned {r.get('planned', math.nan):.1f} s)")
        if kind == "pictures_done":  # a surface's last planned picture triggered and answered (gcs.flight.camera)
            cover = (f", {r['coverage_achieved']:.0%} covered (planned {r['coverage_planned']:.0%})"
                     if r.get("coverage_achieved") is not None else "")
            return (f"pictures of surface {r.get('surface')} done: {r.get('confirmed')} confirmed of "
                    f"{r.get('planned')} planned{cover}")
        if kind in ("positioning_hold", "positioning_recovered"):
            return ("HOLD: " + str(r.get("reason")) + f" (aborts after {r.get('hold_s')} s)" if kind == "positioning_hold"
                    else f"positioning recovered after {r.get('held_s')} s: flying on")
        if kind in ("rtk_connected", "rtk_lost", "rtk_error"):
            return {"rtk_connected": "RTK corrections flowing from", "rtk_lost": "RTK corrections LOST:",
                    "rtk_error": "RTK corrections failing:"}[kind] + f" {r.get('source')} {r.get('error', '')}".rstrip()
        if kind == "statustext" and r.get("severity") in WARN:
            st = self.ex.link.states.get(r.get("sysid"))
            return f"{st.label if st is not None else 'vehicle ' + str(r.get('sysid'))} says: {r.get('text')}"
        if kind == "link_unsigned":
            return f"LINK: {r.get('vehicle')}: unsigned or wrongly signed packets from {r.get('source')} dropped"
        if kind == "link_dropped":
            return f"LINK: {r.get('vehicle')}: not sent over MAVLink 1: {r.get('reason')}"
        if kind == "link_impostor":
            return (f"LINK: {r.get('vehicle')}: frames with its system id from {r.get('source')} while it is at "
                    f"{r.get('vehicle_at')}: ignored")
        if kind == "unknown_system" and r.get("vehicle"):
            return f"LINK: {r.get('vehicle')}: system {r.get('sysid')} heard on its link from {r.get('source')}, ignored"
        if kind == "fence_breach" and not r.get("cleared"):
            return f"FENCE BREACH: {r.get('vehicle')}: {r.get('text')} (the vehicle's own fence acts)"
        if kind == "fence_action":
            return f"{r.get('vehicle')}: its fence put it in {r.get('mode')}"
        if kind == "runaway":
            return f"RUNAWAY: {r.get('reason')}"
        if kind == "climb_blocked":
            return f"PILOT: {r.get('reason')}"
        if kind == "hold_out_from_under":
            return ("out from under the overhead: " if r.get("ok") else "PILOT: ") + str(r.get("why"))
        if kind == "safety":
            return f"SAFETY {r.get('rule')}: {r.get('message')}"
        if kind == "abort":
            return f"ABORT ({r.get('rule')}): {r.get('reason')}"
        if kind == "disarm":
            return (f"{r.get('vehicle')}: still armed on the ground: disarmed by the GCS" if r.get("ok") else
                    f"{r.get('vehicle')}: still armed on the ground: disarm REFUSED ({r.get('error')}), attempt "
                    f"{r.get('attempt')}")
        if kind in ("crash", "fault_injected", "down"):
            return f"{kind.replace('_', ' ')}: " + ", ".join(f"{k}={v}" for k, v in r.items() if k not in ("t", "kind"))
        return None

    def on_event(self, kind: str, record: dict) -> None:
        text = self.line(kind, record)
        if text:
            self.say(text)
        if kind == "mission_start" and self._task is None and self._live is None:
            self._task = asyncio.get_running_loop().create_task(self._status(), name="progress-status")

    async def _status(self) -> None:
        ex = self.ex
        while not ex.done.is_set():
            await asyncio.sleep(STATUS_EVERY_S)
            if ex.done.is_set() or ex.phase not in ("mission", "climb"):
                continue
            self.say(self.figures())

    def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self._live is not None:
            self._live.stop()
            self._live = None
        if self.on_event in self.ex.log.listeners:
            self.ex.log.listeners.remove(self.on_event)


def _isatty(out: TextIO) -> bool:
    try:
        return bool(out.isatty())
    except (AttributeError, ValueError):
        return False


class JsonLines:
    """``--json``: each logged event as one JSON line on ``out`` (as in events.jsonl), as it happens."""

    def __init__(self, log, out: TextIO = sys.stdout):
        self.log, self.out = log, out
        log.listeners.append(self.on_event)

    def on_event(self, kind: str, record: dict) -> None:
        emit_json(record, self.out)

    def close(self) -> None:
        if self.on_event in self.log.listeners:
            self.log.listeners.remove(self.on_event)


def emit_json(record: dict, out: TextIO = sys.stdout) -> None:
    """One JSON object on one line."""
    from ..records.mission_log import jsonable

    print(json.dumps(jsonable(record), allow_nan=False), file=out, flush=True)
