"""True-dynamics reference MPC for the cart-pole: box-constrained iLQR on the exact Euler update.

Cost over the horizon H (80 steps, 1.6 s), the task's own
(:func:`~vcnode.mpc.cartpole.task.swingup_cost`) plus the same state part at k = H:

    Σ_{k<H} wrap(θ_k)² + 0.1 x_k² + w_ẋ ẋ_k² + 0.01 θ̇_k² + 0.001 F_k²  +  (the state part at k = H)

with ``w_ẋ = cart_speed_weight`` (0 by default: the task has no ẋ term), and a soft wall at
the track's ends, ``track_weight · max(0, |x_k| − track_margin)²`` at every k (100 beyond
2.0 m): without it the planner swings light poles up with pushes that carry the cart off the
±2.4 m track, which the task's cost alone does not forbid. Dynamics are the
true, per-instance equations of :mod:`vcnode.systems.cartpole`
(:func:`~vcnode.mpc.cartpole.dynamics.euler_step` and its exact Jacobians).

Batched over E instances in numpy, as :mod:`vcnode.mpc.reference_ilqr` for the pendulum: each
MPC step runs ``iterations`` iLQR iterations on all instances at once, warm-started from the
previous plan shifted by one step. The first step of an episode gets ``first_iterations`` and
starts from zeros or, where the pole starts above horizontal and it is cheaper, from the
closed-loop rollout of the instance's LQR at upright
(:func:`~vcnode.mpc.cartpole.energy_lqr.cartpole_lqr`, the catch's weights): from near upright
the zero plan lets the pole fall, and Gauss–Newton iLQR started there can settle for a full
turn of the pole; from hanging down the zero start swings up more cheaply.
The backward pass (Gauss–Newton: no second derivatives of the dynamics) handles the ±10 N box
exactly for the scalar force (clamped feedforward, no feedback where clamped, as Tassa et al.'s
box-DDP); the forward pass tries several step sizes for every instance in parallel and keeps
the best one that lowers that instance's cost (else keeps its plan); a Levenberg term μ on
Q_uu grows when no step helps and shrinks otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from vcnode.mpc.cartpole.dynamics import euler_jacobians, euler_step, state_from_obs
from vcnode.mpc.cartpole.energy_lqr import CartPoleEnergyLQRConfig, cartpole_lqr
from vcnode.mpc.task import wrap_angle
from vcnode.systems.cartpole import MAX_FORCE, check_cartpole_params


@dataclass(frozen=True)
class CartPoleILQRConfig:
    """Settings of :class:`CartPoleILQR`."""

    horizon: int = 80
    #: iLQR iterations at the first step of an episode and at every later step (warm-started)
    first_iterations: int = 30
    iterations: int = 3
    #: step sizes tried in parallel in the forward pass
    alphas: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1, 0.03)
    #: weight of ẋ² (the task's cost: 0)
    cart_speed_weight: float = 0.0
    #: the soft wall: weight of (|x| − track_margin)² where |x| > track_margin (m)
    track_weight: float = 100.0
    track_margin: float = 2.0
    #: the first plan may start from the upright LQR's rollout above horizontal (False: always zeros)
    lqr_start: bool = True
    mu_init: float = 1e-3
    mu_max: float = 1e6

    def __post_init__(self) -> None:
        for name in ("horizon", "first_iterations", "iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in ("cart_speed_weight", "track_weight", "track_margin"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be finite and at least 0, got {getattr(self, name)}")


#: the task's weights of (x, θ, θ̇) and F
_W_X, _W_TH, _W_THD, _W_F = 0.1, 1.0, 0.01, 0.001


def _weights(cart_speed_weight: float) -> np.ndarray:
    """(4,) state weights in the state's order (x, ẋ, θ, θ̇)."""
    return np.array([_W_X, cart_speed_weight, _W_TH, _W_THD])


def _state_cost(X: np.ndarray, cfg: CartPoleILQRConfig) -> np.ndarray:
    """The state part of the cost per state, ``(...)``, of states ``(..., 4)`` (θ wrapped)."""
    d = X.copy()
    d[..., 2] = wrap_angle(d[..., 2])
    beyond = np.maximum(np.abs(X[..., 0]) - cfg.track_margin, 0.0)
    return d**2 @ _weights(cfg.cart_speed_weight) + cfg.track_weight * beyond**2


