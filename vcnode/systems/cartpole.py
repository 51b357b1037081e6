"""Cart-pole with a continuous force, batched, on Gymnasium's ``CartPole`` equations.

The update is ``gymnasium.envs.classic_control.CartPoleEnv.step`` (Barto, Sutton and
Anderson's equations, explicit Euler with ``tau = 0.02`` s), vectorised over instances, with
two changes: the force is the continuous action (clipped to [-10, 10] N) instead of
``±force_mag``, and nothing terminates (the angle is unbounded, so the pole can swing up).

With F the force, M the cart mass, m the pole mass, l the pole's *half*-length (as in
Gymnasium) and g gravity:

    temp = (F + m l θ̇² sin θ) / (M + m)
    θ̈    = (g sin θ − cos θ · temp) / (l (4/3 − m cos² θ / (M + m)))
    ẍ    = temp − m l θ̈ cos θ / (M + m)
    x' = x + τ ẋ,  ẋ' = ẋ + τ ẍ,  θ' = θ + τ θ̇,  θ̇' = θ̇ + τ θ̈     (τ = 0.02 s)

State, observation and action (θ = 0 is the pole upright, x grows to the right, a positive
force pushes the cart to the right, a positive θ leans the pole to the right):

=====  ==========  ========  ==========  ===========================================
index  state       obs       action      unit
=====  ==========  ========  ==========  ===========================================
0      x           x         F           m / m / N, F clipped to [-10, 10]
1      ẋ           ẋ         –           m/s / m/s
2      θ           cos θ     –           rad / 1
3      θ̇           sin θ     –           rad/s / 1
4      –           θ̇         –           rad/s
=====  ==========  ========  ==========  ===========================================

Parameters (columns of ``params``, all must be positive and finite): ``g`` gravity in m/s²
(nominal 9.8), ``m_cart`` in kg (1.0), ``m_pole`` in kg (0.1), ``l`` the pole's half-length
in m (0.5).

Start states (``mode`` of :meth:`CartPole.initial_state`): ``"swingup"`` (also
``"default"``) the pole hanging down, θ = π + U(-0.05, 0.05), and x, ẋ, θ̇ ~ U(-0.05, 0.05);
``"gym"`` all four ~ U(-0.05, 0.05) as ``CartPole-v1.reset`` (upright); ``"random"`` (for
data) θ ~ U(-π, π), θ̇ ~ U(-2, 2) rad/s, x ~ U(-1, 1) m, ẋ ~ U(-1, 1) m/s.

Data feedback ``"track"`` (:meth:`CartPole.excitation_feedback`): the applied force is the
excitation minus a PD pull to the track centre, ``F = clip(a − k_p x − k_d ẋ)``, with gains
drawn per episode, k_p, k_d ~ U(1, 5) (N/m, N·s/m). Without it a ±10 N excitation drives two
thirds of the episodes off the ±2.4 m track (to |x| ≈ 15 m at the 99th percentile over 300
steps), where no controller ever goes; with it |x| stays within about 2 m. The gains use no
instance parameter.
Data feedback ``"balance"``: near upright (cos θ ≥ cos 0.5) the family's *nominal* LQR at
upright with its gain scaled per episode by U(0.7, 1.3), elsewhere the track pull; the
excitation is scaled per episode by U(0.05, 0.6) and added: ``F = clip(s·a − K s)``. From
``CartPole-v1``'s starts it keeps most poles up for the whole episode with forces that are
not a function of the state, the windows that identify a balancing pole: fed back alone, an
LQR makes ``u = −K x`` and a model can explain the window by a stable closed loop with no
input (what a model trained without them identified at upright). Gains use no instance
parameter.
"""

from __future__ import annotations

import numpy as np

from vcnode.systems.base import System

TAU = 0.02
MAX_FORCE = 10.0
START_NOISE = 0.05
#: per-episode range of the track feedback's gains k_p (N/m) and k_d (N·s/m)
TRACK_GAINS = (1.0, 5.0)
#: the balance feedback: per-episode scale of the excitation and of the nominal LQR gain, and
#: where the LQR acts (cos θ at least this)
BALANCE_NOISE = (0.05, 0.6)
BALANCE_GAIN = (0.7, 1.3)
BALANCE_COS = float(np.cos(0.5))
#: the balance feedback's LQR weights, Q = diag on (x, ẋ, θ, θ̇) and R (those of the
#: evaluation's excitation, :class:`vcnode.mpc.cartpole.energy_lqr.CartPoleEnergyLQRConfig`)
BALANCE_Q = (0.1, 0.1, 1.0, 0.01)
BALANCE_R = 0.01


def check_cartpole_params(params: np.ndarray) -> np.ndarray:
    """Validate parameters (..., 4) as (g, m_cart, m_pole, l); return float64 or raise ValueError."""
    params = np.asarray(params, dtype=np.float64)
    if params.shape[-1:] != (4,):
        raise ValueError(f"cartpole parameters must have a last axis of 4 (g, m_cart, m_pole, l), got {params.shape}")
    bad = ~(np.isfinite(params) & (params > 0))
    if np.any(bad):
        column = int(np.nonzero(bad)[-1][0])
        value = params[..., column][bad[..., column]].flat[0]
        raise ValueError(f"cartpole parameter {CartPole.param_names[column]} = {value!r} must be positive and finite")
    return params


