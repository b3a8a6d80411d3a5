"""A long-lived :class:`asyncio.TaskGroup` that other objects can add tasks to while they live.

``async with TaskScope("name") as scope: scope.spawn(coro, "task")`` — the tasks run under one
TaskGroup (an exception in one cancels the rest and is re-raised by :meth:`close`), and leaving
the block cancels them all.
"""

from __future__ import annotations

import asyncio
from typing import Coroutine


class TaskScope:
    def __init__(self, name: str):
        self.name = name
        self._tg: asyncio.TaskGroup | None = None
        self._ready = asyncio.Event()
        self._runner: asyncio.Task | None = None
        self._stop = asyncio.Event()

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
        return self._tg.create_task(coro, name=name)

    async def close(self) -> None:
        """Cancel every task; re-raise the first real error one of them ended with."""
        if self._runner is None:
            return
        self._stop.set()
        runner, self._runner = self._runner, None
        try:
            await runner
        except* _Stop:
            pass
        except* asyncio.CancelledError:
            pass
        finally:
            self._tg = None


class _Stop(Exception):
    """Raised inside the group to cancel its tasks on close."""


__all__ = ["TaskScope"]
