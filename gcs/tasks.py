"""A long-lived :class:`asyncio.TaskGroup` that other objects can add tasks to while they live.

``async with TaskScope("name") as scope: scope.spawn(coro, "task")`` — the tasks run under one
TaskGroup (an exception in one cancels the rest and is re-raised by :meth:`close`), and leaving
the block cancels them all.  :func:`with_timeout` bounds any awaitable; :func:`loop_now` is the
running loop's clock (the link's times).
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Coroutine

log = logging.getLogger("gcs.tasks")


class TaskScope:
    def __init__(self, name: str):
        self.name = name
        self._tg: asyncio.TaskGroup | None = None
        self._ready = asyncio.Event()
        self._runner: asyncio.Task | None = None
        self._stop = asyncio.Event()
        self._names: set[str] = set()

    async def __aenter__(self) -> "TaskScope":
        self._runner = asyncio.create_task(self._run(), name=self.name)
        await self._ready.wait()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def _run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            self._tg = tg
            self._ready.set()
            await self._stop.wait()
            raise _Stop

    def spawn(self, coro: Coroutine, name: str) -> asyncio.Task:
        if self._tg is None:
            coro.close()
            raise RuntimeError(f"{self.name}: task scope is not running")
        self._names.add(name)
        return self._tg.create_task(coro, name=name)

    async def close(self, timeout: float = 5.0) -> None:
        """Cancel every task; re-raise the first real error one of them ended with.

        A task that ignores its cancellation is reported (logged with its name) after ``timeout``
        seconds and left behind, so closing never hangs the application."""
        if self._runner is None:
            return
        self._stop.set()
        runner, self._runner = self._runner, None
        try:
            await with_timeout(asyncio.shield(runner), timeout)
        except* _Stop:
            pass
        except* asyncio.CancelledError:
            pass
        except* asyncio.TimeoutError:
            stuck = [t.get_name() for t in asyncio.all_tasks() if t.get_name().split(":")[0] in self._names]
            log.error("%s: tasks did not stop within %.0f s of being cancelled: %s", self.name, timeout, stuck)
        finally:
            self._tg = None


async def with_timeout(aw, timeout: float):
    """``await aw`` for at most ``timeout`` seconds (raises TimeoutError).

    Use this, not :func:`asyncio.wait_for`: on Python 3.11 ``wait_for`` can swallow a
    cancellation that arrives as the awaited thing completes, and a long-lived task that loops on
    it may then never stop (``asyncio.timeout`` counts cancellations correctly)."""
    async with asyncio.timeout(timeout):
        return await aw


class _Stop(Exception):
    """Raised inside the group to cancel its tasks on close."""


def loop_now() -> float:
    """The running loop's time (s): ``time.monotonic()`` on a standard loop, simulated time on a
    simulated one (:mod:`gcs.flight.flight_time`); the machine's monotonic clock outside a loop."""
    try:
        return asyncio.get_running_loop().time()
    except RuntimeError:
        return time.monotonic()


def loop_epoch() -> float:
    """Unix time (s) on the running loop's clock: ``time.time()`` on a standard loop, the
    simulated loop's ``epoch_offset`` plus its time on a simulated one (and outside a loop)."""
    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        return time.time()
    offset = getattr(loop, "epoch_offset", None)
    return time.time() if offset is None else offset + loop.time()


__all__ = ["TaskScope", "with_timeout", "loop_now", "loop_epoch"]