def nominal_upright_gain() -> np.ndarray:
    """The discrete LQR gain ``K (4,)`` (``F = −K s`` on (x, ẋ, θ, θ̇)) of the nominal cart-pole
    at upright, Q = diag(:data:`BALANCE_Q`), R = :data:`BALANCE_R`, on the update's Jacobians
    at rest by central differences (the update is smooth there)."""
    from scipy.linalg import solve_discrete_are

    system, p, eps = CartPole(), CartPole.nominal[None], 1e-6
    A, B = np.empty((4, 4)), np.empty((4, 1))
    for j in range(4):
        d = np.zeros((1, 4))
        d[0, j] = eps
        A[:, j] = (system.step(d, np.zeros((1, 1)), p) - system.step(-d, np.zeros((1, 1)), p))[0] / (2 * eps)
    B[:, 0] = (system.step(np.zeros((1, 4)), np.full((1, 1), eps), p)
               - system.step(np.zeros((1, 4)), np.full((1, 1), -eps), p))[0] / (2 * eps)
    Q, R = np.diag(BALANCE_Q), np.array([[BALANCE_R]])
    P = solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)[0]


class CartPole(System):
    """Batched continuous-force cart-pole with per-instance g, m_cart, m_pole, l."""

    name = "cartpole"
    dt = TAU
    param_names = ("g", "m_cart", "m_pole", "l")
    nominal = np.array([9.8, 1.0, 0.1, 0.5])
    state_dim = 4
    obs_dim = 5
    action_dim = 1
    action_low = np.array([-MAX_FORCE])
    action_high = np.array([MAX_FORCE])

    def initial_state(self, rng: np.random.Generator, n: int, mode: str = "swingup") -> np.ndarray:
        state = rng.uniform(-START_NOISE, START_NOISE, size=(n, 4))
        if mode in ("swingup", "default"):
            state[:, 2] += np.pi
            return state
        if mode == "gym":
            return state
        if mode == "random":
            low, high = np.array([-1.0, -1.0, -np.pi, -2.0]), np.array([1.0, 1.0, np.pi, 2.0])
            return rng.uniform(low, high, size=(n, 4))
        raise ValueError(f"unknown start mode {mode!r}; expected 'swingup', 'gym' or 'random'")

    feedbacks = ("track", "balance")

    def excitation_feedback(self, name: str, rng: np.random.Generator, n: int):
        """``"track"``: ``F = clip(a − k_p x − k_d ẋ, ±10)`` with k_p, k_d ~ U(1, 5) per episode;
        ``"balance"``: the nominal LQR near upright (see the module docstring); else as
        :meth:`System.excitation_feedback`."""
        if name not in self.feedbacks:
            return super().excitation_feedback(name, rng, n)
        kp, kd = rng.uniform(*TRACK_GAINS, size=(2, n, 1))

        def track(state: np.ndarray, excitation: np.ndarray) -> np.ndarray:
            return np.clip(excitation - kp * state[:, :1] - kd * state[:, 1:2], -MAX_FORCE, MAX_FORCE)

        if name == "track":
            return track
        scale = rng.uniform(*BALANCE_NOISE, size=(n, 1))
        gain = rng.uniform(*BALANCE_GAIN, size=(n, 1)) * nominal_upright_gain()  # (n, 4)

        def balance(state: np.ndarray, excitation: np.ndarray) -> np.ndarray:
            s = np.asarray(state, dtype=np.float64)
            up = (np.cos(s[:, 2]) >= BALANCE_COS)[:, None]
            wrapped = np.concatenate([s[:, :2], (s[:, 2:3] + np.pi) % (2 * np.pi) - np.pi, s[:, 3:]], axis=1)
            lqr = np.clip(scale * excitation - (gain * wrapped).sum(axis=1, keepdims=True), -MAX_FORCE, MAX_FORCE)
            return np.where(up, lqr, track(s, scale * excitation))

        return balance

    def step(self, state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Advance E instances by 0.02 s: state (E, 4), action (E, 1) in N, params (E, 4)."""
        params = check_cartpole_params(params)
        x, x_dot, theta, theta_dot = np.asarray(state, dtype=np.float64).T
        g, m_cart, m_pole, half_length = params.T
        force = np.clip(np.asarray(action, dtype=np.float64)[:, 0], -MAX_FORCE, MAX_FORCE)

        total_mass = m_cart + m_pole
        pole_mass_length = m_pole * half_length
        cos, sin = np.cos(theta), np.sin(theta)
        temp = (force + pole_mass_length * theta_dot**2 * sin) / total_mass
        theta_acc = (g * sin - cos * temp) / (half_length * (4.0 / 3.0 - m_pole * cos**2 / total_mass))
        x_acc = temp - pole_mass_length * theta_acc * cos / total_mass

        return np.stack(
            [x + TAU * x_dot, x_dot + TAU * x_acc, theta + TAU * theta_dot, theta_dot + TAU * theta_acc], axis=1
        )

    def observe(self, state: np.ndarray) -> np.ndarray:
        return np.stack([state[:, 0], state[:, 1], np.cos(state[:, 2]), np.sin(state[:, 2]), state[:, 3]], axis=1)
