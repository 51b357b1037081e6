"""True-dynamics reference: energy-shaping swing-up with an LQR catch, for the cart-pole.

**Swing-up.** The pole's energy about its pivot, relative to upright at rest and in units of
``m g l`` (:func:`~vcnode.mpc.cartpole.dynamics.pole_energy`), is
``Ê = (½ · 4/3 m l² θ̇² + m g l (cos θ − 1)) / (m g l)``: −2 hanging down, 0 upright at rest.
The cart's acceleration ``a`` drives it, ``dÊ/dt = −a θ̇ cos θ / g``, so (Åström and Furuta's law)

    a = clip(k_energy · g · Ê · sign(θ̇ cos θ), ±max_accel) − k_position · x − k_velocity · ẋ

pumps ``Ê`` towards 0 (``sign(0) = +1``: a pole hanging at rest is kicked), the last two terms
keeping the cart near the track's centre. The force that gives the cart this acceleration
follows from the equations of :mod:`vcnode.systems.cartpole` with the controller's parameters:

    F = (M + m − ¾ m cos² θ) a + ¾ m g sin θ cos θ − m l θ̇² sin θ,   clipped to ±10 N.

**Catch.** An infinite-horizon discrete LQR on the Euler update linearised at upright
(:func:`~vcnode.mpc.cartpole.dynamics.upright_linearisation`), with ``Q = diag(q)`` on
``(x, ẋ, θ, θ̇)`` and ``R = r``, takes over wherever its cost-to-go ``sᵀ P s`` (θ wrapped) is
below ``catch_value`` with the pole above horizontal: ``F = clip(−K s, ±10)``. A cost-to-go
threshold, unlike an angle one, also refuses a cart that arrives too fast or too far out.
The catch's weights are not the task's (its ẋ weight 0.1 and ``r = 0.01`` instead of 0 and
0.001): the softer gain saturates less while catching.

Batched over instances, each with its own parameters and gain. Give the instance's *true*
parameters for the reference; the family's nominal ones for the nominal-knowledge baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from vcnode.mpc.cartpole.dynamics import pole_energy, state_from_obs, upright_linearisation
from vcnode.mpc.task import wrap_angle
from vcnode.systems.cartpole import MAX_FORCE, check_cartpole_params


@dataclass(frozen=True)
class CartPoleEnergyLQRConfig:
    """Gains and catch region of :class:`CartPoleEnergyLQR`."""

    #: cart acceleration per unit of energy deficit Ê, in g
    k_energy: float = 4.0
    #: the pumping acceleration's bound, m/s²
    max_accel: float = 12.0
    #: cart centring while swinging: acceleration per m of x (1/s²) and per m/s of ẋ (1/s)
    k_position: float = 4.5
    k_velocity: float = 4.0
    #: the LQR catches where its cost-to-go sᵀPs is below this (and cos θ > 0)
    catch_value: float = 30.0
    #: the catch's LQR weights: Q = diag(q) on (x, ẋ, θ, θ̇), R = r
    q: tuple[float, float, float, float] = (0.1, 0.1, 1.0, 0.01)
    r: float = 0.01


def cartpole_lqr(params: np.ndarray, q: tuple[float, ...], r: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR at upright for params ``(E, 4)``: gains ``K (E, 1, 4)`` (``F = −K s``) and
    cost-to-go matrices ``P (E, 4, 4)``, from :func:`scipy.linalg.solve_discrete_are`."""
    A, B = upright_linearisation(params)
    Q, R = np.diag(np.asarray(q, dtype=np.float64)), np.array([[float(r)]])
    K, P = np.empty((len(A), 1, 4)), np.empty((len(A), 4, 4))
    for i in range(len(A)):
        P[i] = solve_discrete_are(A[i], B[i], Q, R)
        K[i] = np.linalg.solve(R + B[i].T @ P[i] @ B[i], B[i].T @ P[i] @ A[i])
    return K, P


class CartPoleEnergyLQR:
    """Batched energy-shaping swing-up + LQR catch with parameters ``params (E, 4)`` (g,
    m_cart, m_pole, l) (see the module docstring)."""

    name = "energy_lqr"
    needs_history = False

    def __init__(self, params: np.ndarray, config: CartPoleEnergyLQRConfig | None = None) -> None:
        self.config = config or CartPoleEnergyLQRConfig()
        self.params = check_cartpole_params(np.asarray(params, dtype=np.float64).reshape(-1, 4))
        #: LQR gains (E, 1, 4) and cost-to-go (E, 4, 4) on (x, ẋ, θ, θ̇)
        self.K, self.P = cartpole_lqr(self.params, self.config.q, self.config.r)

    def reset(self, n: int | None = None) -> None:
        """Stateless; present for the controller interface (``n`` is ignored)."""

    def act_state(self, state: np.ndarray) -> tuple[np.ndarray, dict]:
        """Forces ``(E, 1)`` in N for states ``(E, 4)`` as (x, ẋ, θ, θ̇); ``info["caught"] (E,)``:
        the LQR acted."""
        cfg = self.config
        g, m_cart, m_pole, half = self.params.T
        s = np.asarray(state, dtype=np.float64).copy()
        s[:, 2] = wrap_angle(s[:, 2])
        x, x_dot, theta, theta_dot = s.T
        cos, sin = np.cos(theta), np.sin(theta)
        pump = np.where(theta_dot * cos == 0, 1.0, np.sign(theta_dot * cos))
        accel = np.clip(cfg.k_energy * g * pole_energy(s, self.params) * pump, -cfg.max_accel, cfg.max_accel)
        accel = accel - cfg.k_position * x - cfg.k_velocity * x_dot
        f_swing = ((m_cart + m_pole - 0.75 * m_pole * cos**2) * accel + 0.75 * m_pole * g * sin * cos
                   - m_pole * half * theta_dot**2 * sin)
        f_lqr = -np.einsum("eij,ej->ei", self.K, s)[:, 0]
        caught = (np.einsum("ei,eij,ej->e", s, self.P, s) < cfg.catch_value) & (cos > 0)
        force = np.clip(np.where(caught, f_lqr, f_swing), -MAX_FORCE, MAX_FORCE)
        return force[:, None], {"caught": caught}

    def act_batch(self, obs_history, u_history, obs: np.ndarray) -> tuple[np.ndarray, dict]:
        """Controller interface on observations ``(E, 5)`` as (x, ẋ, cos θ, sin θ, θ̇); the
        history is not needed (the parameters are given)."""
        return self.act_state(state_from_obs(obs))


__all__ = ["CartPoleEnergyLQR", "CartPoleEnergyLQRConfig", "cartpole_lqr"]
