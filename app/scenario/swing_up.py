"""The MPC swing-up (:func:`run_mpc`): the learned latent MPC in closed loop on the simulator,
every plan kept, each step streamed as it is computed."""

from __future__ import annotations

import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from app.scenario.closed_loop import MPC_HORIZON, MPC_STEPS, SUCCESS_RULE, SimSystem, Stop, swing_up_success
from app.scenario.common import PendulumSim, continue_angle, in_training_range, observe
from app.scenario.posterior_track import PosteriorTrack
from app.scenario.reference import ReferenceResult
from vcnode.models.predictor import Predictor
from vcnode.mpc.plan_recorder import PlanRecorder
from vcnode.systems.pendulum import Pendulum, theta_from_obs

if TYPE_CHECKING:
    from vcnode.mpc.core import LatentMPC

#: steps of model-free excitation before the latent MPC acts, by default (the tab's and the API's
#: default; 1 … 30 are allowed where the model reads any window length, :func:`check_excitation_steps`)
DEFAULT_EXCITATION_STEPS = 30


@dataclass
class MPCResult:
    """One closed-loop swing-up (:func:`run_mpc`). T = ``steps``, H = ``horizon`` (24).

    Steps ``0 … K-1`` (K = ``excitation_steps``, 30 by default) apply the model-free excitation
    ``excitation`` (:mod:`vcnode.mpc.excitation`); from step K on the latent MPC acts, identifying
    from the last ``min(t, 30)`` observed pairs (below 30 from the window it has, which grows).
    Arrays float64.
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
    posterior_width: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(T,) mean posterior std of d of the identification behind each step's torque; during the
    excitation that of the steps so far; the window is ``min(t, 30)`` pairs throughout, from step
    ``excitation_steps`` on the one the controller was handed (NaN at t = 0). See :mod:`app.scenario.posterior_track`"""
    posterior_window: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """(T,) observed pairs that identification read (0 at t = 0)"""

    @property
    def total_cost(self) -> float:
        """Sum of the stage costs (Gymnasium's return is its negative)."""
        return float(np.sum(self.costs))

    @property
    def running_cost(self) -> np.ndarray:
        """(T,) cumulative cost."""
        return np.cumsum(self.costs)


@dataclass
class MPCProgress:
    """The closed loop so far, after ``k`` of ``steps`` control steps (streamed by :func:`run_mpc`).

    Arrays float64: ``states (k+1, 2)`` (θ continuous, rad; θ̇ rad/s), ``torques (k, 1)`` N·m,
    ``costs (k,)``; ``plan_theta (H+1,)`` / ``plan_torque (H, 1)`` the plan made at step
    ``k - 1`` (None during the excitation, the first ``excitation_steps``); ``solve_s`` its
    identify + QP seconds (NaN during the excitation); ``elapsed_s`` wall-clock seconds since the
    episode started."""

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
    """the true-dynamics reference of the same episode (drawn up to step k): computed step by step
    beside the MPC (a session's: its first k steps), or whole (one computed before); None if none"""
    posterior_width: np.ndarray | None = None
    """(k,) :attr:`MPCResult.posterior_width` of the steps so far (None: not tracked)"""
    posterior_window: np.ndarray | None = None
    """(k,) :attr:`MPCResult.posterior_window` of the steps so far"""


def swing_up_controller(predictor: Predictor) -> LatentMPC:
    """The explorer's swing-up controller: :func:`vcnode.mpc.tasks.latent_mpc` on the pendulum
    task with 24-step plans, warmed up at construction (about 20 ms). A model without an
    embedding calibration (an ensemble, a model trained here and not calibrated) runs it
    without the embedding shift. One controller serves any number of episodes, one at a time
    (each starts with ``reset``)."""
    from vcnode.mpc.tasks import latent_mpc

    calibrated = getattr(predictor, "embedding_calibration", None) is not None
    return latent_mpc(predictor, "pendulum", {} if calibrated else {"embedding_shift": 0.0}, horizon=MPC_HORIZON)


