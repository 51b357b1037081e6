"""Where the explorer computes: a bounded pool of worker threads with a bounded queue.

Every identification and swing-up (the API's and the browser tabs') runs on
:class:`ComputePool`'s ``workers`` threads, never on the event loop or on AnyIO's thread
pool, so ``/api/health``, the page and its static files answer while the workers are busy.

- API requests take a place in the queue (``workers`` running + ``queue`` waiting at most);
  when every place is taken, :meth:`ComputePool.run` raises :class:`Busy` at once (the route
  answers 503 with ``Retry-After``). A request that waits or runs longer than its timeout
  raises :class:`TimeoutError` (504); one whose client has gone is abandoned. Either way a job
  not started yet is dropped, and a running one is asked to stop through its ``cancel`` event
  (the swing-up checks it every control step; an identification takes well under a second).
- :class:`ShedLoad` answers those 503s before the request is routed or its body read, so a
  crowd retrying faster than ``Retry-After`` says costs the event loop as little as possible.
- A tab's work comes through :meth:`ComputePool.submit_tab`: tabs coalesce their own requests
  (one job per tab at a time, :mod:`app.session`), so they are not counted against the queue.

Each job gets its own simulator from :class:`SimPool` (the model is shared read-only), so
identifications for different requests and tabs run side by side.
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time
from collections.abc import Awaitable, Callable
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any, Iterator, TypeVar

T = TypeVar("T")


class Busy(Exception):
    """Every place of the queue is taken; ``retry_after_s`` estimates when one frees up."""

    def __init__(self, retry_after_s: int) -> None:
        super().__init__(f"the server is busy computing; try again in about {retry_after_s} s")
        self.retry_after_s = retry_after_s


class ClientGone(Exception):
    """The client disconnected before its result was ready (the job was abandoned)."""


class ComputePool:
    """``workers`` threads, at most ``workers + queue`` API jobs in flight (see the module docstring)."""

    def __init__(self, workers: int, queue: int) -> None:
        if workers < 1 or queue < 0:
            raise ValueError(f"need workers >= 1 and queue >= 0, got {workers} and {queue}")
        self.workers, self.queue = int(workers), int(queue)
        self._executor = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="compute")
        self._lock = threading.Lock()
        self._in_flight = 0
        self._mean_s = 1.0  # running mean of a job's duration, for Retry-After
        self.rejected = 0
        self.timed_out = 0
        self.abandoned = 0

    # -- API jobs ------------------------------------------------------------------------------
    def _retry_after(self) -> int:
        waves = math.ceil((self._in_flight + 1) / self.workers)
        return max(1, math.ceil(waves * self._mean_s))

    def _reserve(self) -> None:
        with self._lock:
            if self._in_flight >= self.workers + self.queue:
                self.rejected += 1
                raise Busy(self._retry_after())
            self._in_flight += 1

    def refuse_if_full(self) -> Busy | None:
        """A :class:`Busy` (counted as rejected) if every place is taken now, else None."""
        with self._lock:
            if self._in_flight < self.workers + self.queue:
                return None
            self.rejected += 1
            return Busy(self._retry_after())

    def _release(self, seconds: float | None) -> None:
        with self._lock:
            self._in_flight -= 1
            if seconds is not None:
                self._mean_s = 0.8 * self._mean_s + 0.2 * seconds

    def _count(self, name: str) -> None:
        with self._lock:
            setattr(self, name, getattr(self, name) + 1)

    @property
    def in_flight(self) -> int:
        """API jobs running or queued now."""
        with self._lock:
            return self._in_flight

    async def run(
        self,
        job: Callable[[threading.Event], T],
        timeout_s: float,
        client_gone: Callable[[], Awaitable[bool]] | None = None,
        poll_s: float = 0.1,
    ) -> T:
        """Run ``job(cancel)`` on a worker and await its result.

        Raises :class:`Busy` when the queue is full (nothing is started), ``TimeoutError``
        after ``timeout_s`` seconds (queueing included), :class:`ClientGone` when
        ``client_gone()`` says so (polled every ``poll_s`` s); in the last two cases ``cancel``
        is set and a job still queued never starts. ``job``'s own exceptions propagate.
        """
        self._reserve()
        cancel = threading.Event()

        def work() -> T:
            if cancel.is_set():  # abandoned while queued
                self._release(None)
                raise ClientGone("abandoned before it started")
            start = time.perf_counter()
            try:
                return job(cancel)
            finally:
                self._release(time.perf_counter() - start)

        try:
            future = self._executor.submit(work)
        except RuntimeError:  # the pool is shut down (server stopping)
            self._release(None)
            raise
        waiting = asyncio.wrap_future(future)
        waiting.add_done_callback(lambda f: f.cancelled() or f.exception())  # never "exception not retrieved"
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    self._count("timed_out")
                    raise TimeoutError(f"no result within {timeout_s:g} s")
                done, _ = await asyncio.wait({waiting}, timeout=min(poll_s, left))
                if done:
                    return waiting.result()
                if client_gone is not None and await client_gone():
                    self._count("abandoned")
                    raise ClientGone("the client disconnected")
        except BaseException:
            cancel.set()
            if future.cancel():  # never started: its place is free now
                self._release(None)
            raise

    # -- tab jobs ------------------------------------------------------------------------------
    def submit_tab(self, fn: Callable[[], Any]) -> Future:
        """Run a tab's drain on a worker (not counted against the queue, see the module docstring)."""
        return self._executor.submit(fn)

    def close(self) -> None:
        """Stop taking jobs; queued jobs are dropped, running ones finish."""
        self._executor.shutdown(wait=False, cancel_futures=True)


class ShedLoad:
    """ASGI middleware: a POST to one of ``paths`` while the pool of ``app.state.ctx.pool`` is
    full is answered 503 with ``Retry-After`` at once (body unread, nothing routed)."""

    def __init__(self, app: Any, paths: tuple[str, ...]) -> None:
        self.app = app
        self.paths = frozenset(paths)

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] == "http" and scope.get("method") == "POST" and scope.get("path") in self.paths:
            ctx = getattr(getattr(scope.get("app"), "state", None), "ctx", None)
            busy = None if ctx is None else ctx.pool.refuse_if_full()
            if busy is not None:
                body = json.dumps({"message": str(busy), "detail": str(busy)}).encode()
                await send({"type": "http.response.start", "status": 503, "headers": [
                    (b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                    (b"retry-after", str(busy.retry_after_s).encode())]})
                await send({"type": "http.response.body", "body": body})
                return
        await self.app(scope, receive, send)


class SimPool:
    """Simulators lent to one job at a time (``make()`` builds a new one when none is free)."""

    def __init__(self, make: Callable[[], Any]) -> None:
        self._make = make
        self._free: list[Any] = []
        self._lock = threading.Lock()

    @contextmanager
    def borrow(self) -> Iterator[Any]:
        with self._lock:
            sim = self._free.pop() if self._free else None
        if sim is None:
            sim = self._make()
        try:
            yield sim
        finally:
            with self._lock:
                self._free.append(sim)
