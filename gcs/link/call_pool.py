"""A thread pool for blocking library calls that may never return, and that never holds up exit.

MAVSDK 4's asyncio wrappers run each synchronous C call with ``loop.run_in_executor(None, …)``.
A call whose answer never comes (a vehicle whose link dropped mid-request, a request still in
flight when MAVSDK was destroyed) blocks its thread for ever.  With the standard
:class:`concurrent.futures.ThreadPoolExecutor` such a thread is joined by ``asyncio.run``'s
``shutdown_default_executor`` and again at interpreter exit, so the process never ends.

:class:`CallPool` is used as the event loop's default executor instead:

* its workers are daemon threads that are not registered with :mod:`concurrent.futures`' exit
  hook, so neither asyncio's shutdown nor the interpreter waits for a blocked one;
* it knows which calls are running and since when (:meth:`running`), so the owner can wait a
  bounded time for them to drain (:meth:`drain`) before it tears the library down, and name the
  ones that did not;
* :meth:`shutdown` waits at most ``shutdown_timeout`` seconds, whatever ``wait`` says.
"""

from __future__ import annotations

import concurrent.futures
import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

log = logging.getLogger("gcs.calls")


@dataclass(frozen=True)
class RunningCall:
    """A call a worker is executing: its name and ``time.monotonic()`` start."""

    name: str
    started: float

    def age(self, now: float | None = None) -> float:
        return (time.monotonic() if now is None else now) - self.started

    def __str__(self) -> str:
        return f"{self.name} (running {self.age():.1f} s)"


def call_name(fn: Callable) -> str:
    """A readable name for a submitted callable (MAVSDK submits lambdas inside its wrappers)."""
    name = getattr(fn, "__qualname__", None) or repr(fn)
    return name.replace(".<locals>.<lambda>", "").replace(".<locals>", "").replace("<lambda>", "lambda")


class CallPool(concurrent.futures.ThreadPoolExecutor):
    """Daemon-thread executor that reports its running calls and never blocks shutdown for long.

    A :class:`~concurrent.futures.ThreadPoolExecutor` only by type (``loop.set_default_executor``
    accepts nothing else on Python 3.11): it replaces every method and none of the base class's
    machinery (its non-daemon workers, its exit hook) is used."""

    def __init__(self, max_workers: int = 32, name: str = "calls", shutdown_timeout: float = 0.5):  # noqa: D107
        # the base __init__ is deliberately not called: it would arm the exit hook that joins workers
        if max_workers < 1:
            raise ValueError(f"max_workers must be >= 1, not {max_workers}")
        self.max_workers = max_workers
        self.name = name
        self.shutdown_timeout = shutdown_timeout
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._workers: list[threading.Thread] = []
        self._idle = 0    # workers waiting for a job
        self._queued = 0  # jobs submitted and not yet taken by a worker
        self._running: dict[int, RunningCall] = {}  # thread ident -> call
        self._shutdown = False
        self._drained = threading.Condition(self._lock)

    # -- Executor --------------------------------------------------------------------------
    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> concurrent.futures.Future:
        with self._lock:
            if self._shutdown:
                raise RuntimeError(f"{self.name}: cannot schedule new calls after shutdown")
            fut: concurrent.futures.Future = concurrent.futures.Future()
            self._jobs.put((fut, fn, args, kwargs))
            self._queued += 1
            # a worker per job that no idle worker will take: a blocked worker never starves the rest
            if self._queued > self._idle and len(self._workers) < self.max_workers:
                t = threading.Thread(target=self._work, name=f"{self.name}-{len(self._workers)}", daemon=True)
                self._workers.append(t)
                t.start()
        return fut

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stop taking calls; with ``wait``, wait at most ``shutdown_timeout`` s for running ones.

        Calls still blocked after that are logged by name and left to their daemon threads."""
        with self._lock:
            self._shutdown = True
            workers = list(self._workers)
        if cancel_futures:
            while True:
                try:
                    job = self._jobs.get_nowait()
                except queue.Empty:
                    break
                fut = job[0] if job is not None else None
                if fut is not None:
                    fut.cancel()
                    with self._lock:
                        self._queued -= 1
        for _ in workers:
            self._jobs.put(None)
        if wait:
            left = self.drain(self.shutdown_timeout)
            if left:
                log.error("%s: %d call(s) still blocked at shutdown, left behind: %s", self.name, len(left),
                          "; ".join(map(str, left)))

    # -- what is running -------------------------------------------------------------------
    def running(self) -> list[RunningCall]:
        with self._lock:
            return sorted(self._running.values(), key=lambda c: c.started)

    def drain(self, timeout: float) -> list[RunningCall]:
        """Wait up to ``timeout`` s until no call is running (none queued either); returns those left."""
        deadline = time.monotonic() + max(0.0, timeout)
        with self._lock:
            while self._running or self._queued:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._drained.wait(min(left, 0.05))
            return sorted(self._running.values(), key=lambda c: c.started)

    # -- workers ---------------------------------------------------------------------------
    def _work(self) -> None:
        ident = threading.get_ident()
        while True:
            with self._lock:
                self._idle += 1
            job = self._jobs.get()
            with self._lock:
                self._idle -= 1
                if job is not None:
                    self._queued -= 1
            if job is None:
                return
            fut, fn, args, kwargs = job
            if not fut.set_running_or_notify_cancel():
                continue
            with self._lock:
                self._running[ident] = RunningCall(call_name(fn), time.monotonic())
            try:
                result = fn(*args, **kwargs)
            except BaseException as exc:  # noqa: BLE001 - handed to the awaiting side, as ThreadPoolExecutor does
                fut.set_exception(exc)
            else:
                fut.set_result(result)
            finally:
                self._finished(ident)
            del fut, fn, args, kwargs, job

    def _finished(self, ident: int) -> None:
        with self._lock:
            self._running.pop(ident, None)
            self._drained.notify_all()


__all__ = ["CallPool", "RunningCall", "call_name"]
