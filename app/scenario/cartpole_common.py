"""What the cart-pole's scenarios share: the family's constants, the simulator they drive, the
training range, and the angle and observation conversions.

Units: x in m, ẋ in m/s, θ in rad (0 = the pole upright, continuous), θ̇ in rad/s, the force F
in N (±10); g in m/s², m_cart and m_pole in kg, l the pole's *half*-length in m (as Gymnasium's
``CartPole-v1``). States are ``(x, ẋ, θ, θ̇)``, observations ``(x, ẋ, cos θ, sin θ, θ̇)``
(:mod:`vcnode.systems.cartpole`).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from vcnode.data.randomize import TRUNCATE
from vcnode.systems.cartpole import MAX_FORCE, CartPole

#: the parameters in the order of ``CartPole.param_names``: g, m_cart, m_pole, l
CARTPOLE_PARAMS: tuple[str, ...] = tuple(CartPole.param_names)
#: nominal values of the family (Gymnasium's CartPole-v1): m/s², kg, kg, m
CARTPOLE_NOMINAL: dict[str, float] = {name: float(v) for name, v in zip(CARTPOLE_PARAMS, CartPole.nominal)}
#: units of each parameter
CARTPOLE_UNITS = {"g": "m/s²", "m_cart": "kg", "m_pole": "kg", "l": "m"}
#: training range of every parameter, as multiples of its nominal value
CARTPOLE_TRAINING_RANGE = TRUNCATE
#: control period, s
CARTPOLE_DT = float(CartPole.dt)
#: the force bound, N
FORCE_LIMIT = float(MAX_FORCE)


class CartPoleSim(Protocol):
    """What the scenarios need of a single-instance simulator
    (:class:`vcnode.systems.mujoco_cartpole.MujocoCartPoleSim` fits)."""

    def set_params(self, g: float, m_cart: float, m_pole: float, l: float) -> None: ...  # noqa: E741

    def reset(self, state: np.ndarray) -> np.ndarray: ...

    def step(self, force: float) -> np.ndarray: ...


def param_vector(params: dict[str, float]) -> np.ndarray:
    """``{"g": …, "m_cart": …, "m_pole": …, "l": …}`` -> (4,) float64 in that order."""
    return np.array([float(params[name]) for name in CARTPOLE_PARAMS], dtype=np.float64)


def cartpole_in_training_range(params: dict[str, float]) -> dict[str, bool]:
    """Per parameter: is it inside the training range ``[0.4, 1.6] ×`` nominal?"""
    lo, hi = CARTPOLE_TRAINING_RANGE
    return {name: bool(lo * CARTPOLE_NOMINAL[name] - 1e-9 <= float(params[name]) <= hi * CARTPOLE_NOMINAL[name] + 1e-9)
            for name in CARTPOLE_PARAMS}


def pole_frequency(g: float, m_cart: float, m_pole: float, l: float) -> float:  # noqa: E741
    """ω₀ = √(g / (l (4/3 − m_pole / (m_cart + m_pole)))) in rad/s: the pole's small-angle
    frequency about hanging down with the cart free (F = 0), and the rate at which it falls
    away from upright (the equations of :mod:`vcnode.systems.cartpole` linearised at θ = π
    and θ = 0: θ̈ = ∓ω₀² (θ − θ*) + …)."""
    return math.sqrt(g / (l * (4.0 / 3.0 - m_pole / (m_cart + m_pole))))


def observe_cartpole(states: np.ndarray) -> np.ndarray:
    """(…, 4) (x, ẋ, θ, θ̇) -> (…, 5) (x, ẋ, cos θ, sin θ, θ̇)."""
    s = np.asarray(states, dtype=np.float64)
    return np.stack([s[..., 0], s[..., 1], np.cos(s[..., 2]), np.sin(s[..., 2]), s[..., 3]], axis=-1)


def cartpole_theta(obs: np.ndarray) -> np.ndarray:
    """θ = atan2(sin θ, cos θ) in (-π, π] of observations (…, 5)."""
    obs = np.asarray(obs, dtype=np.float64)
    return np.arctan2(obs[..., 3], obs[..., 2])


def wrap(theta: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped to [-π, π) (0 = upright)."""
    return np.mod(np.asarray(theta, dtype=np.float64) + math.pi, 2 * math.pi) - math.pi
