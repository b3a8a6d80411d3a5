"""An asyncio event loop of its own, in its own thread, for the flight (fleet link, executor,
safety monitor).  A front end with heavy work on its own loop (the Textual UI redrawing the
map) can then never delay a setpoint tick or a safety check: Python switches threads every
millisecond or so, while a redraw may hold a loop for tens of milliseconds.

``await ft.run(coro)`` from any other event loop runs ``coro`` on the flight loop and returns its
result (or raises its exception); ``ft.call(fn, *args)`` schedules a plain call there.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import sys
import threading
from typing import Any, Awaitable, Callable


class FlightThread:
    def __init__(self, name: str = "flight", switch_interval_s: float | None = 0.001):
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)
        self._started = threading.Event()
        if switch_interval_s is not None and sys.getswitchinterval() > switch_interval_s:
            sys.setswitchinterval(switch_interval_s)  # the flight thread gets the GIL back within ~1 ms
        self._thread.start()
        self._started.wait()

    def _main(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.loop.call_soon(self._started.set)
        self.loop.run_forever()
        # finish whatever is left (cancelled tasks' clean-up), then close
        pending = asyncio.all_tasks(self.loop)
        for t in pending:
            t.cancel()
        if pending:
            self.loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
        self.loop.run_until_complete(self.loop.shutdown_default_executor())
        self.loop.close()

    def submit(self, coro: Awaitable[Any]) -> concurrent.futures.Future:
        return asyncio.run_coroutine_threadsafe(coro, self.loop)

    async def run(self, coro: Awaitable[Any]) -> Any:
        """Run ``coro`` on the flight loop; await its result from the caller's loop."""
        return await asyncio.wrap_future(self.submit(coro))

    def call(self, fn: Callable[..., Any], *args) -> None:
        self.loop.call_soon_threadsafe(fn, *args)

    def stop(self, timeout: float = 10.0) -> None:
        if self._thread.is_alive():
            self.loop.call_soon_threadsafe(self.loop.stop)
            self._thread.join(timeout)
