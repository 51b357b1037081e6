"""Classical reference: energy-shaping swing-up plus LQR balance, on the true parameters.

For the Pendulum-v1 rod (θ = 0 upright, inertia I = m l²/3, centre of mass at l/2)
the energy is ``E = ½ I θ̇² + ½ m g l cos θ`` and upright at rest has ``E* = ½ m g l``.
Because ``dE/dt = θ̇ τ``, the swing-up law

    τ = clip(k_E · (E* - E) · θ̇ · 3 / (m l²), -2, 2)      (sign +2 when θ̇ = 0 and E < E*)

pumps energy towards ``E*`` (k_E is relative, so the gain scales with the instance).
Near upright (``|θ| < balance_angle`` and ``|θ̇| < balance_speed``) an infinite-horizon
discrete LQR on the exact linearisation of the Pendulum-v1 update (semi-implicit Euler)

    A = [[1 + a dt², dt], [a dt, 1]],  B = [[b dt²], [b dt]],  a = 3g/(2l), b = 3/(m l²)

with the task weights Q = diag(1, 0.1), R = 0.001 takes over: ``τ = clip(-K x, -2, 2)``.
Batched over instances: every instance has its own g, m, l and gain K.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from vcnode.systems.pendulum import DT, MAX_TORQUE, angle_normalize


@dataclass(frozen=True)
class EnergyLQRConfig:
    """Gains and switching region of the energy-shaping + LQR controller."""

    #: relative energy-pumping gain (per unit of (E* - E)/E*)
    k_energy: float = 20.0
    #: switch to LQR when |θ| (rad) and |θ̇| (rad/s) are below these
    balance_angle: float = 0.5
    balance_speed: float = 4.0
    #: LQR weights (the task's cost): diag(Q_theta, Q_speed), R
    q_theta: float = 1.0
    q_speed: float = 0.1
    r: float = 0.001


def pendulum_linearisation(params: np.ndarray, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """Discrete linearisation at upright of the Pendulum-v1 update: ``A (E,2,2)``, ``B (E,2,1)``
    for params ``(E, 3)`` as (g, m, l)."""
    g, m, l = params[:, 0], params[:, 1], params[:, 2]
    a = 3 * g / (2 * l)
    b = 3 / (m * l**2)
    E = len(params)
    A = np.empty((E, 2, 2))
    A[:, 0, 0] = 1 + a * dt**2
    A[:, 0, 1] = dt
    A[:, 1, 0] = a * dt
    A[:, 1, 1] = 1.0
    B = np.stack([b * dt**2, b * dt], axis=1)[:, :, None]
    return A, B


class EnergyLQRController:
    """Batched energy-shaping swing-up + LQR balance using the true ``params (E, 3)``."""

    name = "energy_lqr"
    needs_history = False

    def __init__(self, params: np.ndarray, config: EnergyLQRConfig | None = None) -> None:
        self.config = config or EnergyLQRConfig()
        self.params = np.asarray(params, dtype=np.float64).reshape(-1, 3)
        A, B = pendulum_linearisation(self.params)
        Q = np.diag([self.config.q_theta, self.config.q_speed])
        R = np.array([[self.config.r]])
        K = np.empty((len(A), 1, 2))
        for i in range(len(A)):
            P = solve_discrete_are(A[i], B[i], Q, R)
            K[i] = np.linalg.solve(R + B[i].T @ P @ B[i], B[i].T @ P @ A[i])
        #: LQR gains (E, 1, 2): τ = -K [θ, θ̇]
        self.K = K

    def reset(self, n: int | None = None) -> None:
        """Stateless; present for the controller interface (``n`` is ignored)."""

    def act_state(self, state: np.ndarray) -> tuple[np.ndarray, dict]:
        """Torques (E, 1) for true states ``(E, 2)`` as (θ, θ̇)."""
        cfg = self.config
        g, m, l = self.params[:, 0], self.params[:, 1], self.params[:, 2]
        th = angle_normalize(state[:, 0])
        thd = state[:, 1]
        inertia = m * l**2 / 3
        e_star = 0.5 * m * g * l
        energy = 0.5 * inertia * thd**2 + 0.5 * m * g * l * np.cos(th)
        direction = np.where(thd == 0, 1.0, thd)
        u_swing = cfg.k_energy * (e_star - energy) / e_star * direction / inertia
        u_swing = np.where((thd == 0) & (energy < e_star), MAX_TORQUE, u_swing)
        x = np.stack([th, thd], axis=1)
        u_lqr = -np.einsum("eij,ej->ei", self.K, x)[:, 0]
        balance = (np.abs(th) < cfg.balance_angle) & (np.abs(thd) < cfg.balance_speed)
        u = np.clip(np.where(balance, u_lqr, u_swing), -MAX_TORQUE, MAX_TORQUE)
        return u[:, None], {"balance": balance}

    def act_batch(self, obs_history, u_history, obs: np.ndarray) -> tuple[np.ndarray, dict]:
        """Controller interface on observations ``(E, 3)`` as (cos θ, sin θ, θ̇); the history
        is not needed (the true parameters are known)."""
        state = np.stack([np.arctan2(obs[:, 1], obs[:, 0]), obs[:, 2]], axis=1)
        return self.act_state(state)


__all__ = ["EnergyLQRConfig", "EnergyLQRController", "pendulum_linearisation"]
