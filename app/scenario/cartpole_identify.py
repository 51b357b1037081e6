"""Identify and predict a cart-pole (:func:`run_cartpole_identify`), all draws seeded by ``seed``
only, so moving a parameter changes the physics and nothing else:

1. **Excite.** Start at ``CartPole``'s ``random`` start state (θ ~ U(-π, π), θ̇ ~ U(-2, 2),
   x, ẋ ~ U(-1, 1)) and drive the simulator for 30 steps (0.6 s) with Perlin-noise forces
   within ±10 N through the family's ``track`` feedback (``F = clip(a − k_p x − k_d ẋ)``,
   gains drawn from the seed; :meth:`vcnode.systems.cartpole.CartPole.excitation_feedback`),
   as the training data were made. The 30 observed ``(x_t, F_t)`` pairs are the window;
   ``x_30`` is the current state.
2. **Identify.** The model reads the window: the posterior of the dynamics embedding d and,
   for its mean, the discrete latent system ``z' = A_d z + B_d F + o_d``.
3. **Predict.** Fresh Perlin forces (the same feedback) drive the simulator 30 more steps from
   ``x_30``; the forces it applied are the future controls, and the model predicts the 30 next
   states for the mean d and for ``samples`` posterior draws (the band).
4. **Eigenvalues.** Of ``A_d`` for the mean d and of each posterior draw (the same draws as
   the predicted samples), beside the true pole's pairs: ``exp(±i ω₀ dt)`` about hanging down
   and ``exp(±ω₀ dt)`` about upright (:func:`~app.scenario.cartpole_common.pole_frequency`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from app.scenario.cartpole_common import (
    CARTPOLE_DT,
    FORCE_LIMIT,
    CartPoleSim,
    cartpole_in_training_range,
    cartpole_theta,
    observe_cartpole,
    pole_frequency,
    wrap,
)
from app.scenario.common import HORIZON, WINDOW, continue_angle
from app.scenario.model_read import check_identify_request, identify_timings, read_window
from vcnode.data.excitation import perlin_actions
from vcnode.models.predictor import Predictor
from vcnode.systems.cartpole import CartPole


@dataclass
class CartPoleIdentifyResult:
    """One identify-and-predict run of the cart-pole (:func:`run_cartpole_identify`).
    K = ``samples``, nz = latent size; arrays float64 (eigenvalues complex128); ``dt`` s."""

    params: dict[str, float]
    """g (m/s²), m_cart (kg), m_pole (kg), l (m, half-length)"""
    seed: int
    solver: str
    samples: int
    dt: float
    start_state: np.ndarray
    """(4,) (x, ẋ, θ, θ̇) where the excitation starts"""
    window_obs: np.ndarray
    """(30, 5) observed (x, ẋ, cos θ, sin θ, θ̇)"""
    window_state: np.ndarray
    """(30, 4) (x, ẋ, θ, θ̇) of the window (θ continuous)"""
    window_u: np.ndarray
    """(30, 1) forces applied in the window, N"""
    x0: np.ndarray
    """(5,) the current observation, where the prediction starts"""
    state0: np.ndarray
    """(4,) its state"""
    u_future: np.ndarray
    """(30, 1) the forces applied from x0 on, N"""
    pred_mean: np.ndarray
    """(30, 5) predicted observations for the posterior-mean embedding"""
    pred_samples: np.ndarray
    """(K, 30, 5) predicted observations for K posterior draws"""
    truth_obs: np.ndarray
    """(30, 5) simulated observations"""
    truth_state: np.ndarray
    """(30, 4) simulated states (θ continuous with the window)"""
    eigenvalues: np.ndarray
    """(nz,) complex: eigenvalues of A_d for the mean embedding, |λ| descending"""
    eigenvalue_samples: np.ndarray
    """(K, nz) complex: eigenvalues of A_d per posterior draw"""
    pole_frequency: float
    """ω₀ of the true pole, rad/s (see :func:`~app.scenario.cartpole_common.pole_frequency`)"""
    rmse_x: float
    """RMS error of the mean prediction's cart position over the 30 steps, m"""
    rmse_theta: float
    """RMS wrapped angle error of the mean prediction, rad"""
    in_distribution: dict[str, bool]
    """per parameter: inside the training range [0.4, 1.6] × nominal"""
    timings: dict[str, float] = field(default_factory=dict)
    """wall-clock ms: simulate, identify, predict, eigenvalues, total"""

    @property
    def pred_theta(self) -> np.ndarray:
        """(30,) predicted θ (mean), continuous with x0's θ, rad."""
        return continue_angle(cartpole_theta(self.pred_mean), self.state0[2])

    @property
    def pred_theta_samples(self) -> np.ndarray:
        """(K, 30) predicted θ per posterior draw, continuous with x0's θ, rad."""
        return np.stack([continue_angle(cartpole_theta(s), self.state0[2]) for s in self.pred_samples]) \
            if len(self.pred_samples) else np.zeros((0, HORIZON))


