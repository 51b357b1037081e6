"""The swing-up solved with the true dynamics (:func:`run_reference`): the iLQR reference of
``evaluate control`` on the true g, m, l, after the same excitation from the same start, is
what a perfect identification could achieve; its return beside the learned MPC's is the cost
of identifying."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from app.scenario.closed_loop import MPC_STEPS, SimSystem, Stop, swing_up_success
from app.scenario.common import PendulumSim
from vcnode.systems.pendulum import Pendulum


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
    on_progress: Callable[[ReferenceResult], None] | None = None,
    excitation_steps: int | None = None,
) -> ReferenceResult:
    """The swing-up of :func:`run_mpc` solved with the true dynamics: the same start (hanging
    down at rest), the same ``excitation`` for the first ``excitation_steps`` (1 … 30, as the
    swing-up's; None: 30), then the box-constrained iLQR reference
    (:class:`vcnode.mpc.reference_ilqr.ILQRController`, horizon 24, the same stage cost) on the true g (m/s²), m (kg), l (m). ``sim``: the simulator the pendulum
    runs on (None: the exact Pendulum-v1 equations, :class:`vcnode.systems.pendulum.Pendulum`,
    which the MuJoCo simulator in ``compatible`` mode reproduces). ``on_step(t)`` (optional)
    is called after every step (progress bars), then ``on_progress(ReferenceResult)`` (optional)
    with the run so far (``t + 1`` steps; ``success`` False until the last step); then
    ``should_stop()`` is asked; True ends the run with ``cancelled=True`` and empty arrays."""
    from vcnode.mpc.closed_loop import EXCITATION_STEPS, run_batch
    from vcnode.mpc.excitation import make_excitation
    from vcnode.mpc.reference_ilqr import ILQRController

    n_exc = EXCITATION_STEPS if excitation_steps is None else excitation_steps
    if isinstance(n_exc, bool) or not isinstance(n_exc, int) or not 1 <= n_exc <= EXCITATION_STEPS:
        raise ValueError(f"excitation_steps: must be a whole number within 1–{EXCITATION_STEPS}, got {n_exc!r}")
    t_start = time.perf_counter()
    params = np.array([[g, m, l]], dtype=np.float64)
    start = np.array([[np.pi, 0.0]])
    if sim is not None:
        sim.set_params(float(g), float(m), float(l))  # validates before anything runs
    system = SimSystem(sim, start[0])
    excite = make_excitation(excitation, 1, int(seed), n_exc)
    base = dict(g=float(g), m=float(m), l=float(l), seed=int(seed), dt=float(Pendulum.dt), excitation=excitation,
                excitation_steps=n_exc)

    def after_step(t: int) -> None:
        if on_step is not None:
            on_step(t)
        if on_progress is not None:
            states, torques, costs = system.so_far()
            on_progress(ReferenceResult(states=states, torques=torques, costs=costs,
                                        success=len(torques) == steps and swing_up_success(states), **base))
        if should_stop is not None and should_stop():
            raise Stop

    try:
        episode = run_batch(system, params, start, ILQRController(params), steps=steps, excitation=excite,
                            on_step=after_step)
    except Stop:
        return ReferenceResult(states=np.zeros((0, 2)), torques=np.zeros((0, 1)), costs=np.zeros(0), success=False,
                               cancelled=True, **base)
    states = episode.state[0]
    states = np.stack([np.unwrap(states[:, 0]), states[:, 1]], axis=1)
    return ReferenceResult(states=states, torques=episode.u[0], costs=episode.cost[0], success=swing_up_success(states),
                           timings={"total": (time.perf_counter() - t_start) * 1000.0}, **base)
