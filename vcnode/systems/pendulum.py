"""Gymnasium ``Pendulum-v1`` dynamics, batched over instances with their own g, m, l.

This is the exact update of ``gymnasium.envs.classic_control.PendulumEnv.step``
(semi-implicit Euler, speed clipped before the angle update), vectorised.

State and observation (θ = 0 is upright, θ grows counter-clockwise):

======  ==================  ========  =================
index   state               obs       unit
======  ==================  ========  =================
0       θ                   cos θ     rad / 1
1       θ̇                   sin θ     rad/s / 1
2       –                   θ̇         rad/s
======  ==================  ========  =================

Action: torque τ in N·m, clipped to [-2, 2].

Parameters: g (m/s², nominal 10), m (kg, nominal 1), l (m, nominal 1): a uniform rod
of mass m and length l pivoting at one end, inertia m l²/3, so

    θ̈ = 3 g / (2 l) · sin θ + 3 / (m l²) · τ
    θ̇' = clip(θ̇ + θ̈ dt, -8, 8);   θ' = θ + θ̇' dt;   dt = 0.05 s

Cost per step (Gymnasium's reward is its negative): normalize(θ)² + 0.1 θ̇² + 0.001 τ².

Start states (``mode``): ``"gym"`` θ ~ U(-π, π), θ̇ ~ U(-1, 1) as ``Pendulum-v1.reset``;
``"down"`` hanging straight down at rest (θ = π, θ̇ = 0).
"""

from __future__ import annotations

import numpy as np

from vcnode.systems.base import System

MAX_SPEED = 8.0
MAX_TORQUE = 2.0
DT = 0.05


def angle_normalize(theta: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to [-π, π)."""
    return ((theta + np.pi) % (2 * np.pi)) - np.pi


def pendulum_cost(state: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """Pendulum-v1 cost, shape (E,): normalize(θ)² + 0.1 θ̇² + 0.001 τ² with τ clipped."""
    tau = np.clip(np.asarray(torque, dtype=np.float64).reshape(len(state), -1)[:, 0], -MAX_TORQUE, MAX_TORQUE)
    return angle_normalize(state[:, 0]) ** 2 + 0.1 * state[:, 1] ** 2 + 0.001 * tau**2


def true_frequency(g: float, l: float) -> float:  # noqa: E741
    """Small-angle frequency ``sqrt(3 g / (2 l))`` (rad/s) of the rod about its hanging equilibrium."""
    return float(np.sqrt(3.0 * g / (2.0 * l)))


def theta_from_obs(obs: np.ndarray) -> np.ndarray:
    """Angle θ (rad) from observations (..., 3) of (cos θ, sin θ, θ̇)."""
    return np.arctan2(obs[..., 1], obs[..., 0])


class Pendulum(System):
    """Batched Gymnasium Pendulum-v1 with per-instance g, m, l."""

    name = "pendulum"
    dt = DT
    param_names = ("g", "m", "l")
    nominal = np.array([10.0, 1.0, 1.0])
    state_dim = 2
    obs_dim = 3
    action_dim = 1
    action_low = np.array([-MAX_TORQUE])
    action_high = np.array([MAX_TORQUE])

    def initial_state(self, rng: np.random.Generator, n: int, mode: str = "gym") -> np.ndarray:
        if mode in ("gym", "default"):
            return rng.uniform(low=[-np.pi, -1.0], high=[np.pi, 1.0], size=(n, 2))
        if mode == "down":
            return np.tile([np.pi, 0.0], (n, 1))
        raise ValueError(f"unknown start mode {mode!r}; expected 'gym' or 'down'")

    def step(self, state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
        th, thdot = state[:, 0], state[:, 1]
        g, m, l = params[:, 0], params[:, 1], params[:, 2]
        u = np.clip(action[:, 0], -MAX_TORQUE, MAX_TORQUE)
        newthdot = thdot + (3 * g / (2 * l) * np.sin(th) + 3.0 / (m * l**2) * u) * DT
        newthdot = np.clip(newthdot, -MAX_SPEED, MAX_SPEED)
        newth = th + newthdot * DT
        return np.stack([newth, newthdot], axis=1)

    def observe(self, state: np.ndarray) -> np.ndarray:
        return np.stack([np.cos(state[:, 0]), np.sin(state[:, 0]), state[:, 1]], axis=1)
