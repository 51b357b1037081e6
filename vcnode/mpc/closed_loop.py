"""Closed loops: plan, step, observe — on a batched :class:`~vcnode.systems.base.System`
(``pendulum``, ``mujoco-pendulum``) or on a Gymnasium environment (``Pendulum-v1``, the
MuJoCo env).

Episode layout (T control steps, here 200 as Pendulum-v1):

- steps ``0 … n_exc-1`` apply an **excitation** (:mod:`vcnode.mpc.excitation`: model-free
  energy pumping, or seeded open-loop Perlin-noise torques, within ±2 N·m), so a
  controller that identifies the system has 30 observed ``(x, u)`` pairs at step 30;
- from step ``n_exc`` on, the controller sees the last ``history`` observations and
  controls (fewer while ``n_exc < history``: a controller whose model reads growing windows
  needs only ``min_history`` excitation steps, :func:`needed_prefix`) (``u_hist[:, k]`` was applied at ``obs_hist[:, k]``) and the current observation,
  and its first control is applied; the true system steps.

Cost per step is Pendulum-v1's ``normalize(θ)² + 0.1 θ̇² + 0.001 τ²`` of the state
*before* the step and the clipped torque; the return is minus its sum (Gymnasium's).

Controllers: anything with ``act_batch(obs_history, u_history, obs) -> (u (E,du), info)``
and ``reset(n)`` (n: number of instances); ``info`` may be a :class:`~vcnode.mpc.core.StepInfo`
(timings and solver status are then recorded) or a dict (ignored).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from vcnode.mpc.excitation import EXCITATION_STEPS, Excitation, as_excitation, excitation_actions
from vcnode.systems.base import System
from vcnode.systems.pendulum import MAX_TORQUE, pendulum_cost


class BatchController(Protocol):
    """Interface of every controller run by the closed loops."""

    name: str

    def reset(self, n: int | None = None) -> None: ...

    def act_batch(self, obs_history: np.ndarray, u_history: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, Any]: ...


@dataclass
class EpisodeBatch:
    """Trajectories of E instances over T steps.

    ``state (E,T+1,2)`` (θ, θ̇), ``obs (E,T+1,3)``, ``u (E,T,1)`` applied torques, ``cost (E,T)``;
    ``identify_s (T,)`` wall time of the step's batched identification (NaN where the
    controller did not identify), ``qp_s (E,T)`` per-instance QP time (NaN where none),
    ``solve_s (E,T)`` mean time of one OSQP solve in that step (NaN where none),
    ``used_safe_action (E,T)``; ``excitation_steps`` how many leading steps were excitation."""

    state: np.ndarray
    obs: np.ndarray
    u: np.ndarray
    cost: np.ndarray
    identify_s: np.ndarray
    qp_s: np.ndarray
    used_safe_action: np.ndarray
    excitation_steps: int
    solve_s: np.ndarray

    @property
    def returns(self) -> np.ndarray:
        """Gymnasium returns (E,): minus the summed cost."""
        return -self.cost.sum(axis=1)

    @property
    def theta(self) -> np.ndarray:
        """Wrapped angles (E, T+1) in [-π, π)."""
        return np.arctan2(self.obs[..., 1], self.obs[..., 0])


def _record(info: Any, t: int, identify_s: np.ndarray, qp_s: np.ndarray, safe: np.ndarray,
            solve_s: np.ndarray) -> None:
    if hasattr(info, "qp_s"):
        identify_s[t] = info.identify_s
        qp_s[:, t] = info.qp_s
        safe[:, t] = info.used_safe_action
        solve_s[:, t] = info.solve_s


def needed_prefix(controller: BatchController, history: int) -> int:
    """Steps of excitation ``controller`` needs before it acts: 0 without ``needs_history``,
    else its ``min_history`` (a model that reads growing windows: 1), else ``history``."""
    if not getattr(controller, "needs_history", True):
        return 0
    return min(int(getattr(controller, "min_history", history)), history)


def _check_prefix(controller: BatchController, n_exc: int, history: int) -> None:
    need = needed_prefix(controller, history)
    if n_exc < need:
        raise ValueError(f"{controller.name} identifies from {need} steps: give at least {need} excitation steps")


def run_batch(
    system: System,
    params: np.ndarray,
    state0: np.ndarray,
    controller: BatchController,
    steps: int = 200,
    excitation: Excitation | np.ndarray | None = None,
    history: int = EXCITATION_STEPS,
    on_step: Callable[[int], None] | None = None,
    cost: Callable[[np.ndarray, np.ndarray], np.ndarray] = pendulum_cost,
) -> EpisodeBatch:
    """Run E instances of ``system`` in closed loop.

    ``params (E,P)``, ``state0 (E,ds)``; ``excitation`` drives the first steps: an
    :class:`~vcnode.mpc.excitation.Excitation` (called with the step and the observations) or
    open-loop torques ``(E,n_exc,du)`` (``None``: no excitation, allowed only for controllers
    with ``needs_history = False``).
    ``on_step(t)`` is called after every step (progress bars). ``cost(state (E, ds), u (E, du))
    -> (E,)`` scores each step on the state before it (Pendulum-v1's by default; the cart-pole's
    :func:`~vcnode.mpc.cartpole.task.swingup_cost` for the cart-pole)."""
    params = np.asarray(params, dtype=np.float64)
    state = np.asarray(state0, dtype=np.float64).copy()
    E = len(state)
    excitation = as_excitation(excitation)
    n_exc = 0 if excitation is None else excitation.steps
    _check_prefix(controller, n_exc, history)
    du = system.action_dim
    states = np.empty((E, steps + 1, system.state_dim))
    obs = np.empty((E, steps + 1, system.obs_dim))
    u = np.empty((E, steps, du))
    costs = np.empty((E, steps))
    identify_s = np.full(steps, np.nan)
    qp_s = np.full((E, steps), np.nan)
    solve_s = np.full((E, steps), np.nan)
    safe = np.zeros((E, steps), dtype=bool)
    controller.reset(E)
    states[:, 0], obs[:, 0] = state, system.observe(state)
    for t in range(steps):
        if t < n_exc:
            a = excitation(t, obs[:, t])
        else:
            lo = max(0, t - history)
            a, info = controller.act_batch(obs[:, lo:t], u[:, lo:t], obs[:, t])
            _record(info, t, identify_s, qp_s, safe, solve_s)
        a = np.clip(np.nan_to_num(np.asarray(a, dtype=np.float64).reshape(E, du)), system.action_low, system.action_high)
        u[:, t] = a
        costs[:, t] = cost(state, a)
        state = system.step(state, a, params)
        states[:, t + 1], obs[:, t + 1] = state, system.observe(state)
        if on_step is not None:
            on_step(t)
    return EpisodeBatch(states, obs, u, costs, identify_s, qp_s, safe, n_exc, solve_s)


def reset_env(env: Any, params: np.ndarray, state0: np.ndarray, seed: int = 0) -> np.ndarray:
    """Reset a Gymnasium pendulum env to parameters ``(g, m, l)`` and state ``(θ, θ̇)``;
    returns the observation (3,). Gymnasium's ``Pendulum-v1``: ``g, m, l, state`` are set on
    ``env.unwrapped`` after ``reset`` (they are not reset options); the MuJoCo env
    (``vcnode/MujocoPendulum-v0``) takes them as reset options."""
    g, m, l = (float(v) for v in params)
    base = env.unwrapped
    if hasattr(base, "sim"):  # vcnode's MuJoCo env
        obs, _ = env.reset(seed=seed, options={"g": g, "m": m, "l": l, "state": tuple(map(float, state0))})
        return np.asarray(obs, dtype=np.float64)
    env.reset(seed=seed)
    base.g, base.m, base.l = g, m, l
    base.state = np.asarray(state0, dtype=np.float64).copy()
    return np.asarray(base._get_obs(), dtype=np.float64)


def run_env_episode(
    env: Any,
    params: np.ndarray,
    state0: np.ndarray,
    controller: BatchController,
    steps: int = 200,
    excitation: Excitation | np.ndarray | None = None,
    history: int = EXCITATION_STEPS,
    seed: int = 0,
) -> EpisodeBatch:
    """One episode on a Gymnasium env through ``reset``/``step`` (E = 1 in the result);
    ``cost`` is minus the env's reward. ``excitation``: an
    :class:`~vcnode.mpc.excitation.Excitation` (E = 1), open-loop torques ``(n_exc, du)``, or
    None. ``state`` holds (θ, θ̇) recovered from the observation."""
    if excitation is not None and not callable(excitation):
        excitation = np.asarray(excitation, dtype=np.float64)[None]
    excitation = as_excitation(excitation)
    n_exc = 0 if excitation is None else excitation.steps
    _check_prefix(controller, n_exc, history)
    o = reset_env(env, params, state0, seed)
    obs = np.empty((1, steps + 1, 3))
    u = np.empty((1, steps, 1))
    cost = np.empty((1, steps))
    identify_s = np.full(steps, np.nan)
    qp_s = np.full((1, steps), np.nan)
    solve_s = np.full((1, steps), np.nan)
    safe = np.zeros((1, steps), dtype=bool)
    controller.reset(1)
    obs[0, 0] = o
    for t in range(steps):
        if t < n_exc:
            a = np.asarray(excitation(t, obs[:, t]), dtype=np.float64)
        else:
            lo = max(0, t - history)
            a, info = controller.act_batch(obs[:, lo:t], u[:, lo:t], obs[:, t])
            _record(info, t, identify_s, qp_s, safe, solve_s)
        a = np.clip(np.nan_to_num(np.asarray(a, dtype=np.float64).reshape(1)), -MAX_TORQUE, MAX_TORQUE)
        o, reward, terminated, truncated, _ = env.step(a.astype(np.float32))
        u[0, t], cost[0, t], obs[0, t + 1] = a, -float(reward), o
        if terminated:
            raise RuntimeError("pendulum envs never terminate; got terminated=True")
    th = np.arctan2(obs[..., 1], obs[..., 0])
    state = np.stack([th, obs[..., 2]], axis=-1)
    return EpisodeBatch(state, obs, u, cost, identify_s, qp_s, safe, n_exc, solve_s)


__all__ = ["BatchController", "EXCITATION_STEPS", "EpisodeBatch", "excitation_actions", "needed_prefix", "reset_env",
           "run_batch", "run_env_episode"]
