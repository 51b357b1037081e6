"""The explorer's two scenarios as plain calls: identify-and-predict, and MPC swing-up.

Used by the server (``app/``), ``vcnode-app record`` and notebooks alike; nothing here knows
about FastAPI or viser. Units: angles in rad, angular speed in rad/s, torque in N·m, time
in s; g in m/s², m in kg, l in m. Observations are ``(cos θ, sin θ, θ̇)``.

Identify (:func:`run_identify`), all draws seeded by ``seed`` only, so moving g, m or l
changes the physics and nothing else:

1. **Excite.** Start at ``θ ~ U(-π, π), θ̇ ~ U(-1, 1)`` (Pendulum-v1's reset) and drive the
   simulator for 30 steps with Perlin-noise torques (:func:`vcnode.data.excitation.perlin_actions`).
   The 30 observed ``(x_t, u_t)`` pairs are the inference window; ``x_30`` is the current state.
2. **Identify.** The model reads the window and returns the posterior of the dynamics
   embedding d and, for its mean, the discrete latent system ``z' = A_d z + B_d u + o_d``.
3. **Predict.** A fresh Perlin control sequence ``u_30..u_59`` is applied from ``x_30``: the
   model predicts the 30 next states for the mean d and for ``samples`` posterior draws of d
   (the band); the simulator plays the same controls for the truth.
4. **Eigenvalues.** Of ``A_d`` for the mean d, and of each posterior draw (the same draws as
   the predicted samples: one seeded generator).
5. **Frequency.** See :func:`dominant_frequency`; beside it the true small-angle frequency
   of the rod about its hanging equilibrium, ``ω₀ = sqrt(3 g / (2 l))`` (from
   ``θ̈ = 3g/(2l) sin θ`` linearised at ``θ = π``).

MPC (:func:`run_mpc`): see its docstring. The same task solved with the true dynamics
(:func:`run_reference`, the iLQR reference of ``evaluate control`` on the true g, m, l, after
the same excitation from the same start) is what a perfect identification could achieve:
the two returns side by side are the cost of identifying.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vcnode.data.excitation import perlin_actions
from vcnode.data.randomize import TRUNCATE
from vcnode.models.predictor import Predictor
from vcnode.models.spectrum import dominant_frequency, posterior_eigenvalues
from vcnode.mpc.plan_recorder import PlanRecorder
from vcnode.systems.pendulum import MAX_TORQUE, Pendulum, angle_normalize, theta_from_obs, true_frequency

#: observed (x, u) pairs the model identifies from
WINDOW = 30
#: predicted steps after the current state
HORIZON = 30
#: nominal (g, m, l) of the pendulum family: m/s², kg, m
NOMINAL = {"g": 10.0, "m": 1.0, "l": 1.0}
#: training range of every parameter, as multiples of its nominal value
TRAINING_RANGE = TRUNCATE
#: solvers the model's ``predict`` accepts
SOLVERS = ("exact", "rk4", "euler", "dopri5")


class PendulumSim(Protocol):
    """What the scenarios need of a single-instance simulator
    (:class:`vcnode.systems.mujoco_pendulum.MujocoPendulumSim` fits)."""

    def set_params(self, g: float, m: float, l: float) -> None: ...  # noqa: E741

    def reset(self, state: np.ndarray) -> np.ndarray: ...

    def step(self, torque: float) -> np.ndarray: ...


def in_training_range(g: float, m: float, l: float) -> dict[str, bool]:  # noqa: E741
    """Per parameter: is it inside the training range ``[0.4, 1.6] ×`` nominal?"""
    lo, hi = TRAINING_RANGE
    return {name: bool(lo * NOMINAL[name] - 1e-9 <= value <= hi * NOMINAL[name] + 1e-9)
            for name, value in (("g", g), ("m", m), ("l", l))}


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

    @property
    def pred_theta(self) -> np.ndarray:
        """(30,) predicted θ (mean embedding), continuous with the window's last θ, rad."""
        return _continue_angle(theta_from_obs(self.pred_mean), self.state0[0])

    @property
    def pred_theta_samples(self) -> np.ndarray:
        """(K, 30) predicted θ per posterior draw, continuous with the window, rad."""
        return np.stack([_continue_angle(theta_from_obs(s), self.state0[0]) for s in self.pred_samples]) \
            if len(self.pred_samples) else np.zeros((0, HORIZON))

    @property
    def identified_hz(self) -> float | None:
        """identified_frequency in Hz"""
        return None if self.identified_frequency is None else self.identified_frequency / (2 * np.pi)