def cartpole_excitation(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, object]:
    """The seeded experiment: start state (4,), the window's and the future's Perlin forces
    (30, 1) each, N, and the track feedback ``f(state (1, 4), a (1, 1)) -> F (1, 1)``.
    Depends on ``seed`` only (not on the parameters)."""
    start_ss, window_ss, future_ss, gains_ss = np.random.SeedSequence(int(seed)).spawn(4)
    system = CartPole()
    start = system.initial_state(np.random.default_rng(start_ss), 1, "random")[0]
    low, high = np.array([-FORCE_LIMIT]), np.array([FORCE_LIMIT])
    a_window = perlin_actions(np.random.default_rng(window_ss), 1, WINDOW, low, high)[0]
    a_future = perlin_actions(np.random.default_rng(future_ss), 1, HORIZON, low, high)[0]
    feedback = system.excitation_feedback("track", np.random.default_rng(gains_ss), 1)
    return start, a_window, a_future, feedback


def run_cartpole_identify(
    predictor: Predictor,
    sim: CartPoleSim,
    params: dict[str, float],
    seed: int = 0,
    solver: str = "exact",
    samples: int = 16,
) -> CartPoleIdentifyResult:
    """Excite, identify, predict and compare (see the module docstring).

    ``predictor``: a cart-pole model (5 observations, 1 force); ``sim``: a single-instance
    cart-pole simulator (its parameters and state are overwritten); ``params``: g, m_cart,
    m_pole, l; ``seed`` fixes the start, the forces and the feedback gains; ``solver`` one of
    :data:`~app.scenario.common.SOLVERS`; ``samples`` K ≥ 0 posterior draws. Raises
    ``ValueError`` for an unknown solver, K < 0 or parameters the simulator rejects."""
    check_identify_request(solver, samples)
    values = {name: float(params[name]) for name in ("g", "m_cart", "m_pole", "l")}
    t_start = time.perf_counter()
    dt = float(predictor.dt)

    start, a_window, a_future, feedback = cartpole_excitation(seed)
    sim.set_params(**values)
    state = np.asarray(sim.reset(np.asarray(start, dtype=np.float64)), dtype=np.float64)
    states, forces = [state], []
    for a in np.concatenate([a_window, a_future]):
        force = float(feedback(state[None], a[None])[0, 0])
        state = np.asarray(sim.step(force), dtype=np.float64)
        states.append(state)
        forces.append(force)
    all_states = np.array(states)  # (61, 4): x_0 .. x_60
    all_states[:, 2] = np.unwrap(all_states[:, 2])
    u = np.asarray(forces, dtype=np.float64).reshape(-1, 1)
    window_state, state0, truth_state = all_states[:WINDOW], all_states[WINDOW], all_states[WINDOW + 1:]
    u_window, u_future = u[:WINDOW], u[WINDOW:]
    window_obs, x0, truth_obs = observe_cartpole(window_state), observe_cartpole(state0), observe_cartpole(truth_state)
    t_sim = time.perf_counter()

    read = read_window(predictor, window_obs, u_window, x0, u_future, solver, samples, seed)
    ident = read.ident
    t_eig = time.perf_counter()

    pred_mean = read.pred_mean
    err_theta = wrap(cartpole_theta(pred_mean) - truth_state[:, 2])
    err_x = pred_mean[:, 0] - truth_state[:, 0]
    return CartPoleIdentifyResult(
        params=values, seed=int(seed), solver=solver, samples=int(samples), dt=dt if dt > 0 else CARTPOLE_DT,
        start_state=np.asarray(start, dtype=np.float64), window_obs=window_obs, window_state=window_state,
        window_u=u_window, x0=x0, state0=state0, u_future=u_future, pred_mean=pred_mean,
        pred_samples=read.pred_samples, truth_obs=truth_obs, truth_state=truth_state,
        eigenvalues=np.asarray(ident.eigenvalues[0], dtype=np.complex128), eigenvalue_samples=read.eigenvalue_samples,
        pole_frequency=pole_frequency(**values), rmse_x=float(np.sqrt(np.mean(err_x**2))),
        rmse_theta=float(np.sqrt(np.mean(err_theta**2))), in_distribution=cartpole_in_training_range(values),
        timings=identify_timings(t_start, t_sim, read, t_eig),
    )
