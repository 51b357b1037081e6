"""Identify and predict (:func:`run_identify`), all draws seeded by ``seed`` only, so moving
g, m or l changes the physics and nothing else:

1. **Excite.** Start at ``θ ~ U(-π, π), θ̇ ~ U(-1, 1)`` (Pendulum-v1's reset) and drive the
   simulator for 30 steps with Perlin-noise torques (:func:`vcnode.data.excitation.perlin_actions`).
   The 30 observed ``(x_t, u_t)`` pairs are the inference window; ``x_30`` is the current state.
2. **Identify.** The model reads the last ``window_length`` N of the window's pairs (1..30,
   all 30 by default; the simulated window itself does not change) and returns the posterior of
   the dynamics embedding d and, for its mean, the discrete latent system ``z' = A_d z + B_d u + o_d``;
   its width is the mean posterior std of d (:mod:`vcnode.models.posterior_width`).
3. **Predict.** A fresh Perlin control sequence ``u_30..u_59`` is applied from ``x_30``: the
   model predicts the 30 next states for the mean d and for ``samples`` posterior draws of d
   (the band); the simulator plays the same controls for the truth.
4. **Eigenvalues.** Of ``A_d`` for the mean d, and of each posterior draw (the same draws as
   the predicted samples: one seeded generator).
5. **Frequency.** See :func:`vcnode.models.spectrum.dominant_frequency`; beside it the true small-angle frequency
   of the rod about its hanging equilibrium, ``ω₀ = sqrt(3 g / (2 l))`` (from
   ``θ̈ = 3g/(2l) sin θ`` linearised at ``θ = π``).

"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from app.scenario.common import (
    HORIZON,
    WINDOW,
    PendulumSim,
    continue_angle,
    in_training_range,
    observe,
    simulate,
)
from app.scenario.model_read import check_identify_request, identify_timings, read_window
from vcnode.data.excitation import perlin_actions
from vcnode.models.posterior_width import FULL_WINDOW, eigenvalue_spread, posterior_width
from vcnode.models.predictor import Predictor
from vcnode.models.spectrum import dominant_frequency
from vcnode.systems.pendulum import MAX_TORQUE, Pendulum, angle_normalize, theta_from_obs, true_frequency


@dataclass
class IdentifyResult:
    """One identify-and-predict run (:func:`run_identify`). K = ``samples``, nz = latent size.

    Arrays are float64 (complex128 for eigenvalues); time step ``dt`` seconds.
    """

    g: float
    """gravity, m/s²"""
    m: float
    """mass, kg"""
    l: float  # noqa: E741
    """length, m"""
    seed: int
    solver: str
    samples: int
    dt: float
    start_state: np.ndarray
    """(2,) (θ, θ̇) where the excitation starts"""
    window_obs: np.ndarray
    """(30, 3) observed (cos θ, sin θ, θ̇) of the inference window"""
    window_state: np.ndarray
    """(30, 2) (θ, θ̇) of the window (θ unwrapped, continuous)"""
    window_u: np.ndarray
    """(30, 1) Perlin torques applied in the window, N·m"""
    x0: np.ndarray
    """(3,) the current observation after the window, where the prediction starts"""
    state0: np.ndarray
    """(2,) its (θ, θ̇)"""
    u_future: np.ndarray
    """(30, 1) the fresh Perlin torques applied from x0, N·m"""
    pred_mean: np.ndarray
    """(30, 3) predicted observations for the posterior-mean embedding"""
    pred_samples: np.ndarray
    """(K, 30, 3) predicted observations for K posterior draws of the embedding"""
    truth_obs: np.ndarray
    """(30, 3) simulated observations under u_future"""
    truth_state: np.ndarray
    """(30, 2) simulated (θ, θ̇) under u_future (θ continuous with the window)"""
    eigenvalues: np.ndarray
    """(nz,) complex: eigenvalues of A_d for the mean embedding, |λ| descending"""
    eigenvalue_samples: np.ndarray
    """(K, nz) complex: eigenvalues of A_d for each posterior draw"""
    mode_amplitude: np.ndarray
    """(nz,) how much each eigen-mode moves the rod in the window (see dominant_frequency)"""
    identified_frequency: float | None
    """|angle(λ*)|/dt (rad/s) of the dominant oscillatory mode, None if every λ is real"""
    dominant_eigenvalue: complex | None
    """λ* (the member of the pair with Im λ ≥ 0), None if every λ is real"""
    true_frequency: float
    """sqrt(3 g / (2 l)), rad/s"""
    rmse_theta: float
    """RMS wrapped angle error of the mean prediction over the 30 steps, rad"""
    in_distribution: dict[str, bool]
    """per parameter: inside the training range [0.4, 1.6] × nominal"""
    timings: dict[str, float] = field(default_factory=dict)
    """wall-clock ms per stage: simulate, identify, predict, eigenvalues, total"""
    window_length: int = WINDOW
    """N: the model identified from the last N of the window's 30 pairs (1..30)"""
    d_std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(E,) posterior std of the embedding d (the model's units)"""
    posterior_width: float = float("nan")
    """mean of ``d_std`` (:func:`vcnode.models.posterior_width.posterior_width`)"""
    eigenvalue_spread: float = float("nan")
    """RMS distance of the posterior draws' eigenvalues from the mean's
    (:func:`vcnode.models.posterior_width.eigenvalue_spread`; NaN for K = 0)"""

    @property
    def pred_theta(self) -> np.ndarray:
        """(30,) predicted θ (mean embedding), continuous with the window's last θ, rad."""
        return continue_angle(theta_from_obs(self.pred_mean), self.state0[0])

    @property
    def pred_theta_samples(self) -> np.ndarray:
        """(K, 30) predicted θ per posterior draw, continuous with the window, rad."""
        return np.stack([continue_angle(theta_from_obs(s), self.state0[0]) for s in self.pred_samples]) \
            if len(self.pred_samples) else np.zeros((0, HORIZON))

    @property
    def identified_hz(self) -> float | None:
        """identified_frequency in Hz"""
        return None if self.identified_frequency is None else self.identified_frequency / (2 * np.pi)


def _seeded_streams(seed: int) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """Independent generators for the start state, the window torques and the future torques."""
    start, window, future = np.random.SeedSequence(int(seed)).spawn(3)
    return np.random.default_rng(start), np.random.default_rng(window), np.random.default_rng(future)


def excitation(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The seeded experiment: start state (2,), window torques (30, 1), future torques (30, 1).

    Depends on ``seed`` only (not on g, m, l).
    """
    rng_start, rng_window, rng_future = _seeded_streams(seed)
    start = Pendulum().initial_state(rng_start, 1, "gym")[0]
    low, high = np.array([-MAX_TORQUE]), np.array([MAX_TORQUE])
    u_window = perlin_actions(rng_window, 1, WINDOW, low, high)[0]
    u_future = perlin_actions(rng_future, 1, HORIZON, low, high)[0]
    return start, u_window, u_future

def run_identify(
    predictor: Predictor,
    sim: PendulumSim,
    g: float,
    m: float,
    l: float,  # noqa: E741
    seed: int = 0,
    solver: str = "exact",
    samples: int = 16,
    window_length: int = WINDOW,
) -> IdentifyResult:
    """Excite, identify, predict and compare (see the module docstring).

    ``predictor``: the loaded model; ``sim``: a single-instance pendulum simulator (its
    parameters and state are overwritten); g (m/s²), m (kg), l (m); ``seed`` fixes the
    start state and both Perlin control sequences; ``solver`` one of :data:`~app.scenario.common.SOLVERS`;
    ``samples`` K ≥ 0 posterior draws for the band and the eigenvalue cloud; ``window_length``
    N: identify from the last N (1..30) of the window's pairs.
    Raises ``ValueError`` for an unknown solver, K < 0, N outside 1..30 or parameters the
    simulator rejects.
    """
    check_identify_request(solver, samples)
    if isinstance(window_length, bool) or not isinstance(window_length, (int, np.integer)) \
            or not 1 <= window_length <= FULL_WINDOW:
        raise ValueError(f"window_length must be a whole number of steps in 1..{FULL_WINDOW}, got {window_length!r}")
    N = int(window_length)
    t_start = time.perf_counter()
    dt = float(predictor.dt)

    start, u_window, u_future = excitation(seed)
    sim.set_params(float(g), float(m), float(l))
    states = simulate(sim, start, np.concatenate([u_window, u_future]))  # (60, 2): after each u
    all_states = np.concatenate([start[None], states])  # (61, 2): x_0 .. x_60
    window_state, state0, truth_state = all_states[:WINDOW], all_states[WINDOW], all_states[WINDOW + 1:]
    window_obs, x0, truth_obs = observe(window_state), observe(state0), observe(truth_state)
    t_sim = time.perf_counter()

    read = read_window(predictor, window_obs[-N:], u_window[-N:], x0, u_future, solver, samples, seed)
    ident = read.ident
    omega, lam_star, amplitude = dominant_frequency(predictor, ident.A_d[0], window_obs[-N:], dt)
    t_eig = time.perf_counter()

    pred_mean = read.pred_mean
    err = angle_normalize(theta_from_obs(pred_mean) - truth_state[:, 0])
    return IdentifyResult(
        g=float(g), m=float(m), l=float(l), seed=int(seed), solver=solver, samples=int(samples), dt=dt,
        start_state=start, window_obs=window_obs, window_state=window_state, window_u=u_window,
        x0=x0, state0=state0, u_future=u_future,
        pred_mean=pred_mean, pred_samples=read.pred_samples,
        truth_obs=truth_obs, truth_state=truth_state,
        eigenvalues=ident.eigenvalues[0].astype(np.complex128), eigenvalue_samples=read.eigenvalue_samples,
        mode_amplitude=amplitude, identified_frequency=omega, dominant_eigenvalue=lam_star,
        true_frequency=true_frequency(g, l), rmse_theta=float(np.sqrt(np.mean(err**2))),
        in_distribution=in_training_range(g, m, l),
        timings=identify_timings(t_start, t_sim, read, t_eig), window_length=N,
        d_std=np.asarray(ident.d_std[0], dtype=np.float64), posterior_width=float(posterior_width(ident.d_std[0])),
        eigenvalue_spread=eigenvalue_spread(read.eigenvalue_samples, ident.eigenvalues[0]),
    )
