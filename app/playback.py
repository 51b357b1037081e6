"""Real-time playback on one thread per tab: frames drawn at the pendulum's own pace.

A tab replays an identification (the window, then truth and prediction) or a finished
swing-up in real time (one frame per control period ``dt``). :class:`Playback` owns the one
thread that does it: starting a new playback stops the previous one, and every computation
of the tab stops it first, so a replay never draws over a newer result.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any


class Playback:
    """The playback thread of one tab. ``flush()`` sends what a frame queued (the viser
    client's ``flush``); ``name`` names the thread."""

    def __init__(self, flush: Callable[[], None], name: str = "playback") -> None:
        self._flush = flush
        self._name = name
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, target: Callable[..., None], *args: Any) -> None:
        """Stop any running playback, then run ``target(*args)`` on a new thread."""
        self.stop()
        self._stop.clear()
        self._thread = threading.Thread(target=target, args=args, daemon=True, name=self._name)
        self._thread.start()

    def paced(self, steps: int, dt: float, frame: Callable[[int], None]) -> bool:
        """Call ``frame(k)`` for k = 0 … steps-1, one every ``dt`` seconds; False if stopped."""
        t_next = time.perf_counter()
        for k in range(steps):
            if self._stop.is_set():
                return False
            frame(k)
            self._flush()
            t_next += dt
            delay = t_next - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
        return True

    def stop(self) -> None:
        """Stop the running playback and wait (≤ 1 s) for its thread."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0)
        self._thread = None
