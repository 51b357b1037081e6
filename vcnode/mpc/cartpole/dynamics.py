"""The cart-pole's true equations with their derivatives, for the true-dynamics references.

The same update as :meth:`vcnode.systems.cartpole.CartPole.step` (Gymnasium's equations,
explicit Euler, τ = 0.02 s), written so that the references can differentiate it: state
``s = (x, ẋ, θ, θ̇)``, force ``F`` in N, params ``(g, m_cart, m_pole, l)`` (l the half-length):

    temp = (F + m l θ̇² sin θ) / (M + m)
    θ̈    = (g sin θ − cos θ · temp) / (l (4/3 − m cos² θ / (M + m)))
    ẍ    = temp − m l θ̈ cos θ / (M + m)
    s'   = s + τ (ẋ, ẍ, θ̇, θ̈)

The force is *not* clipped here (the callers keep it within ±10 N).
"""

from __future__ import annotations

import numpy as np

from vcnode.systems.cartpole import TAU


def _split(params: np.ndarray):
    p = np.asarray(params, dtype=np.float64)
    return p[..., 0], p[..., 1], p[..., 2], p[..., 3]


def accelerations(state: np.ndarray, force: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(ẍ, θ̈)``, each ``(...)``, for states ``(..., 4)``, forces ``(...)`` in N and params ``(..., 4)``."""
    g, m_cart, m_pole, half = _split(params)
    theta, theta_dot = state[..., 2], state[..., 3]
    total = m_cart + m_pole
    cos, sin = np.cos(theta), np.sin(theta)
    temp = (force + m_pole * half * theta_dot**2 * sin) / total
    theta_acc = (g * sin - cos * temp) / (half * (4.0 / 3.0 - m_pole * cos**2 / total))
    return temp - m_pole * half * theta_acc * cos / total, theta_acc


def euler_step(state: np.ndarray, force: np.ndarray, params: np.ndarray, dt: float = TAU) -> np.ndarray:
    """The next states ``(..., 4)`` (explicit Euler over ``dt`` seconds)."""
    x_acc, theta_acc = accelerations(state, force, params)
    out = np.empty(np.broadcast_shapes(np.shape(state), np.shape(x_acc) + (4,)))
    out[..., 0] = state[..., 0] + dt * state[..., 1]
    out[..., 1] = state[..., 1] + dt * x_acc
    out[..., 2] = state[..., 2] + dt * state[..., 3]
    out[..., 3] = state[..., 3] + dt * theta_acc
    return out


def euler_jacobians(state: np.ndarray, force: np.ndarray, params: np.ndarray,
                    dt: float = TAU) -> tuple[np.ndarray, np.ndarray]:
    """``∂s'/∂s (..., 4, 4)`` and ``∂s'/∂F (..., 4)`` of :func:`euler_step`."""
    g, m_cart, m_pole, half = _split(params)
    theta, theta_dot = state[..., 2], state[..., 3]
    total = m_cart + m_pole
    pml = m_pole * half
    cos, sin = np.cos(theta), np.sin(theta)
    temp = (force + pml * theta_dot**2 * sin) / total
    dtemp_dth, dtemp_dw, dtemp_df = pml * theta_dot**2 * cos / total, 2 * pml * theta_dot * sin / total, 1.0 / total
    den = half * (4.0 / 3.0 - m_pole * cos**2 / total)
    dden_dth = half * 2 * m_pole * cos * sin / total
    num = g * sin - cos * temp
    theta_acc = num / den
    dacc_dth = ((g * cos + sin * temp - cos * dtemp_dth) * den - num * dden_dth) / den**2
    dacc_dw = -cos * dtemp_dw / den
    dacc_df = -cos * dtemp_df / den
    dxacc_dth = dtemp_dth - pml / total * (dacc_dth * cos - theta_acc * sin)
    dxacc_dw = dtemp_dw - pml * cos * dacc_dw / total
    dxacc_df = dtemp_df - pml * cos * dacc_df / total
    shape = np.shape(theta)
    A = np.broadcast_to(np.eye(4), shape + (4, 4)).copy()
    A[..., 0, 1] += dt
    A[..., 2, 3] += dt
    A[..., 1, 2] += dt * dxacc_dth
    A[..., 1, 3] += dt * dxacc_dw
    A[..., 3, 2] += dt * dacc_dth
    A[..., 3, 3] += dt * dacc_dw
    B = np.zeros(shape + (4,))
    B[..., 1] = dt * dxacc_df
    B[..., 3] = dt * dacc_df
    return A, B


def upright_linearisation(params: np.ndarray, dt: float = TAU) -> tuple[np.ndarray, np.ndarray]:
    """The Euler update linearised at upright at rest: ``A (E, 4, 4)``, ``B (E, 4, 1)`` for params ``(E, 4)``."""
    params = np.asarray(params, dtype=np.float64).reshape(-1, 4)
    A, B = euler_jacobians(np.zeros((len(params), 4)), np.zeros(len(params)), params, dt)
    return A, B[..., None]


def state_from_obs(obs: np.ndarray) -> np.ndarray:
    """States ``(E, 4)`` (x, ẋ, θ, θ̇), θ in (-π, π], from observations ``(E, 5)`` (x, ẋ, cos θ, sin θ, θ̇)."""
    obs = np.asarray(obs, dtype=np.float64)
    return np.stack([obs[:, 0], obs[:, 1], np.arctan2(obs[:, 3], obs[:, 2]), obs[:, 4]], axis=1)


def pole_energy(state: np.ndarray, params: np.ndarray) -> np.ndarray:
    """The pole's energy about its pivot relative to upright at rest, ``(...)`` in units of
    ``m g l``: ``(½ · 4/3 m l² θ̇² + m g l (cos θ − 1)) / (m g l)``, −2 hanging down at rest."""
    g, _, _, half = _split(params)
    return (2.0 / 3.0) * half * state[..., 3] ** 2 / g + np.cos(state[..., 2]) - 1.0


__all__ = ["accelerations", "euler_jacobians", "euler_step", "pole_energy", "state_from_obs", "upright_linearisation"]
