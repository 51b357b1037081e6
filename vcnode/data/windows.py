"""Cut episodes into fixed-length training windows that never straddle two instances.

A window is ``WINDOW = 61`` consecutive steps of one episode (instance):

- context: ``x[0:30], u[0:30]`` (``CONTEXT = 30`` observed (x, u) pairs)
- current state: ``x[30]``
- future controls: ``u[30:60]``; targets ``x[31:61]`` (``HORIZON = 30``)
- ``u[60]`` is carried along but unused.

Windowed arrays: ``x (W, 61, dx)``, ``u (W, 61, du)``, ``instance (W,)`` (the episode
index each window came from) and ``start (W,)`` (its first step in that episode).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CONTEXT = 30
HORIZON = 30
WINDOW = CONTEXT + 1 + HORIZON  # 61


@dataclass
class Windows:
    """Windows of ``length`` steps; ``instance[w]`` and ``start[w]`` locate window ``w``."""

    x: np.ndarray
    u: np.ndarray
    instance: np.ndarray
    start: np.ndarray

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def subset(self, idx: np.ndarray) -> "Windows":
        idx = np.asarray(idx)
        return Windows(self.x[idx], self.u[idx], self.instance[idx], self.start[idx])


def window_starts(n_steps: int, length: int = WINDOW, stride: int = 1) -> np.ndarray:
    """First steps of every window that fits in an episode of ``n_steps``: 0, stride, ...
    up to ``n_steps - length`` inclusive. Empty when the episode is shorter than ``length``."""
    if length <= 0 or stride <= 0:
        raise ValueError(f"length and stride must be positive, got {length} and {stride}")
    if n_steps < length:
        return np.zeros(0, dtype=np.int64)
    return np.arange(0, n_steps - length + 1, stride, dtype=np.int64)


def window_index(n_episodes: int, n_steps: int, length: int = WINDOW, stride: int = 1,
                 episodes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(instance (W,), start (W,))`` of every window, episode-major. ``episodes`` limits
    it to those episode indices (e.g. a train split). Lets a loader gather lazily."""
    eps = np.arange(n_episodes, dtype=np.int64) if episodes is None else np.asarray(episodes, dtype=np.int64)
    starts = window_starts(n_steps, length, stride)
    return np.repeat(eps, starts.size), np.tile(starts, eps.size)


def gather_windows(x: np.ndarray, u: np.ndarray, instance: np.ndarray, start: np.ndarray,
                   length: int = WINDOW) -> Windows:
    """Copy the windows at ``(instance, start)`` out of episodes ``x (E,T,dx)``, ``u (E,T,du)``."""
    instance = np.asarray(instance, dtype=np.int64)
    start = np.asarray(start, dtype=np.int64)
    steps = start[:, None] + np.arange(length)[None, :]  # (W, length)
    if steps.size and steps.max() >= x.shape[1]:
        raise ValueError(f"a window runs past the episode end ({x.shape[1]} steps)")
    return Windows(x[instance[:, None], steps], u[instance[:, None], steps], instance, start)


def make_windows(x: np.ndarray, u: np.ndarray, length: int = WINDOW, stride: int = 1,
                 episodes: np.ndarray | None = None) -> Windows:
    """All windows of ``length`` steps, every ``stride`` steps, of each episode of
    ``x (E,T,dx)`` / ``u (E,T,du)`` (or only of ``episodes``). Windows never cross episodes."""
    if x.shape[:2] != u.shape[:2]:
        raise ValueError(f"x {x.shape} and u {u.shape} disagree on (episodes, steps)")
    instance, start = window_index(x.shape[0], x.shape[1], length, stride, episodes)
    return gather_windows(x, u, instance, start, length)


__all__ = ["CONTEXT", "HORIZON", "WINDOW", "Windows", "gather_windows", "make_windows",
           "window_index", "window_starts"]
