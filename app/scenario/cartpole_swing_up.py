"""The cart-pole's MPC swing-up (:func:`run_cartpole_mpc`): the learned latent MPC in closed loop
on the simulator, every plan kept, each step streamed as it is computed."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from app.scenario.cartpole_closed_loop import (
    CARTPOLE_EXCITATION_STEPS,
    CARTPOLE_MPC_HORIZON,
    CARTPOLE_MPC_STEPS,
    CARTPOLE_START,
    CARTPOLE_SUCCESS_RULE,
    CartPoleSimSystem,
    cartpole_excitation_for,
    score,
    unwrap_states,
)
from app.scenario.cartpole_common import (
    CARTPOLE_DT,
    CartPoleSim,
    cartpole_in_training_range,
    cartpole_theta,
    param_vector,
)
from app.scenario.cartpole_reference import CartPoleReferenceResult
from app.scenario.closed_loop import Stop
from app.scenario.common import continue_angle
from vcnode.mpc.plan_recorder import PlanRecorder

if TYPE_CHECKING:
    from vcnode.mpc.core import LatentMPC


@dataclass
class CartPoleMPCResult:
    """One closed-loop cart-pole swing-up. T = ``steps`` (500), H = ``horizon`` planning
    stages of ``plan_dt`` s each (2 control steps). Steps ``0 … 29`` apply the excitation
    (:class:`vcnode.mpc.cartpole.excitation.CartPoleExcitation`), then the latent MPC acts.
    Arrays float64."""

    params: dict[str, float]
    seed: int
    dt: float
    horizon: int
    plan_dt: float
    excitation_steps: int
    states: np.ndarray
    """(T+1, 4) closed-loop (x, ẋ, θ, θ̇), θ continuous, the start first"""
    obs: np.ndarray
    """(T+1, 5) observations"""
    forces: np.ndarray
    """(T, 1) applied forces, N"""
    costs: np.ndarray
    """(T,) the task's stage cost wrap(θ)² + 0.1 x² + 0.01 θ̇² + 0.001 F² of the state before each step"""
    plans_x: np.ndarray
    """(T, H+1) each step's plan as cart position (m, decoded; the current x first; NaN: no plan)"""
    plans_theta: np.ndarray
    """(T, H+1) the same as θ (rad, continuous with the current θ)"""
    plans_force: np.ndarray
    """(T, H, 1) planned forces per stage, N (NaN: no plan)"""
    solve_times: np.ndarray
    """(T,) identify + plan seconds per controlled step (NaN during the excitation)"""
    used_safe_action: np.ndarray
    """(T,) bool"""
    success: bool
    """by :data:`success_rule` (:func:`vcnode.mpc.cartpole.success.score_episodes`)"""
    balance: bool
    """CartPole-v1's limits held at every state (mostly False from hanging down)"""
    inside_track: bool
    up_s: float | None
    """seconds until the pole is held for good, None if it is not held at the end"""
    success_rule: str
    in_distribution: dict[str, bool]
    cancelled: bool = False
    timings: dict[str, float] = field(default_factory=dict)
    """wall-clock ms: total, per controlled step (median)"""
    reference: CartPoleReferenceResult | None = None

    @property
    def total_cost(self) -> float:
        return float(np.sum(self.costs))


@dataclass
class CartPoleMPCProgress:
    """The closed loop so far, after ``k`` of ``steps`` steps: ``states (k+1, 4)``, ``forces
    (k, 1)``, ``costs (k,)``; the plan made at step ``k - 1`` as ``plan_x``/``plan_theta``
    (H+1,) and ``plan_force`` (H, 1) (None during the excitation), its stages ``plan_dt`` s;
    ``solve_s`` its seconds (NaN during the excitation); ``reference`` (whole) if known."""

    k: int
    steps: int
    dt: float
    plan_dt: float
    excitation_steps: int
    states: np.ndarray
    forces: np.ndarray
    costs: np.ndarray
    plan_x: np.ndarray | None
    plan_theta: np.ndarray | None
    plan_force: np.ndarray | None
    solve_s: float
    elapsed_s: float
    reference: CartPoleReferenceResult | None = None


def cartpole_controller(predictor: Any) -> LatentMPC:
    """The explorer's cart-pole controller: :func:`vcnode.mpc.tasks.latent_mpc` on the
    ``mujoco-cartpole`` task, 50 planning stages, 30-step history, warmed up at construction.
    One controller serves any number of episodes, one at a time."""
    from vcnode.mpc.tasks import latent_mpc

    return latent_mpc(predictor, "mujoco-cartpole", {}, horizon=CARTPOLE_MPC_HORIZON,
                      history=CARTPOLE_EXCITATION_STEPS)


