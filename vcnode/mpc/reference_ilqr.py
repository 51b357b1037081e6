"""True-dynamics reference MPC: box-constrained iLQR on the exact Pendulum-v1 update.

Same horizon (24) and the same cost as the learned controller's task,
``c(x, u) = normalize(θ)² + 0.1 θ̇² + 0.001 u²`` summed over k = 0 … H-1, plus the state
part at k = H (no other terminal term). Dynamics are the true, per-instance Pendulum-v1
equations (speed clip included; its derivative is zero where the clip is active).

Batched over E instances in numpy: each MPC step runs ``iterations`` iLQR iterations on
all instances at once, warm-started from the previous plan shifted by one step (zeros at
the first step). The backward pass handles the torque box exactly for the scalar control
(clamped feedforward, zero feedback gain where clamped, as in Tassa et al.'s box-DDP);
the forward pass tries several step sizes for every instance in parallel and keeps the
best one that lowers that instance's cost (else keeps its plan). A Levenberg term μ on
Q_uu grows when no step helps and shrinks otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vcnode.systems.pendulum import DT, MAX_SPEED, MAX_TORQUE, angle_normalize


@dataclass(frozen=True)
class ILQRConfig:
    """Settings of the true-dynamics iLQR reference."""

    horizon: int = 24
    #: iLQR iterations at the first step of an episode and at every later step
    first_iterations: int = 30
    iterations: int = 5
    #: step sizes tried in parallel in the forward pass
    alphas: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1, 0.03)
    mu_init: float = 1e-3
    mu_max: float = 1e6


def _rollout(x0: np.ndarray, U: np.ndarray, params: np.ndarray):
    """States (E, H+1, 2) and per-step cost (E,) for controls U (E, H)."""
    E, H = U.shape
    g, m, l = params[:, 0], params[:, 1], params[:, 2]
    a, b = 3 * g / (2 * l), 3 / (m * l**2)
    X = np.empty((E, H + 1, 2))
    X[:, 0] = x0
    cost = np.zeros(E)
    for k in range(H):
        th, thd = X[:, k, 0], X[:, k, 1]
        u = U[:, k]
        cost += angle_normalize(th) ** 2 + 0.1 * thd**2 + 0.001 * u**2
        nthd = np.clip(thd + (a * np.sin(th) + b * u) * DT, -MAX_SPEED, MAX_SPEED)
        X[:, k + 1, 0] = th + nthd * DT
        X[:, k + 1, 1] = nthd
    th, thd = X[:, H, 0], X[:, H, 1]
    cost += angle_normalize(th) ** 2 + 0.1 * thd**2
    return X, cost


class ILQRController:
    """Batched receding-horizon iLQR on the true dynamics of ``params (E, 3)`` (g, m, l)."""

    name = "ilqr"
    needs_history = False

    def __init__(self, params: np.ndarray, config: ILQRConfig | None = None) -> None:
        self.config = config or ILQRConfig()
        self.params = np.asarray(params, dtype=np.float64).reshape(-1, 3)
        self.reset()

    def reset(self, n: int | None = None) -> None:
        """Forget the plans (start of an episode; ``n`` is ignored: one per instance of ``params``)."""
        self.U: np.ndarray | None = None
        self.mu = np.full(len(self.params), self.config.mu_init)

    def plan(self, state: np.ndarray, iterations: int) -> np.ndarray:
        """Run ``iterations`` iLQR iterations from true states ``(E, 2)``; returns the plan (E, H)."""
        cfg = self.config
        E, H = len(state), cfg.horizon
        P = self.params
        g, m, l = P[:, 0], P[:, 1], P[:, 2]
        a, b = 3 * g / (2 * l), 3 / (m * l**2)
        U = np.zeros((E, H)) if self.U is None else np.concatenate([self.U[:, 1:], self.U[:, -1:]], axis=1)
        X, J = _rollout(state, U, P)
        alphas = np.asarray(cfg.alphas)
        for _ in range(iterations):
            th, thd = X[:, :-1, 0], X[:, :-1, 1]
            pre = thd + (a[:, None] * np.sin(th) + b[:, None] * U) * DT
            free = (np.abs(pre) < MAX_SPEED).astype(np.float64)  # d clip / d pre
            # Jacobians of x' = (th + dt·v', v'), v' = clip(pre)
            dv_dth = free * a[:, None] * np.cos(th) * DT
            dv_dthd = free
            dv_du = free * b[:, None] * DT
            fx = np.empty((E, H, 2, 2))
            fx[..., 1, 0] = dv_dth
            fx[..., 1, 1] = dv_dthd
            fx[..., 0, 0] = 1 + DT * dv_dth
            fx[..., 0, 1] = DT * dv_dthd
            fu = np.stack([DT * dv_du, dv_du], axis=-1)  # (E, H, 2)
            lx = np.stack([2 * angle_normalize(th), 0.2 * thd], axis=-1)
            lu = 0.002 * U
            Vx = np.stack([2 * angle_normalize(X[:, H, 0]), 0.2 * X[:, H, 1]], axis=-1)
            Vxx = np.broadcast_to(np.diag([2.0, 0.2]), (E, 2, 2)).copy()
            lxx = np.diag([2.0, 0.2])
            kff = np.empty((E, H))
            Kfb = np.empty((E, H, 2))
            for k in range(H - 1, -1, -1):
                A_, B_ = fx[:, k], fu[:, k]
                Qx = lx[:, k] + np.einsum("eji,ej->ei", A_, Vx)
                Qu = lu[:, k] + np.einsum("ej,ej->e", B_, Vx)
                VA = Vxx @ A_
                Qxx = lxx + np.einsum("eji,ejk->eik", A_, VA)
                VB = np.einsum("eij,ej->ei", Vxx, B_)
                Quu = 0.002 + np.einsum("ej,ej->e", B_, VB)
                Qux = np.einsum("ej,ejk->ek", B_, VA)
                Quu_r = Quu + self.mu
                k_un = -Qu / Quu_r
                k_cl = np.clip(k_un, -MAX_TORQUE - U[:, k], MAX_TORQUE - U[:, k])
                clamped = k_cl != k_un
                K = np.where(clamped[:, None], 0.0, -Qux / Quu_r[:, None])
                kff[:, k], Kfb[:, k] = k_cl, K
                Vx = Qx + K * (Quu * k_cl)[:, None] + K * Qu[:, None] + Qux * k_cl[:, None]
                Vxx = Qxx + Quu[:, None, None] * K[:, :, None] * K[:, None, :]
                Vxx = Vxx + K[:, :, None] * Qux[:, None, :] + Qux[:, :, None] * K[:, None, :]
                Vxx = 0.5 * (Vxx + Vxx.transpose(0, 2, 1))
            # forward pass for every step size at once: (n_alpha·E)
            nA = len(alphas)
            xs = np.repeat(state[None], nA, axis=0).reshape(nA * E, 2)
            Un = np.empty((nA, E, H))
            Pr = np.tile(P, (nA, 1))
            ar, br = np.tile(a, nA), np.tile(b, nA)
            Xn = np.empty((nA * E, H + 1, 2))
            Xn[:, 0] = xs
            cost = np.zeros(nA * E)
            Xref = np.tile(X, (nA, 1, 1))
            Uref = np.tile(U, (nA, 1))
            kr = (alphas[:, None, None] * kff[None]).reshape(nA * E, H)
            Kr = np.tile(Kfb, (nA, 1, 1))
            Uflat = Un.reshape(nA * E, H)
            for k in range(H):
                dx = Xn[:, k] - Xref[:, k]
                u = np.clip(Uref[:, k] + kr[:, k] + np.einsum("ej,ej->e", Kr[:, k], dx), -MAX_TORQUE, MAX_TORQUE)
                Uflat[:, k] = u
                th, thd = Xn[:, k, 0], Xn[:, k, 1]
                cost += angle_normalize(th) ** 2 + 0.1 * thd**2 + 0.001 * u**2
                nthd = np.clip(thd + (ar * np.sin(th) + br * u) * DT, -MAX_SPEED, MAX_SPEED)
                Xn[:, k + 1, 0] = th + nthd * DT
                Xn[:, k + 1, 1] = nthd
            cost += angle_normalize(Xn[:, H, 0]) ** 2 + 0.1 * Xn[:, H, 1] ** 2
            cost = cost.reshape(nA, E)
            best = np.argmin(cost, axis=0)
            improved = cost[best, np.arange(E)] < J
            Xn = Xn.reshape(nA, E, H + 1, 2)
            U = np.where(improved[:, None], Un[best, np.arange(E)], U)
            X = np.where(improved[:, None, None], Xn[best, np.arange(E)], X)
            J = np.where(improved, cost[best, np.arange(E)], J)
            self.mu = np.clip(np.where(improved, self.mu * 0.3, self.mu * 10.0), 1e-6, cfg.mu_max)
            del Pr
        self.U = U
        self.cost = J
        return U

    def act_state(self, state: np.ndarray) -> tuple[np.ndarray, dict]:
        """First planned torque (E, 1) for true states ``(E, 2)``."""
        its = self.config.first_iterations if self.U is None else self.config.iterations
        U = self.plan(np.asarray(state, dtype=np.float64), its)
        return U[:, :1].copy(), {"plan_cost": self.cost.copy()}

    def act_batch(self, obs_history, u_history, obs: np.ndarray) -> tuple[np.ndarray, dict]:
        """Controller interface on observations ``(E, 3)`` (cos θ, sin θ, θ̇)."""
        state = np.stack([np.arctan2(obs[:, 1], obs[:, 0]), obs[:, 2]], axis=1)
        return self.act_state(state)


__all__ = ["ILQRConfig", "ILQRController"]
