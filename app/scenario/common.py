"""What both scenarios share: the pendulum family's constants, the simulator they drive, the
training range, and the angle and observation conversions.

Units: angles in rad, angular speed in rad/s, torque in N·m, time in s; g in m/s², m in kg,
l in m. Observations are ``(cos θ, sin θ, θ̇)``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from vcnode.data.randomize import TRUNCATE
from vcnode.systems.pendulum import angle_normalize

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


def continue_angle(theta: np.ndarray, theta_prev: float) -> np.ndarray:
    """Unwrap a wrapped angle series (T,) so it starts within π of ``theta_prev``."""
    first = theta_prev + angle_normalize(np.asarray(theta[:1]) - theta_prev)
    return np.unwrap(np.concatenate([first, theta[1:]]))


def simulate(sim: PendulumSim, state: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """States after each torque, (T, 2), starting the simulator at ``state`` (2,)."""
    sim.reset(np.asarray(state, dtype=np.float64))
    return np.array([sim.step(float(u)) for u in np.asarray(torques).reshape(-1)], dtype=np.float64)


def observe(states: np.ndarray) -> np.ndarray:
    """(…, 2) (θ, θ̇) -> (…, 3) (cos θ, sin θ, θ̇)."""
    return np.stack([np.cos(states[..., 0]), np.sin(states[..., 0]), states[..., 1]], axis=-1)
