"""Keep freed memory in the process: a training step's large temporaries then reuse warm pages.

A CPU training step at batch 256 allocates and frees activations of several MB each (256 windows
× 61 states × 128 units × 4 bytes = 8 MB per hidden layer). glibc's ``malloc`` serves blocks that
large with ``mmap`` and returns freed heap tops to the system (``M_MMAP_THRESHOLD``,
``M_TRIM_THRESHOLD``), so every step touches fresh pages again: about 17,000 page faults per step
and, measured, a quarter of the time of the encoder and decoder passes
(``docs/experiments/2026-12-25-train-speed.md``). :func:`keep_freed_memory` raises both thresholds
(``mallopt``) for this process, which then keeps its peak heap (a few hundred MB) for reuse. It
changes no result; it does nothing where the C library is not glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

#: glibc's ``mallopt`` parameters (malloc.h)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: the largest ``M_MMAP_THRESHOLD`` glibc accepts on 64-bit systems (``HEAP_MAX_SIZE / 2``)
MMAP_THRESHOLD_MAX = 32 * 1024 * 1024
#: keep up to this much freed memory at the top of the heap
TRIM_THRESHOLD = 2 ** 31 - 1

_done = False


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process (once); True when they were set,
    False where there is no glibc (macOS, musl, Windows) or it refused."""
    global _done
    if _done:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _done = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _done


__all__ = ["keep_freed_memory"]
