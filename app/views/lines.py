"""Polylines as uPlot wants them: wrapped angles broken where they jump, cut into a fixed
number of series, merged onto one shared x.

Angles on the plots are θ measured from upright (θ = 0 the rod points up) and wrapped, so
they never climb past 2π when the rod spins: the identification's plots wrap to [0, 2π)
(hanging down is π, in the middle, so a swing is one continuous curve), the swing-up's to
[-π, π) (the goal, upright, is 0). A line is broken (NaN) where the wrapped angle jumps.
uPlot needs one shared, sorted x: a series is NaN where the x belongs to another.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_hanging(theta: np.ndarray) -> np.ndarray:
    """θ from upright wrapped to [0, 2π) (hanging down = π), rad, NaN where it jumps."""
    return _break_jumps(np.mod(np.asarray(theta, dtype=np.float64), TWO_PI))


def wrap_upright(theta: np.ndarray) -> np.ndarray:
    """θ from upright wrapped to [-π, π) (upright = 0), rad, NaN where it jumps."""
    return _break_jumps(np.mod(np.asarray(theta, dtype=np.float64) + math.pi, TWO_PI) - math.pi)


def _break_jumps(y: np.ndarray) -> np.ndarray:
    y = y.copy()
    finite = np.flatnonzero(np.isfinite(y))
    if len(finite) > 1:
        jumps = finite[1:][np.abs(np.diff(y[finite])) > math.pi]
        y[jumps] = np.nan  # no vertical line across the plot where the angle wraps
    return y


def pieces(x: np.ndarray, y: np.ndarray, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """A polyline cut at its NaNs into exactly ``n`` pieces (empty ones padded; pieces past the
    ``n``-th joined to the last). uPlot draws across NaN, so each piece is its own series."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    cuts = np.flatnonzero(~np.isfinite(y))
    bounds = [0, *cuts.tolist(), len(y)]
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        a = a + 1 if a in cuts else a
        if b > a:
            out.append((x[a:b], y[a:b]))
    while len(out) > n:
        (xa, ya), (xb, yb) = out[-2], out.pop()
        out[-1] = (np.concatenate([xa, xb]), np.concatenate([ya, yb]))
    empty = (np.zeros(0), np.zeros(0))
    return out + [empty] * (n - len(out))


def pieces_series(n: int, first: dict) -> list[dict]:
    """``first`` and ``n - 1`` unlabelled copies (no legend entry) for the other pieces."""
    return [first] + [{**first, "label": ""} for _ in range(n - 1)]


#: pieces of a wrapped angle per line (a 30-step window wraps at most twice at 8 rad/s)
PIECES = 3
#: pieces of the swing-up's closed loop (200 steps)
MPC_PIECES = 6


def merge(groups: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, ...]:
    """Polylines ``[(x_i, y_i), …]`` -> ``(x, y_1, …, y_n)`` on one sorted x (stable: equal x
    keep their order), each y NaN at the others' points."""
    x = np.concatenate([np.asarray(gx, dtype=np.float64) for gx, _ in groups])
    order = np.argsort(x, kind="stable")
    columns, offset = [], 0
    for gx, gy in groups:
        col = np.full(x.shape, np.nan)
        col[offset:offset + len(gx)] = np.asarray(gy, dtype=np.float64)
        columns.append(col[order])
        offset += len(gx)
    return (x[order], *columns)


def now_line(t: float, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """A vertical "now" line at time ``t`` from ``lo`` to ``hi``."""
    return np.array([t, t]), np.array([lo, hi])