def _decode_plan(predictor: Any, z: np.ndarray, x_now: float, theta_now: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Decoded plan latents (H, nz) -> (x (H+1,), θ (H+1,)), the current values first; None if not finite."""
    if not np.all(np.isfinite(z)):
        return None
    decoded = np.asarray(predictor.decode(np.asarray(z, dtype=np.float32)), dtype=np.float64)
    x = np.concatenate([[x_now], decoded[:, 0]])
    theta = np.concatenate([[theta_now], continue_angle(cartpole_theta(decoded), theta_now)])
    return x, theta


def run_cartpole_mpc(
    predictor: Any,
    sim: CartPoleSim,
    params: dict[str, float],
    seed: int = 0,
    steps: int = CARTPOLE_MPC_STEPS,
    should_stop: Callable[[], bool] | None = None,
    controller: Any | None = None,
    on_progress: Callable[[CartPoleMPCProgress], None] | None = None,
) -> CartPoleMPCResult:
    """Closed-loop swing-up of the cart-pole with the learned latent MPC on the simulator.

    The episode is :func:`vcnode.mpc.closed_loop.run_batch`'s, as ``evaluate control --system
    cartpole`` runs it: the cart at the centre, the pole hanging down at rest, 30 steps of
    :class:`~vcnode.mpc.cartpole.excitation.CartPoleExcitation` (Perlin part drawn from
    ``seed``), then at every step the controller identifies from the last 30 pairs, plans and
    applies its first force. ``steps`` ≥ 100 (the success rule judges the last 100 states).
    ``should_stop()`` is asked after every step (True: ``cancelled=True``); ``controller``
    reuses one built beforehand (:func:`cartpole_controller`); ``on_progress`` gets a
    :class:`CartPoleMPCProgress` after every step, its plan decoded."""
    from vcnode.mpc.cartpole.task import swingup_cost
    from vcnode.mpc.closed_loop import run_batch

    if steps < 100 or steps <= CARTPOLE_EXCITATION_STEPS:
        raise ValueError(f"a cart-pole swing-up needs at least 100 steps (its success rule judges the last 100), "
                         f"got steps={steps}")
    t_start = time.perf_counter()
    values = {name: float(params[name]) for name in ("g", "m_cart", "m_pole", "l")}
    if controller is None:
        controller = cartpole_controller(predictor)
    horizon = int(controller.config.horizon)
    plan_dt = float(getattr(controller, "stage", 1)) * CARTPOLE_DT
    tap = PlanRecorder(controller)
    sim.set_params(**values)  # validates before anything runs
    system = CartPoleSimSystem(sim, CARTPOLE_START)

    def progress(t: int) -> CartPoleMPCProgress:
        states, forces, costs = system.so_far()
        plan = None
        solve_s, plan_force = float("nan"), None
        if t in tap.plans:
            plan_u, z, solve_s, _ = tap.plans[t]
            plan_force = np.asarray(plan_u, dtype=np.float64).reshape(horizon, 1)
            plan = _decode_plan(predictor, z, states[t, 0], states[t, 2])
        return CartPoleMPCProgress(k=t + 1, steps=steps, dt=CARTPOLE_DT, plan_dt=plan_dt,
                                   excitation_steps=CARTPOLE_EXCITATION_STEPS, states=states, forces=forces,
                                   costs=costs, plan_x=None if plan is None else plan[0],
                                   plan_theta=None if plan is None else plan[1], plan_force=plan_force,
                                   solve_s=float(solve_s), elapsed_s=time.perf_counter() - t_start)

    def on_step(t: int) -> None:
        tap.t = t + 1
        if on_progress is not None:
            on_progress(progress(t))
        if should_stop is not None and should_stop():
            raise Stop

    base = dict(params=values, seed=int(seed), dt=CARTPOLE_DT, horizon=horizon, plan_dt=plan_dt,
                excitation_steps=CARTPOLE_EXCITATION_STEPS, success_rule=CARTPOLE_SUCCESS_RULE,
                in_distribution=cartpole_in_training_range(values))
    try:
        ep = run_batch(system, param_vector(values)[None], CARTPOLE_START[None], tap, steps=steps,
                       excitation=cartpole_excitation_for(seed), history=CARTPOLE_EXCITATION_STEPS, on_step=on_step,
                       cost=swingup_cost)
    except Stop:
        empty = np.zeros(0)
        return CartPoleMPCResult(states=np.zeros((0, 4)), obs=np.zeros((0, 5)), forces=np.zeros((0, 1)), costs=empty,
                                 plans_x=np.zeros((0, horizon + 1)), plans_theta=np.zeros((0, horizon + 1)),
                                 plans_force=np.zeros((0, horizon, 1)), solve_times=empty,
                                 used_safe_action=np.zeros(0, dtype=bool), success=False, balance=False,
                                 inside_track=False, up_s=None, cancelled=True, **base)
    states = unwrap_states(ep.state[0])
    T = steps
    plans_x, plans_theta = np.full((T, horizon + 1), np.nan), np.full((T, horizon + 1), np.nan)
    plans_force, solve_times = np.full((T, horizon, 1), np.nan), np.full(T, np.nan)
    safe = np.zeros(T, dtype=bool)
    for t, (plan_u, z, seconds, used_safe) in tap.plans.items():
        if not 0 <= t < T:
            continue
        plans_force[t] = np.asarray(plan_u, dtype=np.float64).reshape(horizon, 1)
        plan = _decode_plan(predictor, z, states[t, 0], states[t, 2])
        if plan is not None:
            plans_x[t], plans_theta[t] = plan
        solve_times[t], safe[t] = seconds, used_safe
    s = score(states, ep.u[0])
    up = float(s.up_s[0])
    controlled = np.isfinite(solve_times)
    return CartPoleMPCResult(
        states=states, obs=ep.obs[0], forces=ep.u[0], costs=ep.cost[0], plans_x=plans_x, plans_theta=plans_theta,
        plans_force=plans_force, solve_times=solve_times, used_safe_action=safe, success=bool(s.swingup[0]),
        balance=bool(s.balance[0]), inside_track=bool(s.inside[0]), up_s=up if np.isfinite(up) else None,
        timings={"total": (time.perf_counter() - t_start) * 1000.0,
                 "step_median": float(np.median(solve_times[controlled])) * 1000.0 if np.any(controlled)
                 else float("nan")},
        **base,
    )
