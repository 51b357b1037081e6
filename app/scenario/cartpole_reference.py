"""The cart-pole swing-up solved with the true dynamics (:func:`run_cartpole_reference`): what a
perfect identification could achieve, beside the learned MPC."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from app.scenario.cartpole_closed_loop import (
    CARTPOLE_EXCITATION_STEPS,
    CARTPOLE_MPC_STEPS,
    CARTPOLE_START,
    CartPoleSimSystem,
    cartpole_excitation_for,
    score,
    unwrap_states,
)
from app.scenario.cartpole_common import CARTPOLE_DT, CartPoleSim, param_vector
from app.scenario.closed_loop import Stop

#: the true-dynamics references by name: energy shaping + LQR catch, or the iLQR MPC (horizon 80)
REFERENCES = ("energy_lqr", "ilqr")
#: their labels on screen
REFERENCE_LABELS = {"energy_lqr": "true dynamics (energy + LQR)", "ilqr": "true dynamics (iLQR)"}


@dataclass
class CartPoleReferenceResult:
    """The swing-up solved with the true dynamics. T = steps; ``states (T+1, 4)`` (θ
    continuous), ``forces (T, 1)`` N, ``costs (T,)`` the task's stage costs."""

    params: dict[str, float]
    seed: int
    dt: float
    excitation_steps: int
    states: np.ndarray
    forces: np.ndarray
    costs: np.ndarray
    success: bool
    """by :data:`~app.scenario.cartpole_closed_loop.CARTPOLE_SUCCESS_RULE`"""
    controller: str = "energy_lqr"
    """one of :data:`REFERENCES`, on the true parameters"""
    cancelled: bool = False
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def total_cost(self) -> float:
        return float(np.sum(self.costs))


def _controller(name: str, params: np.ndarray):
    from vcnode.mpc.cartpole.energy_lqr import CartPoleEnergyLQR
    from vcnode.mpc.cartpole.ilqr import CartPoleILQR

    if name == "energy_lqr":
        return CartPoleEnergyLQR(params)
    if name == "ilqr":
        return CartPoleILQR(params)
    raise ValueError(f"unknown reference {name!r}; choose one of {', '.join(REFERENCES)}")


def run_cartpole_reference(
    sim: CartPoleSim | None,
    params: dict[str, float],
    seed: int = 0,
    steps: int = CARTPOLE_MPC_STEPS,
    controller: str = "energy_lqr",
    should_stop: Callable[[], bool] | None = None,
) -> CartPoleReferenceResult:
    """The swing-up of :func:`~app.scenario.cartpole_swing_up.run_cartpole_mpc` (the same start,
    the same 30 excitation steps drawn from ``seed``) solved by ``controller`` on the true
    parameters: ``energy_lqr`` (:class:`vcnode.mpc.cartpole.energy_lqr.CartPoleEnergyLQR`,
    about 0.2 s for 500 steps) or ``ilqr`` (:class:`vcnode.mpc.cartpole.ilqr.CartPoleILQR`,
    horizon 80, about 30 ms a step). ``sim`` None: the exact equations, which the MuJoCo
    simulator in ``compatible`` mode reproduces. ``should_stop()`` is asked after every step;
    True ends the run with ``cancelled=True`` and empty arrays."""
    from vcnode.mpc.cartpole.task import swingup_cost
    from vcnode.mpc.closed_loop import run_batch

    if steps <= CARTPOLE_EXCITATION_STEPS:
        raise ValueError(f"an episode needs more than the {CARTPOLE_EXCITATION_STEPS} excitation steps, got {steps}")
    t_start = time.perf_counter()
    values = {name: float(params[name]) for name in ("g", "m_cart", "m_pole", "l")}
    p = param_vector(values)[None]
    ctrl = _controller(controller, p)
    if sim is not None:
        sim.set_params(**values)  # validates before anything runs
    system = CartPoleSimSystem(sim, CARTPOLE_START)
    base = dict(params=values, seed=int(seed), dt=CARTPOLE_DT, excitation_steps=CARTPOLE_EXCITATION_STEPS,
                controller=controller)

    def after_step(_t: int) -> None:
        if should_stop is not None and should_stop():
            raise Stop

    try:
        ep = run_batch(system, p, CARTPOLE_START[None], ctrl, steps=steps, excitation=cartpole_excitation_for(seed),
                       history=CARTPOLE_EXCITATION_STEPS, on_step=after_step, cost=swingup_cost)
    except Stop:
        return CartPoleReferenceResult(states=np.zeros((0, 4)), forces=np.zeros((0, 1)), costs=np.zeros(0),
                                       success=False, cancelled=True, **base)
    states = unwrap_states(ep.state[0])
    ok = bool(score(states, ep.u[0]).swingup[0]) if steps >= 100 else False
    return CartPoleReferenceResult(states=states, forces=ep.u[0], costs=ep.cost[0], success=ok,
                                   timings={"total": (time.perf_counter() - t_start) * 1000.0}, **base)
