"""MAVSDK's process-wide side: its log routed into :mod:`logging`, the instances a closing link had
to leave alive, and its errors in words.

MAVSDK prints its own log to stdout unless a subscriber takes it: :func:`route_mavsdk_log` sends
each line to the ``mavsdk`` logger with its level and, where the line names a connection's port
or a system id, the vehicle's label.  A ``Mavsdk`` whose call was still blocked when its link
closed is kept (destroying it under a running call leaves that thread blocked for ever):
:func:`reap_left_alive` destroys those whose calls have since ended, and
:func:`exit_now_if_left_alive` ends a process that still has one.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
import time

from mavsdk import logging as mavsdk_logging

_mavsdk_log = logging.getLogger("mavsdk")
LEFT_ALIVE: list = []  # (Mavsdk, its CallPool) not destroyed because a call was still blocked in them


def reap_left_alive(timeout: float = 5.0) -> int:
    """Destroy the MAVSDK instances left alive whose blocked calls have since ended (waiting up to
    ``timeout`` s for them); returns how many are still left.  For a process that goes on after a
    link closed with a call blocked (tests, a UI that reconnects): a live instance keeps its
    connections and their log lines."""
    left = []
    for mavsdk, pool in LEFT_ALIVE:
        if pool is None or not pool.drain(timeout):
            mavsdk.destroy()
        else:
            left.append((mavsdk, pool))
    LEFT_ALIVE[:] = left
    return len(left)


def exit_now_if_left_alive(code: int) -> None:
    """End the process with ``code`` at once if a fleet link had to leave MAVSDK alive.

    A MAVSDK instance left alive (a call was still blocked in it when its link closed) keeps
    native threads running that interpreter shutdown could trip over; ``os._exit`` ends the
    process without running that shutdown.  Output is flushed first."""
    if not LEFT_ALIVE:
        return
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def mavsdk_error(exc: BaseException) -> str:
    """A MAVSDK error in words: its result (e.g. "TIMEOUT"), without the call's origin and the
    reprs of its arguments that MAVSDK appends."""
    text = str(exc).split("; origin:")[0].strip()
    return text or type(exc).__name__


# --------------------------------------------------------------------------- MAVSDK's log
_LEVELS = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}
_log_routed = False
# who a MAVSDK line concerns: its connection's port or its system id -> the vehicle's label
_LOG_WHO: dict[str, str] = {}
_WHO = re.compile(r"(?::(\d{2,5})\b)|(?:system ?(?:id)?:? ?(\d{1,3})\b)", re.IGNORECASE)


def mavsdk_log_vehicle(port: int | None, sysid: int, label: str) -> None:
    """Name the vehicle behind a connection port and a system id in MAVSDK's log lines."""
    if port is not None:
        _LOG_WHO[f"port {port}"] = label
    _LOG_WHO[f"sysid {sysid}"] = label


def mavsdk_line_vehicle(message: str) -> str | None:
    """The vehicle a MAVSDK log line names (by port or system id), if any."""
    for m in _WHO.finditer(message):
        key = f"port {m.group(1)}" if m.group(1) else f"sysid {int(m.group(2))}"
        if key in _LOG_WHO:
            return _LOG_WHO[key]
    return None


def route_mavsdk_log() -> None:
    """Send MAVSDK's own log lines to the ``mavsdk`` logger (with their level, and the vehicle
    they concern where the line names its port or system id) instead of stdout (idempotent)."""
    global _log_routed
    if _log_routed:
        return

    last = {"msg": None, "t": 0.0, "repeats": 0}

    def on_log(level, message, file, line) -> bool:
        # a dead link makes MAVSDK repeat one line at the send rate: log it once per 5 s with a count
        now = time.monotonic()
        if message == last["msg"] and now - last["t"] < 5.0:
            last["repeats"] += 1
            return True
        if last["repeats"]:
            _mavsdk_log.log(logging.INFO, "(previous message repeated %d times)", last["repeats"])
        last.update(msg=message, t=now, repeats=0)
        who = mavsdk_line_vehicle(message)
        _mavsdk_log.log(_LEVELS.get(int(level), logging.INFO), "%s%s", f"[{who}] " if who else "", message)
        return True  # suppress MAVSDK's default print

    mavsdk_logging.log_subscribe(on_log)
    _log_routed = True


def url_port(url: str) -> int | None:
    """The port of a connection URL (``udpin://0.0.0.0:14550`` -> 14550), or None."""
    m = re.search(r":(\d{2,5})(?:$|[/?])", url)
    return int(m.group(1)) if m else None