def rollout(x0: np.ndarray, U: np.ndarray, params: np.ndarray, config: CartPoleILQRConfig | None = None):
    """States ``(E, H+1, 4)`` and horizon cost ``(E,)`` for forces ``U (E, H)`` (not clipped)
    from ``x0 (E, 4)`` with params ``(E, 4)``."""
    cfg = config or CartPoleILQRConfig()
    E, H = U.shape
    X = np.empty((E, H + 1, 4))
    X[:, 0] = x0
    for k in range(H):
        X[:, k + 1] = euler_step(X[:, k], U[:, k], params)
    return X, _state_cost(X, cfg).sum(axis=1) + _W_F * (U**2).sum(axis=1)


class CartPoleILQR:
    """Batched receding-horizon iLQR on the true dynamics of ``params (E, 4)`` (g, m_cart,
    m_pole, l); ``horizon`` overrides the config's (see the module docstring)."""

    name = "ilqr"
    needs_history = False

    def __init__(self, params: np.ndarray, horizon: int | None = None, config: CartPoleILQRConfig | None = None) -> None:
        cfg = config or CartPoleILQRConfig()
        if horizon is not None:
            cfg = replace(cfg, horizon=int(horizon))
        self.config = cfg
        self.params = check_cartpole_params(np.asarray(params, dtype=np.float64).reshape(-1, 4))
        #: (E, 1, 4) the upright LQR's gains for the first plan, or None
        self.K = None
        if cfg.lqr_start:
            catch = CartPoleEnergyLQRConfig()
            self.K = cartpole_lqr(self.params, catch.q, catch.r)[0]
        self.reset()

    def reset(self, n: int | None = None) -> None:
        """Forget the plans (start of an episode; ``n`` is ignored: one per instance of ``params``)."""
        self.U: np.ndarray | None = None
        self.mu = np.full(len(self.params), self.config.mu_init)

    def plan(self, state: np.ndarray, iterations: int) -> np.ndarray:
        """Run ``iterations`` iLQR iterations from states ``(E, 4)``; returns the plan (E, H) in N."""
        cfg = self.config
        E, H = len(state), cfg.horizon
        P = self.params
        if self.U is None:
            U = np.zeros((E, H))
            X, J = rollout(state, U, P, cfg)
            if self.K is not None:
                X, U, J = self._cheaper_lqr_start(state, X, U, J)
        else:
            U = np.concatenate([self.U[:, 1:], self.U[:, -1:]], axis=1)
            X, J = rollout(state, U, P, cfg)
        alphas = np.asarray(cfg.alphas)
        rows = np.arange(E)
        for _ in range(iterations):
            kff, Kfb = self._backward(X, U)
            Xn, Un, cost = self._forward(state, X, U, kff, Kfb, alphas)
            best = np.argmin(cost, axis=0)
            improved = cost[best, rows] < J
            U = np.where(improved[:, None], Un[best, rows], U)
            X = np.where(improved[:, None, None], Xn[best, rows], X)
            J = np.where(improved, cost[best, rows], J)
            self.mu = np.clip(np.where(improved, self.mu * 0.3, self.mu * 10.0), 1e-6, cfg.mu_max)
        self.U = U
        self.cost = J
        return U

    def _cheaper_lqr_start(self, state, X, U, J):
        """``(X, U, J)`` replaced by the upright LQR's closed-loop rollout where the pole starts
        above horizontal and that is cheaper."""
        E, H = U.shape
        Xl = np.empty((E, H + 1, 4))
        Xl[:, 0] = state
        Ul = np.empty((E, H))
        for k in range(H):
            s = Xl[:, k].copy()
            s[:, 2] = wrap_angle(s[:, 2])
            Ul[:, k] = np.clip(-np.einsum("ej,ej->e", self.K[:, 0], s), -MAX_FORCE, MAX_FORCE)
            Xl[:, k + 1] = euler_step(Xl[:, k], Ul[:, k], self.params)
        _, Jl = rollout(state, Ul, self.params, self.config)
        better = (Jl < J) & (np.cos(state[:, 2]) > 0)
        return (np.where(better[:, None, None], Xl, X), np.where(better[:, None], Ul, U), np.where(better, Jl, J))

    def _backward(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Box-DDP backward pass along ``X (E, H+1, 4)``, ``U (E, H)``: feedforward ``(E, H)``
        and feedback gains ``(E, H, 4)``. Works on z = (s, F): ``Q_zz = l_zz + f_zᵀ V_xx f_z``."""
        cfg = self.config
        E, H = U.shape
        fx, fu = euler_jacobians(X[:, :-1], U, self.params[:, None, :])
        fz = np.concatenate([fx, fu[..., None]], axis=-1)  # (E, H, 4, 5)
        fzT = np.swapaxes(fz, -1, -2)
        d = X.copy()
        d[..., 2] = wrap_angle(d[..., 2])
        beyond = np.abs(X[..., 0]) - cfg.track_margin
        wall = 2 * cfg.track_weight * (beyond > 0)  # (E, H+1): d²/dx² of the soft wall
        lx = 2 * _weights(cfg.cart_speed_weight) * d  # (E, H+1, 4)
        lx[..., 0] += wall * beyond * np.sign(X[..., 0])
        lzz = np.broadcast_to(np.diag(np.append(2 * _weights(cfg.cart_speed_weight), 2 * _W_F)),
                              (E, H + 1, 5, 5)).copy()
        lzz[..., 0, 0] += wall
        lz = np.concatenate([lx, np.append(2 * _W_F * U, np.zeros((E, 1)), axis=1)[..., None]], axis=-1)
        low, high = -MAX_FORCE - U, MAX_FORCE - U
        Vx, Vxx = lx[:, H], lzz[:, H, :4, :4].copy()
        kff, Kfb = np.empty((E, H)), np.empty((E, H, 4))
        for k in range(H - 1, -1, -1):
            FtV = fzT[:, k] @ Vxx  # (E, 5, 4)
            Qzz = lzz[:, k] + FtV @ fz[:, k]
            Qz = lz[:, k] + np.einsum("eij,ej->ei", fzT[:, k], Vx)
            Qxx, Qux, Quu = Qzz[:, :4, :4], Qzz[:, 4, :4], Qzz[:, 4, 4]
            Qx, Qu = Qz[:, :4], Qz[:, 4]
            Quu_r = Quu + self.mu
            k_un = -Qu / Quu_r
            k_cl = np.minimum(np.maximum(k_un, low[:, k]), high[:, k])
            K = (k_cl == k_un)[:, None] * (-Qux / Quu_r[:, None])
            kff[:, k], Kfb[:, k] = k_cl, K
            Vx = Qx + K * (Quu * k_cl + Qu)[:, None] + Qux * k_cl[:, None]
            Vxx = Qxx + K[:, :, None] * (Quu[:, None] * K + Qux)[:, None, :] + Qux[:, :, None] * K[:, None, :]
        return kff, Kfb

    def _forward(self, state, X, U, kff, Kfb, alphas):
        """The closed-loop rollouts for every step size at once: states ``(nA, E, H+1, 4)``,
        forces ``(nA, E, H)``, costs ``(nA, E)``."""
        nA, (E, H) = len(alphas), U.shape
        P_rep = np.tile(self.params, (nA, 1))
        Xn = np.empty((nA * E, H + 1, 4))
        Xn[:, 0] = np.tile(state, (nA, 1))
        Un = np.empty((nA * E, H))
        Xref, Uref = np.tile(X, (nA, 1, 1)), np.tile(U, (nA, 1))
        Uff = Uref + (alphas[:, None, None] * kff[None]).reshape(nA * E, H)
        Kr = np.tile(Kfb, (nA, 1, 1))
        for k in range(H):
            u = np.minimum(np.maximum(Uff[:, k] + np.einsum("ej,ej->e", Kr[:, k], Xn[:, k] - Xref[:, k]), -MAX_FORCE),
                           MAX_FORCE)
            Un[:, k] = u
            Xn[:, k + 1] = euler_step(Xn[:, k], u, P_rep)
        cost = (_state_cost(Xn, self.config).sum(axis=1) + _W_F * (Un**2).sum(axis=1)).reshape(nA, E)
        return Xn.reshape(nA, E, H + 1, 4), Un.reshape(nA, E, H), cost

    def act_state(self, state: np.ndarray) -> tuple[np.ndarray, dict]:
        """First planned forces ``(E, 1)`` for states ``(E, 4)``; ``info["plan_cost"] (E,)``."""
        its = self.config.first_iterations if self.U is None else self.config.iterations
        U = self.plan(np.asarray(state, dtype=np.float64), its)
        return U[:, :1].copy(), {"plan_cost": self.cost.copy()}

    def act_batch(self, obs_history, u_history, obs: np.ndarray) -> tuple[np.ndarray, dict]:
        """Controller interface on observations ``(E, 5)`` (x, ẋ, cos θ, sin θ, θ̇)."""
        return self.act_state(state_from_obs(obs))


__all__ = ["CartPoleILQR", "CartPoleILQRConfig", "rollout"]