def _continue_angle(theta: np.ndarray, theta_prev: float) -> np.ndarray:
    """Unwrap a wrapped angle series (T,) so it starts within π of ``theta_prev``."""
    first = theta_prev + angle_normalize(np.asarray(theta[:1]) - theta_prev)
    return np.unwrap(np.concatenate([first, theta[1:]]))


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


def simulate(sim: PendulumSim, state: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """States after each torque, (T, 2), starting the simulator at ``state`` (2,)."""
    sim.reset(np.asarray(state, dtype=np.float64))
    return np.array([sim.step(float(u)) for u in np.asarray(torques).reshape(-1)], dtype=np.float64)


def observe(states: np.ndarray) -> np.ndarray:
    """(…, 2) (θ, θ̇) -> (…, 3) (cos θ, sin θ, θ̇)."""
    return np.stack([np.cos(states[..., 0]), np.sin(states[..., 0]), states[..., 1]], axis=-1)


def run_identify(
    predictor: Predictor,
    sim: PendulumSim,
    g: float,
    m: float,
    l: float,  # noqa: E741
    seed: int = 0,
    solver: str = "exact",
    samples: int = 16,
) -> IdentifyResult:
    """Excite, identify, predict and compare (see the module docstring).

    ``predictor``: the loaded model; ``sim``: a single-instance pendulum simulator (its
    parameters and state are overwritten); g (m/s²), m (kg), l (m); ``seed`` fixes the
    start state and both Perlin control sequences; ``solver`` one of :data:`SOLVERS`;
    ``samples`` K ≥ 0 posterior draws for the band and the eigenvalue cloud.
    Raises ``ValueError`` for an unknown solver, K < 0 or parameters the simulator rejects.
    """
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    if samples < 0:
        raise ValueError(f"samples must be >= 0, got {samples}")
    t_start = time.perf_counter()
    dt = float(predictor.dt)

    start, u_window, u_future = excitation(seed)
    sim.set_params(float(g), float(m), float(l))
    states = simulate(sim, start, np.concatenate([u_window, u_future]))  # (60, 2): after each u
    all_states = np.concatenate([start[None], states])  # (61, 2): x_0 .. x_60
    window_state, state0, truth_state = all_states[:WINDOW], all_states[WINDOW], all_states[WINDOW + 1:]
    window_obs, x0, truth_obs = observe(window_state), observe(state0), observe(truth_state)
    t_sim = time.perf_counter()

    ident = predictor.identify(window_obs[None], u_window[None])
    t_ident = time.perf_counter()

    mean_pred = predictor.predict(window_obs[None], u_window[None], x0[None], u_future[None], samples=0, solver=solver)
    if samples > 0:
        sample_pred = predictor.predict(
            window_obs[None], u_window[None], x0[None], u_future[None], samples=samples, solver=solver, seed=seed
        )[:, 0]
    else:
        sample_pred = np.zeros((0, HORIZON, window_obs.shape[-1]))
    t_pred = time.perf_counter()

    eig_samples = posterior_eigenvalues(predictor, ident.d_mean[0], ident.d_std[0], samples, seed)
    omega, lam_star, amplitude = dominant_frequency(predictor, ident.A_d[0], window_obs, dt)
    t_eig = time.perf_counter()

    pred_mean = np.asarray(mean_pred[0, 0], dtype=np.float64)
    err = angle_normalize(theta_from_obs(pred_mean) - truth_state[:, 0])
    ms = 1000.0
    return IdentifyResult(
        g=float(g), m=float(m), l=float(l), seed=int(seed), solver=solver, samples=int(samples), dt=dt,
        start_state=start, window_obs=window_obs, window_state=window_state, window_u=u_window,
        x0=x0, state0=state0, u_future=u_future,
        pred_mean=pred_mean, pred_samples=np.asarray(sample_pred, dtype=np.float64),
        truth_obs=truth_obs, truth_state=truth_state,
        eigenvalues=ident.eigenvalues[0].astype(np.complex128), eigenvalue_samples=eig_samples,
        mode_amplitude=amplitude, identified_frequency=omega, dominant_eigenvalue=lam_star,
        true_frequency=true_frequency(g, l), rmse_theta=float(np.sqrt(np.mean(err**2))),
        in_distribution=in_training_range(g, m, l),
        timings={
            "simulate": (t_sim - t_start) * ms, "identify": (t_ident - t_sim) * ms,
            "predict": (t_pred - t_ident) * ms, "eigenvalues": (t_eig - t_pred) * ms,
            "total": (t_eig - t_start) * ms,
        },
    )


# -- MPC swing-up ------------------------------------------------------------------------------
#: MPC horizon (control steps) of the explorer's swing-up, as the paper
MPC_HORIZON = 24
#: closed-loop steps of a swing-up episode, as Pendulum-v1's time limit
MPC_STEPS = 200


@dataclass
class MPCResult:
    """One closed-loop swing-up (:func:`run_mpc`). T = ``steps``, H = ``horizon`` (24).

    Steps ``0 … 29`` apply the model-free excitation ``excitation`` (the controller needs 30
    observed pairs to identify; :mod:`vcnode.mpc.excitation`); from step 30 on the latent
    MPC acts. Arrays float64.
    """

    g: float
    m: float
    l: float  # noqa: E741
    seed: int
    dt: float
    horizon: int
    excitation_steps: int
    states: np.ndarray
    """(T+1, 2) closed-loop (θ, θ̇) in rad, rad/s (θ continuous), the start first"""
    obs: np.ndarray
    """(T+1, 3) observations (cos θ, sin θ, θ̇)"""
    torques: np.ndarray
    """(T, 1) applied torques, N·m"""
    costs: np.ndarray
    """(T,) stage costs normalize(θ)² + 0.1 θ̇² + 0.001 τ² of the state before each step"""
    plans_theta: np.ndarray
    """(T, H+1) the plan made at each step as θ (rad, decoded from the planned latents, the
    current θ first; during the excitation the excitation torques and NaN angles)"""
    plans_torque: np.ndarray
    """(T, H, 1) planned torques at each step, N·m (excitation steps: NaN)"""
    solve_times: np.ndarray
    """(T,) identify + QP seconds per controlled step (NaN during the excitation)"""
    used_safe_action: np.ndarray
    """(T,) bool: the QP failed and the safe action was applied"""
    success: bool
    """by :data:`success_rule`"""
    success_rule: str
    in_distribution: dict[str, bool]
    excitation: str = "pump"
    """the first steps' excitation: ``pump`` (energy pumping) or ``perlin`` (seeded torques)"""
    cancelled: bool = False
    """True if ``should_stop`` ended the episode early (the arrays are then incomplete)"""
    timings: dict[str, float] = field(default_factory=dict)
    """wall-clock ms: total, per controlled step (median)"""
    reference: ReferenceResult | None = None
    """the same task solved with the true dynamics (:func:`run_reference`), when it was run"""

    @property
    def total_cost(self) -> float:
        """Sum of the stage costs (Gymnasium's return is its negative)."""
        return float(np.sum(self.costs))

    @property
    def running_cost(self) -> np.ndarray:
        """(T,) cumulative cost."""
        return np.cumsum(self.costs)


class _Stop(Exception):
    """Raised inside the closed loop when ``should_stop()`` says so."""


@dataclass
class MPCProgress:
    """The closed loop so far, after ``k`` of ``steps`` control steps (streamed by :func:`run_mpc`).

    Arrays float64: ``states (k+1, 2)`` (θ continuous, rad; θ̇ rad/s), ``torques (k, 1)`` N·m,
    ``costs (k,)``; ``plan_theta (H+1,)`` / ``plan_torque (H, 1)`` the plan made at step
    ``k - 1`` (None during the excitation); ``solve_s`` its identify + QP seconds (NaN during
    the excitation); ``elapsed_s`` wall-clock seconds since the episode started."""

    k: int
    steps: int
    dt: float
    excitation_steps: int
    states: np.ndarray
    torques: np.ndarray
    costs: np.ndarray
    plan_theta: np.ndarray | None
    plan_torque: np.ndarray | None
    solve_s: float
    elapsed_s: float
    reference: ReferenceResult | None = None
    """the true-dynamics reference of the same episode, once it is computed (drawn up to step k)"""


@dataclass
class ReferenceResult:
    """The swing-up solved with the true dynamics (:func:`run_reference`). T = ``steps``.

    Arrays float64: ``states (T+1, 2)`` (θ continuous, rad; θ̇ rad/s), ``torques (T, 1)``
    N·m, ``costs (T,)`` the same stage costs as :class:`MPCResult`'s."""

    g: float
    m: float
    l: float  # noqa: E741
    seed: int
    dt: float
    excitation: str
    excitation_steps: int
    states: np.ndarray
    torques: np.ndarray
    costs: np.ndarray
    success: bool
    """by :data:`SUCCESS_RULE`"""
    controller: str = "ilqr"
    """``ilqr``: :class:`vcnode.mpc.reference_ilqr.ILQRController` on the true parameters"""
    cancelled: bool = False
    timings: dict[str, float] = field(default_factory=dict)
    """wall-clock ms: total"""

    @property
    def total_cost(self) -> float:
        """Sum of the stage costs (Gymnasium's return is its negative)."""
        return float(np.sum(self.costs))


class _SimSystem(Pendulum):
    """A single-instance simulator seen as a batched system of E = 1 (the closed loop's input);
    keeps the trajectory it stepped (``states``, ``torques``) for streaming."""

    def __init__(self, sim: PendulumSim, state0: np.ndarray) -> None:
        self._sim = sim
        self.states: list[np.ndarray] = [np.asarray(state0, dtype=np.float64)]
        self.torques: list[float] = []

    def step(self, state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
        if len(state) != 1:
            raise ValueError(f"a single simulator steps one instance, got {len(state)}")
        g, m, l = (float(v) for v in params[0])  # noqa: E741
        self._sim.set_params(g, m, l)
        self._sim.reset(np.asarray(state[0], dtype=np.float64))
        new = np.asarray(self._sim.step(float(action[0, 0])), dtype=np.float64)
        self.states.append(new.copy())
        self.torques.append(float(action[0, 0]))
        return new[None]


def run_mpc(
    predictor: Predictor,
    sim: PendulumSim,
    g: float,
    m: float,
    l: float,  # noqa: E741
    seed: int = 0,
    steps: int = MPC_STEPS,
    should_stop=None,
    controller=None,
    excitation: str = "pump",
    on_progress: Callable[[MPCProgress], None] | None = None,
) -> MPCResult:
    """Closed-loop swing-up with the latent MPC (:class:`vcnode.mpc.core.LatentMPC` on the pendulum task,
    24-step plans) on the simulator with g (m/s²), m (kg), l (m).

    The episode is :func:`vcnode.mpc.closed_loop.run_batch`'s: start hanging down at rest
    (θ = π, θ̇ = 0), 30 steps of model-free excitation so the controller has its 30 observed
    pairs (``excitation``: ``pump``, energy pumping, the evaluation's default; or ``perlin``,
    torques drawn from ``seed``; :mod:`vcnode.mpc.excitation`), then at every step the controller identifies
    from the last 30 pairs, solves the QP and applies the first torque. Every plan is kept
    (torques, and θ decoded from the planned latents). ``should_stop()`` (optional) is asked
    after every step; when it returns True the episode ends with ``cancelled=True``.
    ``controller`` (optional) reuses a controller (its cost lifting is done once).
    ``on_progress(MPCProgress)`` (optional) is called after every step with the loop so far
    (the explorer streams it); the plan of each controlled step is decoded for it.
    """
    from vcnode.mpc.closed_loop import EXCITATION_STEPS, run_batch
    from vcnode.mpc.excitation import make_excitation
    from vcnode.mpc.tasks import latent_mpc

    if steps <= EXCITATION_STEPS:
        raise ValueError(f"an MPC episode needs more than the {EXCITATION_STEPS} excitation steps, got steps={steps}")
    t_start = time.perf_counter()
    if controller is None:
        # the default controller; a model without an embedding calibration (an ensemble, a model
        # trained here and not calibrated) runs it without the embedding shift
        calibrated = getattr(predictor, "embedding_calibration", None) is not None
        controller = latent_mpc(predictor, "pendulum", {} if calibrated else {"embedding_shift": 0.0}, horizon=MPC_HORIZON)
    horizon = int(controller.config.horizon)
    tap = PlanRecorder(controller)
    sim.set_params(float(g), float(m), float(l))  # validates before anything runs

    start = np.array([[np.pi, 0.0]])
    system = _SimSystem(sim, start[0])

    def on_step(t: int) -> None:
        tap.t = t + 1
        if on_progress is not None:
            on_progress(_progress(predictor, system, tap, t, steps, horizon, t_start))
        if should_stop is not None and should_stop():
            raise _Stop

    params = np.array([[g, m, l]], dtype=np.float64)
    excite = make_excitation(excitation, 1, int(seed), EXCITATION_STEPS)  # ValueError for an unknown kind
    base = dict(g=float(g), m=float(m), l=float(l), seed=int(seed), dt=float(Pendulum.dt), horizon=horizon,
                excitation_steps=EXCITATION_STEPS, excitation=excitation, success_rule=SUCCESS_RULE, in_distribution=in_training_range(g, m, l))
    try:
        episode = run_batch(system, params, start, tap, steps=steps, excitation=excite,
                            on_step=on_step)
    except _Stop:
        empty = np.zeros((0,))
        return MPCResult(states=np.zeros((0, 2)), obs=np.zeros((0, 3)), torques=np.zeros((0, 1)), costs=empty,
                         plans_theta=np.zeros((0, horizon + 1)), plans_torque=np.zeros((0, horizon, 1)),
                         solve_times=empty, used_safe_action=np.zeros(0, dtype=bool), success=False,
                         cancelled=True, **base)
    states = episode.state[0]
    states = np.stack([np.unwrap(states[:, 0]), states[:, 1]], axis=1)
    T = steps
    plans_theta = np.full((T, horizon + 1), np.nan)
    plans_torque = np.full((T, horizon, 1), np.nan)
    solve_times = np.full(T, np.nan)
    safe = np.zeros(T, dtype=bool)
    controlled = sorted(tap.plans)
    if controlled:
        z = np.stack([tap.plans[t][1] for t in controlled])  # (C, H, nz)
        finite = np.all(np.isfinite(z), axis=(1, 2))
        decoded = np.full(z.shape[:2] + (3,), np.nan)
        if np.any(finite):
            decoded[finite] = predictor.decode(z[finite].astype(np.float32))
        for row, t in enumerate(controlled):
            plan_u, _, seconds, used_safe = tap.plans[t]
            plans_torque[t] = plan_u.reshape(horizon, 1)
            theta_now = states[t, 0]
            plans_theta[t, 0] = theta_now
            if finite[row]:
                plans_theta[t, 1:] = _continue_angle(theta_from_obs(decoded[row]), theta_now)
            solve_times[t] = seconds
            safe[t] = used_safe
    total_ms = (time.perf_counter() - t_start) * 1000.0
    return MPCResult(
        states=states, obs=episode.obs[0], torques=episode.u[0], costs=episode.cost[0],
        plans_theta=plans_theta, plans_torque=plans_torque, solve_times=solve_times, used_safe_action=safe,
        success=swing_up_success(states), timings={
            "total": total_ms, "step_median": float(np.nanmedian(solve_times)) * 1000.0 if controlled else float("nan")},
        **base,
    )


def _progress(predictor: Predictor, system: _SimSystem, tap: PlanRecorder, t: int, steps: int, horizon: int,
              t_start: float) -> MPCProgress:
    """The loop after step ``t`` (0-based) as an :class:`MPCProgress`, its plan decoded."""
    from vcnode.mpc.closed_loop import EXCITATION_STEPS
    from vcnode.systems.pendulum import pendulum_cost

    raw = np.asarray(system.states, dtype=np.float64)
    states = np.stack([np.unwrap(raw[:, 0]), raw[:, 1]], axis=1)
    torques = np.asarray(system.torques, dtype=np.float64).reshape(-1, 1)
    costs = pendulum_cost(raw[:-1], torques)
    plan_theta = plan_torque = None
    solve_s = float("nan")
    if t in tap.plans:
        plan_u, z, solve_s, _ = tap.plans[t]
        plan_torque = np.asarray(plan_u, dtype=np.float64).reshape(horizon, 1)
        if np.all(np.isfinite(z)):
            decoded = predictor.decode(np.asarray(z, dtype=np.float32))
            theta_now = states[t, 0]
            plan_theta = np.concatenate([[theta_now], _continue_angle(theta_from_obs(decoded), theta_now)])
    return MPCProgress(k=t + 1, steps=steps, dt=float(Pendulum.dt), excitation_steps=EXCITATION_STEPS, states=states,
                       torques=torques, costs=np.asarray(costs, dtype=np.float64).reshape(-1), plan_theta=plan_theta,
                       plan_torque=plan_torque, solve_s=float(solve_s), elapsed_s=time.perf_counter() - t_start)


def run_reference(
    sim: PendulumSim | None,
    g: float,
    m: float,
    l: float,  # noqa: E741
    seed: int = 0,
    steps: int = MPC_STEPS,
    excitation: str = "pump",
    should_stop: Callable[[], bool] | None = None,
    on_step: Callable[[int], None] | None = None,
) -> ReferenceResult:
    """The swing-up of :func:`run_mpc` solved with the true dynamics: the same start (hanging
    down at rest), the same ``excitation`` for the first 30 steps, then the box-constrained
    iLQR reference (:class:`vcnode.mpc.reference_ilqr.ILQRController`, horizon 24, the same
    stage cost) on the true g (m/s²), m (kg), l (m). ``sim``: the simulator the pendulum
    runs on (None: the exact Pendulum-v1 equations, :class:`vcnode.systems.pendulum.Pendulum`,
    which the MuJoCo simulator in ``compatible`` mode reproduces). ``on_step(t)`` (optional)
    is called after every step (progress bars); ``should_stop()`` is asked after every step;
    True ends the run with ``cancelled=True`` and empty arrays."""
    from vcnode.mpc.closed_loop import EXCITATION_STEPS, run_batch
    from vcnode.mpc.excitation import make_excitation
    from vcnode.mpc.reference_ilqr import ILQRController

    t_start = time.perf_counter()
    params = np.array([[g, m, l]], dtype=np.float64)
    start = np.array([[np.pi, 0.0]])
    if sim is not None:
        sim.set_params(float(g), float(m), float(l))  # validates before anything runs
        system: Pendulum = _SimSystem(sim, start[0])
    else:
        system = Pendulum()
    excite = make_excitation(excitation, 1, int(seed), EXCITATION_STEPS)
    base = dict(g=float(g), m=float(m), l=float(l), seed=int(seed), dt=float(Pendulum.dt), excitation=excitation,
                excitation_steps=EXCITATION_STEPS)

    def after_step(t: int) -> None:
        if on_step is not None:
            on_step(t)
        if should_stop is not None and should_stop():
            raise _Stop

    try:
        episode = run_batch(system, params, start, ILQRController(params), steps=steps, excitation=excite,
                            on_step=after_step)
    except _Stop:
        return ReferenceResult(states=np.zeros((0, 2)), torques=np.zeros((0, 1)), costs=np.zeros(0), success=False,
                               cancelled=True, **base)
    states = episode.state[0]
    states = np.stack([np.unwrap(states[:, 0]), states[:, 1]], axis=1)
    return ReferenceResult(states=states, torques=episode.u[0], costs=episode.cost[0], success=swing_up_success(states),
                           timings={"total": (time.perf_counter() - t_start) * 1000.0}, **base)


SUCCESS_RULE = "strict: |θ| < 0.1 rad and |θ̇| < 0.5 rad/s at each of the last 50 states"


def swing_up_success(states: np.ndarray) -> bool:
    """The evaluation's strict rule (:func:`vcnode.mpc.pendulum.success.success_strict`) on the
    closed-loop states (T+1, 2), θ wrapped to [-π, π)."""
    from vcnode.mpc.pendulum.success import success_strict

    theta = angle_normalize(np.asarray(states[:, 0], dtype=np.float64))
    return bool(success_strict(theta[None], np.asarray(states[:, 1], dtype=np.float64)[None])[0])
