"""Memory a closed browser tab leaves behind goes back to the system.

Everything a tab owns (its simulator, results, recording and websocket buffers) is freed when
it closes, but two things keep the pages: the tab's GUI callbacks refer to it, so the cycle
goes only with a garbage collection, and glibc keeps freed pages in its per-thread arenas.
:class:`Reaper` runs one collection and ``malloc_trim(0)`` shortly after a burst of closes,
on its own thread. Measured (tests/test_hardening_tabs.py): 100 tabs in rounds of 10 grew
the server by 77 MB without it, by 0–22 MB with it.
"""

from __future__ import annotations

import gc
import threading
from collections.abc import Callable


def _load_malloc_trim() -> Callable[[int], int] | None:
    try:
        import ctypes
        import ctypes.util

        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError):  # not glibc: nothing to do
        return None


_MALLOC_TRIM = _load_malloc_trim()


def return_freed_memory() -> None:
    """Hand memory freed by closed tabs back to the system (glibc's ``malloc_trim``).

    A tab's simulator, results and websocket buffers are freed when it closes, but glibc
    keeps the freed pages in its per-thread arenas: measured, 40 tabs opened and closed grow
    the resident size by 55 MB, and a collection then ``malloc_trim(0)`` takes it back to
    within 5 MB."""
    gc.collect()  # a tab's GUI callbacks refer to it: the cycle goes only with a collection
    if _MALLOC_TRIM is not None:
        _MALLOC_TRIM(0)


class Reaper:
    """One thread that returns freed memory a moment after tabs close (a burst of closes is
    handled once, and viser's callback threads never wait for it)."""

    def __init__(self, delay_s: float = 0.5) -> None:
        self._wanted = threading.Event()
        self._stop = threading.Event()
        self._delay_s = delay_s
        self._thread = threading.Thread(target=self._run, name="explorer-reaper", daemon=True)
        self._thread.start()

    def request(self) -> None:
        self._wanted.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self._wanted.wait(timeout=1.0):
                continue
            if self._stop.wait(self._delay_s):
                return
            self._wanted.clear()
            return_freed_memory()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
