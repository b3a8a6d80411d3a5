"""Flight logs: ``events.jsonl``, ``telemetry-<sysid>.csv`` and ``summary.json`` in one folder.

Writers never block the caller: :meth:`MissionLog.event` and :meth:`MissionLog.telemetry` append
to in-memory buffers, and one task writes them with :mod:`aiofiles` and flushes every
``flush_s`` seconds (default 0.5 s), so a crash or a kill loses at most that much and leaves
readable files (JSON lines and CSV rows are only ever written whole).  Times: ``t`` is Unix
epoch seconds, ``mission_t`` seconds on the mission clock (absent before it starts).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from pathlib import Path
from typing import Any

import aiofiles
import numpy as np

from ..tasks import loop_epoch

TELEMETRY_COLUMNS = ["t", "mission_t", "east", "north", "up", "v_east", "v_north", "v_up", "sp_east", "sp_north",
                     "sp_up", "tracking_error", "mode", "armed", "landed", "battery_pct", "gps_fix", "satellites",
                     "fix_type", "h_acc", "v_acc", "ekf_pos_var", "rtk_age", "link_age"]


def jsonable(v: Any) -> Any:
    """``v`` with numpy values as Python ones and NaN/infinity as None (any JSON reader takes it)."""
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return None if math.isnan(f) or math.isinf(f) else round(f, 4)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.ndarray):
        return [jsonable(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    return v


class MissionLog:
    """Buffered, periodically flushed logs.  ``async with MissionLog(dir, sysids)``."""

    def __init__(self, directory: str | Path | None, sysids: list[int], flush_s: float = 0.5):
        self.dir = Path(directory) if directory else None
        self.sysids = sysids
        self.flush_s = flush_s
        self._events: list[str] = []
        self._rows: dict[int, list[str]] = {s: [] for s in sysids}
        self._files: dict[str, Any] = {}
        self._task: asyncio.Task | None = None
        self.listeners: list = []  # callables(kind, record) - the TUI's event log
        self.event_count = 0

    async def __aenter__(self) -> "MissionLog":
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._files["events"] = await aiofiles.open(self.dir / "events.jsonl", "w")
            for s in self.sysids:
                f = await aiofiles.open(self.dir / f"telemetry-{s}.csv", "w")
                await f.write(",".join(TELEMETRY_COLUMNS) + "\n")
                await f.flush()
                self._files[f"tel-{s}"] = f
            self._task = asyncio.create_task(self._flusher(), name="log-flusher")
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    def event(self, kind: str, **fields) -> dict:
        """Record one event (command, ack, phase, transition, safety...).  Returns the record."""
        rec = {"t": round(loop_epoch(), 3), "kind": kind, **jsonable(fields)}
        self.event_count += 1
        if self.dir is not None:
            self._events.append(json.dumps(rec))
        for cb in list(self.listeners):
            cb(kind, rec)
        return rec

    def telemetry(self, sysid: int, values: dict) -> None:
        if self.dir is None:
            return
        row = []
        for c in TELEMETRY_COLUMNS:
            v = values.get(c, "")
            if isinstance(v, float):
                v = "" if math.isnan(v) else f"{v:.3f}"
            row.append(str(v))
        self._rows[sysid].append(",".join(row))

    async def flush(self) -> None:
        if self.dir is None:
            return
        ev, self._events = self._events, []
        if ev:
            await self._files["events"].write("\n".join(ev) + "\n")
        await self._files["events"].flush()
        for s in self.sysids:
            rows, self._rows[s] = self._rows[s], []
            if rows:
                f = self._files[f"tel-{s}"]
                await f.write("\n".join(rows) + "\n")
                await f.flush()

    async def _flusher(self) -> None:
        while True:
            await asyncio.sleep(self.flush_s)
            await self.flush()

    async def write_summary(self, summary: dict) -> None:
        if self.dir is None:
            return
        async with aiofiles.open(self.dir / "summary.json", "w") as f:
            await f.write(json.dumps(jsonable(summary), indent=2) + "\n")

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self.dir is not None and self._files:
            await self.flush()
            for f in self._files.values():
                await f.close()
            self._files = {}
