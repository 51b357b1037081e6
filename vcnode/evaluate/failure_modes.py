"""How each episode of a control evaluation ended: held, held off, over the top, fell back, late, never up.

The success rules say *whether* a swing-up worked; this says *how* it failed. It reads the
wrapped angle θ(t) of an episode and its *visits* to CaDM's region |θ| < π/3, maximal runs of
states inside it; only visits that end in the controlled part (from ``start_step`` on, after
the excitation) count. A visit that ends leaves either on the other
side of upright (the pendulum passed *over the top*: it arrived with more energy than it
could be braked from) or on the side it came from (it *fell back*: it arrived short, or was
caught and lost). The side it came from is the sign of θ at the state before the visit (or
at the visit's first state, for a visit from t = 0).

Modes (:data:`MODES`), one per episode, decided in this order:

- ``held``: passes CaDM's rule and the strict rule;
- ``held_off``: passes CaDM's rule, not the strict one (held, but off upright or moving);
- ``over_the_top`` / ``fell_back``: fails CaDM's rule; how the *first* controlled visit that
  ended, ended: the first attempt to catch the pendulum, which decides whether it is held in
  time (a pendulum that passes over the top often keeps spinning, each turn another pass);
- ``late``: fails CaDM's rule, and no such visit ended: it got there once, too late to stay
  100 steps;
- ``never_up``: fails CaDM's rule and no controlled state was inside the region.
"""

from __future__ import annotations

import numpy as np

from vcnode.mpc.pendulum.success import CADM_LIMIT

MODES = ("held", "held_off", "over_the_top", "fell_back", "late", "never_up")
#: CaDM's region (|θ| below this, rad), the one its success rule counts
REGION = CADM_LIMIT


def first_exit_over_the_top(theta: np.ndarray, start_step: int = 0) -> bool | None:
    """For one episode's wrapped angles ``theta (T,)`` (rad): whether the first visit to the
    region that ends at or after ``start_step`` left over the top (True) or fell back (False);
    None if no such visit ended (never inside, or inside up to the end). The side a visit came
    from is that of the state before it (of its first state, for a visit from t = 0)."""
    inside = np.abs(theta) < REGION
    exits = np.flatnonzero(inside[:-1] & ~inside[1:])  # last state inside before leaving
    exits = exits[exits >= start_step]
    if len(exits) == 0:
        return None
    e = exits[0]
    entries = np.flatnonzero(~inside[:e] & inside[1:e + 1])  # last state outside before entering
    before = theta[entries[-1]] if len(entries) else theta[0]
    return bool(np.sign(theta[e + 1]) != np.sign(before))


def episode_modes(theta: np.ndarray, cadm: np.ndarray, strict: np.ndarray, start_step: int = 0) -> np.ndarray:
    """Mode names ``(E,)`` (from :data:`MODES`) of ``E`` episodes: wrapped angles ``theta
    (E, T+1)`` (rad), their success flags ``cadm``, ``strict`` (E,) and the first controlled
    step ``start_step``."""
    theta = np.asarray(theta, dtype=np.float64)
    modes = []
    for th, c, s in zip(theta, np.asarray(cadm, bool), np.asarray(strict, bool)):
        if c:
            modes.append("held" if s else "held_off")
        else:
            over = first_exit_over_the_top(th, start_step)
            if over is None:
                up = np.any(np.abs(th[start_step:]) < REGION)
                modes.append("late" if up else "never_up")
            else:
                modes.append("over_the_top" if over else "fell_back")
    return np.array(modes, dtype=f"<U{max(map(len, MODES))}")


def mode_fractions(modes: np.ndarray) -> dict[str, float]:
    """``{mode: fraction of the episodes}`` for every mode of :data:`MODES` (0 for absent ones)."""
    modes = np.asarray(modes)
    n = max(len(modes), 1)
    return {m: float(np.sum(modes == m)) / n for m in MODES}


__all__ = ["MODES", "REGION", "episode_modes", "first_exit_over_the_top", "mode_fractions"]
