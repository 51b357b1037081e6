"""What the swing-up and its true-dynamics reference share: the episode's length and horizon,
the single simulator seen as the closed loop's batched system, the stop signal and the
success rule."""

from __future__ import annotations

import numpy as np

from app.scenario.common import PendulumSim
from app.scenario.model_read import step_one
from vcnode.systems.pendulum import Pendulum, angle_normalize, pendulum_cost

#: MPC horizon (control steps) of the explorer's swing-up, as the paper
MPC_HORIZON = 24
#: closed-loop steps of a swing-up episode, as Pendulum-v1's time limit
MPC_STEPS = 200


class Stop(Exception):
    """Raised inside the closed loop when ``should_stop()`` says so."""


class SimSystem(Pendulum):
    """A single-instance simulator seen as a batched system of E = 1 (the closed loop's input);
    keeps the trajectory it stepped (``states``, ``torques``) for streaming. ``sim`` None: the
    exact Pendulum-v1 equations (:class:`vcnode.systems.pendulum.Pendulum`)."""

    def __init__(self, sim: PendulumSim | None, state0: np.ndarray) -> None:
        self._sim = sim
        self.states: list[np.ndarray] = [np.asarray(state0, dtype=np.float64)]
        self.torques: list[float] = []

    def step(self, state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
        new = step_one(self._sim, super().step, state, action, params)
        self.states.append(new.copy())
        self.torques.append(float(action[0, 0]))
        return new[None]

    def so_far(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The trajectory after n steps: states (n+1, 2) (θ continuous, rad; θ̇ rad/s),
        torques (n, 1) N·m and the stage costs (n,) of the state before each step."""
        raw = np.asarray(self.states, dtype=np.float64)
        states = np.stack([np.unwrap(raw[:, 0]), raw[:, 1]], axis=1)
        torques = np.asarray(self.torques, dtype=np.float64).reshape(-1, 1)
        costs = np.asarray(pendulum_cost(raw[:-1], torques), dtype=np.float64).reshape(-1)
        return states, torques, costs


#: the success rule of the explorer's swing-ups
SUCCESS_RULE = "strict: |θ| < 0.1 rad and |θ̇| < 0.5 rad/s at each of the last 50 states"


def swing_up_success(states: np.ndarray) -> bool:
    """The evaluation's strict rule (:func:`vcnode.mpc.pendulum.success.success_strict`) on the
    closed-loop states (T+1, 2), θ wrapped to [-π, π)."""
    from vcnode.mpc.pendulum.success import success_strict

    theta = angle_normalize(np.asarray(states[:, 0], dtype=np.float64))
    return bool(success_strict(theta[None], np.asarray(states[:, 1], dtype=np.float64)[None])[0])