def check_excitation_steps(excitation_steps: object, controller: object | None = None) -> int:
    """``excitation_steps`` as an int, or ``ValueError`` naming it: a whole number (not a bool)
    within ``1 … 30`` and, given the ``controller``, at least the steps it needs before it plans
    (:func:`vcnode.mpc.closed_loop.needed_prefix`: 1 where its model reads any window length, else 30)."""
    from vcnode.mpc.closed_loop import EXCITATION_STEPS, needed_prefix

    k = excitation_steps
    if isinstance(k, bool) or not isinstance(k, numbers.Integral):
        raise ValueError(f"excitation_steps: must be a whole number of steps (1–{EXCITATION_STEPS}), got {k!r}")
    k = int(k)
    if not 1 <= k <= EXCITATION_STEPS:
        raise ValueError(f"excitation_steps: must be within 1–{EXCITATION_STEPS}, got {k}")
    if controller is not None:
        need = needed_prefix(controller, EXCITATION_STEPS)
        if k < need:
            raise ValueError(f"excitation_steps: {k} is too short for this model: it identifies from at least {need} "
                             f"steps (a model that reads any window length needs 1)")
    return k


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
    excitation_steps: int = DEFAULT_EXCITATION_STEPS,
) -> MPCResult:
    """Closed-loop swing-up with the latent MPC (:class:`vcnode.mpc.core.LatentMPC` on the pendulum task,
    24-step plans) on the simulator with g (m/s²), m (kg), l (m).

    The episode is :func:`vcnode.mpc.closed_loop.run_batch`'s: start hanging down at rest
    (θ = π, θ̇ = 0), ``excitation_steps`` K (1 … 30, :data:`DEFAULT_EXCITATION_STEPS` by default)
    steps of model-free excitation (``excitation``: ``pump``, energy pumping, the evaluation's
    default; or ``perlin``, torques drawn from ``seed``; :mod:`vcnode.mpc.excitation`), then at every
    step the controller identifies from the last ``min(t, 30)`` pairs (K < 30: from the window it
    has, which grows to 30; ``ValueError`` naming ``excitation_steps`` when K is out of range or
    below what the controller needs, :func:`check_excitation_steps`), solves the QP and applies the
    first torque. Every plan is kept
    (torques, and θ decoded from the planned latents), and so is the posterior width of every
    step's identification (:class:`~app.scenario.posterior_track.PosteriorTrack`:
    ``posterior_width``, ``posterior_window``). ``should_stop()`` (optional) is asked
    after every step; when it returns True the episode ends with ``cancelled=True``.
    ``controller`` (optional, :func:`swing_up_controller`'s by default) reuses a controller built
    beforehand (its construction and warm-up then cost the episode nothing).
    ``on_progress(MPCProgress)`` (optional) is called after every step with the loop so far
    (the explorer streams it); the plan of each controlled step is decoded for it.
    """
    from vcnode.mpc.closed_loop import EXCITATION_STEPS, run_batch
    from vcnode.mpc.excitation import make_excitation

    n_exc = check_excitation_steps(excitation_steps)
    if steps <= EXCITATION_STEPS:
        raise ValueError(f"an MPC episode needs more than the {EXCITATION_STEPS} excitation steps, got steps={steps}")
    t_start = time.perf_counter()
    if controller is None:
        controller = swing_up_controller(predictor)
    check_excitation_steps(n_exc, controller)
    horizon = int(controller.config.horizon)
    tap = PlanRecorder(controller)
    track = PosteriorTrack(tap, predictor)
    sim.set_params(float(g), float(m), float(l))  # validates before anything runs

    start = np.array([[np.pi, 0.0]])
    system = SimSystem(sim, start[0])

    def on_step(t: int) -> None:
        tap.t = track.t = t + 1
        if t not in track.width:  # the excitation: the width the steps so far allow, for display
            states, torques, _ = system.so_far()
            track.fill(t, observe(states), torques)
        if on_progress is not None:
            on_progress(_progress(predictor, system, tap, track, t, steps, horizon, t_start, n_exc))
        if should_stop is not None and should_stop():
            raise Stop

    params = np.array([[g, m, l]], dtype=np.float64)
    excite = make_excitation(excitation, 1, int(seed), n_exc)  # ValueError for an unknown kind
    base = dict(g=float(g), m=float(m), l=float(l), seed=int(seed), dt=float(Pendulum.dt), horizon=horizon,
                excitation_steps=n_exc, excitation=excitation, success_rule=SUCCESS_RULE, in_distribution=in_training_range(g, m, l))
    try:
        episode = run_batch(system, params, start, track, steps=steps, excitation=excite,
                            history=EXCITATION_STEPS, on_step=on_step)
    except Stop:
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
                plans_theta[t, 1:] = continue_angle(theta_from_obs(decoded[row]), theta_now)
            solve_times[t] = seconds
            safe[t] = used_safe
    total_ms = (time.perf_counter() - t_start) * 1000.0
    width, window = track.arrays(T)
    return MPCResult(
        states=states, obs=episode.obs[0], torques=episode.u[0], costs=episode.cost[0],
        plans_theta=plans_theta, plans_torque=plans_torque, solve_times=solve_times, used_safe_action=safe,
        success=swing_up_success(states), timings={
            "total": total_ms, "step_median": float(np.nanmedian(solve_times)) * 1000.0 if controlled else float("nan")},
        posterior_width=width, posterior_window=window, **base,
    )


def _progress(predictor: Predictor, system: SimSystem, tap: PlanRecorder, track: PosteriorTrack, t: int, steps: int,
              horizon: int, t_start: float, excitation_steps: int) -> MPCProgress:
    """The loop after step ``t`` (0-based) as an :class:`MPCProgress`, its plan decoded."""
    states, torques, costs = system.so_far()
    width, window = track.arrays(t + 1)
    plan_theta = plan_torque = None
    solve_s = float("nan")
    if t in tap.plans:
        plan_u, z, solve_s, _ = tap.plans[t]
        plan_torque = np.asarray(plan_u, dtype=np.float64).reshape(horizon, 1)
        if np.all(np.isfinite(z)):
            decoded = predictor.decode(np.asarray(z, dtype=np.float32))
            theta_now = states[t, 0]
            plan_theta = np.concatenate([[theta_now], continue_angle(theta_from_obs(decoded), theta_now)])
    return MPCProgress(k=t + 1, steps=steps, dt=float(Pendulum.dt), excitation_steps=excitation_steps, states=states,
                       torques=torques, costs=costs, plan_theta=plan_theta,
                       plan_torque=plan_torque, solve_s=float(solve_s), elapsed_s=time.perf_counter() - t_start,
                       posterior_width=width, posterior_window=window)
