"""The cart-pole swing-up (Gymnasium's ``CartPole`` equations, continuous force) as a task.

Observation ``x = (x, ẋ, cos θ, sin θ, θ̇)`` (:class:`~vcnode.systems.cartpole.CartPole`),
force ±10 N, θ = 0 upright, the track ±2.4 m. Target: the pole upright at the track centre, at
rest, ``x* = (0, 0, 1, 0, 0)``.

The task's own cost (:func:`swingup_cost`, what the evaluation scores), on the state *before*
each step and the clipped force:

    wrap(θ)² + 0.1 x² + 0.01 θ̇² + 0.001 F²

The planned stage cost is the same quadratic on the coordinates ``c = (x, θ, ẋ, θ̇, w)`` (θ
angular, wrapped): weights ``(position_weight, 1, cart_speed_weight, speed_weight,
track_weight)`` and ``force_weight`` on F²; with ``track_weight`` 0 exactly the task's cost
(``cart_speed_weight`` 0: the cost has no ẋ term; a small one is there for a planner that needs
it). ``w = max(0, |x| − track_margin)`` is the *track wall* (named, switchable: weight 0 turns it
off), the soft wall the iLQR reference also plans with: the task's cost alone does not forbid a
plan that swings the pole up by running the cart off the ±2.4 m track, and the learned model,
trained within about ±3 m, predicts nothing reliable out there.

Regions, one definition each: *near the target* is the pole within ``upright_cos`` of upright
(cos θ ≥ cos 0.2: |θ| ≤ 0.2 rad, the swing-up rule's), ``|θ̇| ≤ held_speed`` (1 rad/s) and the
cart inside the track, ``|x| ≤ 2.4`` m. No shaping hooks.

Conventions (:mod:`vcnode.mpc.cartpole.success`): the cost is taken on the state before each
step with the clipped force; success is judged on the 500 states after each step; θ is wrapped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vcnode.mpc.task import Task, wrap_angle
from vcnode.systems.cartpole import MAX_FORCE, CartPole

#: the track: the cart is inside while |x| ≤ this (m), as CartPole-v1's ``x_threshold``
TRACK_LIMIT = 2.4
#: the swing-up rule's region: |θ| ≤ this (rad) ...
HELD_ANGLE = 0.2
#: ... and |θ̇| below this (rad/s)
HELD_SPEED = 1.0


def swingup_cost(state: np.ndarray, force: np.ndarray) -> np.ndarray:
    """The task's cost per step, shape (E,): ``wrap(θ)² + 0.1 x² + 0.01 θ̇² + 0.001 F²`` for
    states ``(E, 4)`` as (x, ẋ, θ, θ̇) and forces ``(E, 1)`` in N, clipped to ±10."""
    state = np.asarray(state, dtype=np.float64)
    f = np.clip(np.asarray(force, dtype=np.float64).reshape(len(state), -1)[:, 0], -MAX_FORCE, MAX_FORCE)
    return wrap_angle(state[:, 2]) ** 2 + 0.1 * state[:, 0] ** 2 + 0.01 * state[:, 3] ** 2 + 0.001 * f**2


@dataclass(frozen=True)
class CartPoleSwingUp(Task):
    """The cart-pole swing-up task and its planned weights (see the module docstring)."""

    #: weight of x² in the planned stage cost (the task's own: 0.1)
    position_weight: float = 0.1
    #: weight of ẋ² (the task's own: 0)
    cart_speed_weight: float = 0.0
    #: weight of θ̇² (the task's own: 0.01)
    speed_weight: float = 0.01
    #: weight of F² (the task's own: 0.001)
    force_weight: float = 0.001
    #: control steps per planning stage (the force held over each): 2, so that the latent MPC's
    #: stages are 0.04 s and its horizon looks twice as far for the same QP (1: every step)
    stage_steps: int = 2
    #: the track wall: weight of max(0, |x| − track_margin)² (0: off) ...
    track_weight: float = 100.0
    #: ... and where it starts (m)
    track_margin: float = 2.0
    #: near the target: cos θ at least this (cos 0.2) ...
    upright_cos: float = math.cos(HELD_ANGLE)
    #: ... and |θ̇| at most this (rad/s), and the cart inside the track
    held_speed: float = HELD_SPEED

    obs_dim = CartPole.obs_dim
    act_dim = CartPole.action_dim
    u_low = np.asarray(CartPole.action_low, dtype=np.float64)
    u_high = np.asarray(CartPole.action_high, dtype=np.float64)
    target = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    #: the coordinates (x, θ, ẋ, θ̇, wall): only θ is an angle
    angular = np.array([False, True, False, False, False])

    def __post_init__(self) -> None:
        if not (isinstance(self.stage_steps, int) and self.stage_steps >= 1):
            raise ValueError(f"stage_steps must be an integer of at least 1, got {self.stage_steps}")
        for name in ("position_weight", "speed_weight", "force_weight"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be finite and positive, got {getattr(self, name)}")
        for name in ("cart_speed_weight", "held_speed", "track_weight", "track_margin"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be finite and at least 0, got {getattr(self, name)}")
        if not -1 <= self.upright_cos <= 1:
            raise ValueError(f"upright_cos must be in [-1, 1], got {self.upright_cos}")

    @property
    def weights(self) -> np.ndarray:
        """(5,) stage weights of (x, θ, ẋ, θ̇, wall)."""
        return np.array([self.position_weight, 1.0, self.cart_speed_weight, self.speed_weight, self.track_weight])

    @property
    def control_weight(self) -> np.ndarray:
        """(1, 1) weight of F²."""
        return np.array([[self.force_weight]])

    def coordinates(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x, θ, ẋ, θ̇, wall)`` of observations ``x (M, 5)`` and their Jacobian ``(M, 5, 5)``
        (θ = atan2(sin, cos); also off the unit circle, as decoded observations are; wall =
        max(0, |x| − track_margin))."""
        x = np.asarray(x, dtype=np.float64)
        c, s = x[:, 2], x[:, 3]
        rho = np.maximum(c**2 + s**2, 1e-6)
        beyond = np.abs(x[:, 0]) - self.track_margin
        dc = np.zeros((len(x), 5, 5))
        dc[:, 0, 0] = 1.0
        dc[:, 1, 2], dc[:, 1, 3] = -s / rho, c / rho
        dc[:, 2, 1] = 1.0
        dc[:, 3, 4] = 1.0
        dc[:, 4, 0] = np.where(beyond > 0, np.sign(x[:, 0]), 0.0)
        return np.stack([x[:, 0], np.arctan2(s, c), x[:, 1], x[:, 4], np.maximum(beyond, 0.0)], axis=1), dc

    def stage_cost(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The planned stage cost ``(M,)`` of observations ``x (M, 5)`` and forces ``u (M, 1)``:
        ``Σ_i w_i diff_i(c_i(x), c_i*)² + force_weight · F²`` (F as given, not clipped)."""
        c, _ = self.coordinates(x)
        d = self.difference(c, self.coordinates(self.target[None])[0][0])
        u = np.asarray(u, dtype=np.float64).reshape(len(c), self.act_dim)
        return d**2 @ self.weights + np.einsum("mi,ij,mj->m", u, self.control_weight, u)

    def near_target(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        return (x[..., 2] >= self.upright_cos) & (np.abs(x[..., 4]) <= self.held_speed) & (np.abs(x[..., 0]) <= TRACK_LIMIT)


__all__ = ["CartPoleSwingUp", "HELD_ANGLE", "HELD_SPEED", "TRACK_LIMIT", "swingup_cost"]
