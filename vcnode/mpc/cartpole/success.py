"""The cart-pole's success rules and episode scores, on wrapped angles θ (0 upright).

- **balance** (:func:`success_balance`): CartPole-v1's own limits for the whole episode: at
  every state |θ| ≤ 12° (``theta_threshold_radians``) and |x| ≤ 2.4 m (``x_threshold``);
  Gymnasium terminates as soon as either is exceeded;
- **swing-up** (:func:`success_swingup`): at each of the last 100 states |θ| ≤ 0.2 rad,
  |θ̇| < 1 rad/s and |x| ≤ 2.4 m, and the cart never leaves the track (|x| ≤ 2.4 m at every
  state).

Conventions (:func:`score_episodes` applies them): an episode of T = 500 steps has the states
``s_0 … s_T``; the cost of step t is taken on ``s_t`` (the state *before* the step) with the
clipped force ``F_t``; the rules are judged on ``s_1 … s_T``, the 500 states *after* each step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vcnode.mpc.cartpole.task import HELD_ANGLE, HELD_SPEED, TRACK_LIMIT, swingup_cost
from vcnode.mpc.task import wrap_angle
from vcnode.systems.cartpole import TAU

#: CartPole-v1's angle limit, 12° in rad
BALANCE_ANGLE = 12 * 2 * math.pi / 360
#: the swing-up rule's held window (states)
HELD_STEPS = 100


def _check(*arrays: np.ndarray) -> list[np.ndarray]:
    out = [np.asarray(a, dtype=np.float64) for a in arrays]
    if any(a.ndim != 2 or a.shape != out[0].shape for a in out):
        raise ValueError(f"expected arrays (E, T) of one shape; got {', '.join(str(a.shape) for a in out)}")
    return out


def _wrap(theta: np.ndarray) -> np.ndarray:
    """Angles in [-π, π], those already there unchanged (so a limit such as 0.2 rad is exact)."""
    return np.where(np.abs(theta) <= np.pi, theta, wrap_angle(theta))


def inside_track(x: np.ndarray) -> np.ndarray:
    """The cart never left the track: ``|x| ≤ 2.4`` at every state. ``x (E, T)`` m -> bool (E,)."""
    (x,) = _check(x)
    return np.all(np.abs(x) <= TRACK_LIMIT, axis=1)


def success_balance(x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """CartPole-v1's limits held at every state: ``|wrap θ| ≤ 12°`` and ``|x| ≤ 2.4``.
    ``x (E, T)`` m, ``theta (E, T)`` rad -> bool (E,)."""
    x, theta = _check(x, theta)
    return inside_track(x) & np.all(np.abs(_wrap(theta)) <= BALANCE_ANGLE, axis=1)


def held(x: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
    """Each state in the swing-up rule's region: ``|wrap θ| ≤ 0.2``, ``|θ̇| < 1``, ``|x| ≤ 2.4``.
    ``(E, T)`` -> bool (E, T)."""
    x, theta, theta_dot = _check(x, theta, theta_dot)
    return (np.abs(_wrap(theta)) <= HELD_ANGLE) & (np.abs(theta_dot) < HELD_SPEED) & (np.abs(x) <= TRACK_LIMIT)


def success_swingup(x: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, last: int = HELD_STEPS) -> np.ndarray:
    """Held (:func:`held`) at each of the last ``last`` states and never off the track.
    ``x (E, T)`` m, ``theta (E, T)`` rad, ``theta_dot (E, T)`` rad/s -> bool (E,)."""
    x, theta, theta_dot = _check(x, theta, theta_dot)
    if not 1 <= last <= x.shape[1]:
        raise ValueError(f"the held window ({last} states) must fit the episode ({x.shape[1]} states)")
    return inside_track(x) & np.all(held(x, theta, theta_dot)[:, -last:], axis=1)


def up_time(x: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, dt: float = TAU) -> np.ndarray:
    """Seconds until the pole is held (:func:`held`) for good: ``(k + 1) · dt`` for the first
    state ``k`` of the states after each step from which every later one is held; NaN where the
    last state is not held. ``(E, T)`` -> (E,)."""
    h = held(x, theta, theta_dot)
    run = np.cumprod(h[:, ::-1], axis=1).sum(axis=1)  # held states at the end
    T = h.shape[1]
    return np.where(run > 0, (T - run + 1) * dt, np.nan)


@dataclass(frozen=True)
class CartPoleScore:
    """Scores of E episodes (all (E,)): ``cost`` the summed task cost (:func:`swingup_cost`),
    ``balance`` and ``swingup`` the two rules, ``inside`` never off the track, ``up_s`` seconds
    until held for good (NaN: not held at the end), ``max_abs_x`` the farthest the cart went (m)."""

    cost: np.ndarray
    balance: np.ndarray
    swingup: np.ndarray
    inside: np.ndarray
    up_s: np.ndarray
    max_abs_x: np.ndarray


def score_episodes(state: np.ndarray, force: np.ndarray, dt: float = TAU) -> CartPoleScore:
    """Score episodes by the conventions above: ``state (E, T+1, 4)`` as (x, ẋ, θ, θ̇) from
    the start state on, ``force (E, T, 1)`` the applied forces in N (clipped here)."""
    state = np.asarray(state, dtype=np.float64)
    force = np.asarray(force, dtype=np.float64)
    if state.ndim != 3 or state.shape[2] != 4 or force.shape[:2] != (len(state), state.shape[1] - 1):
        raise ValueError(f"expected state (E, T+1, 4) and force (E, T, 1); got {state.shape}, {force.shape}")
    E, T = force.shape[:2]
    before = state[:, :-1].reshape(E * T, 4)
    cost = swingup_cost(before, force.reshape(E * T, -1)).reshape(E, T).sum(axis=1)
    after = state[:, 1:]
    x, theta, theta_dot = after[..., 0], after[..., 2], after[..., 3]
    return CartPoleScore(cost=cost, balance=success_balance(x, theta), swingup=success_swingup(x, theta, theta_dot),
                         inside=inside_track(x), up_s=up_time(x, theta, theta_dot, dt),
                         max_abs_x=np.abs(x).max(axis=1))


__all__ = ["BALANCE_ANGLE", "CartPoleScore", "HELD_STEPS", "held", "inside_track", "score_episodes",
           "success_balance", "success_swingup", "up_time"]
