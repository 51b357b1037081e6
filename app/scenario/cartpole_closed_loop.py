"""What the cart-pole's swing-up and its true-dynamics reference share: the episode (500 steps
of 0.02 s from hanging down, 30 excitation steps), the single simulator seen as the closed
loop's batched system, the excitation and the success rule."""

from __future__ import annotations

import numpy as np

from app.scenario.cartpole_common import CartPoleSim
from app.scenario.model_read import step_one
from vcnode.mpc.cartpole.excitation import CartPoleExcitation
from vcnode.mpc.cartpole.success import CartPoleScore, score_episodes
from vcnode.mpc.cartpole.task import swingup_cost
from vcnode.systems.cartpole import CartPole

#: closed-loop steps of a swing-up episode (CartPole-v1's length), 0.02 s each
CARTPOLE_MPC_STEPS = 500
#: planning stages of the latent MPC (the task's stages are 2 control steps: 1 s ahead, as the evaluation)
CARTPOLE_MPC_HORIZON = 25
#: steps of the excitation before the controller acts (the window it identifies from)
CARTPOLE_EXCITATION_STEPS = 30
#: the start of every swing-up: the cart at the centre, the pole hanging down at rest
CARTPOLE_START = np.array([0.0, 0.0, np.pi, 0.0])
#: the success rule of the explorer's cart-pole swing-ups (:mod:`vcnode.mpc.cartpole.success`)
CARTPOLE_SUCCESS_RULE = ("swing-up: |θ| ≤ 0.2 rad, |θ̇| < 1 rad/s and |x| ≤ 2.4 m at each of the last 100 states, "
                         "the cart never off the ±2.4 m track")


class CartPoleSimSystem(CartPole):
    """A single-instance simulator seen as a batched cart-pole of E = 1 (the closed loop's
    input); keeps the trajectory it stepped. ``sim`` None: the exact equations
    (:class:`vcnode.systems.cartpole.CartPole`)."""

    def __init__(self, sim: CartPoleSim | None, state0: np.ndarray) -> None:
        self._sim = sim
        self.states: list[np.ndarray] = [np.asarray(state0, dtype=np.float64)]
        self.forces: list[float] = []

    def step(self, state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
        new = step_one(self._sim, super().step, state, action, params)
        self.states.append(new.copy())
        self.forces.append(float(action[0, 0]))
        return new[None]

    def so_far(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The trajectory after n steps: states (n+1, 4) (θ continuous), forces (n, 1) N and
        the task's stage costs (n,) of the state before each step."""
        states = np.asarray(self.states, dtype=np.float64).copy()
        states[:, 2] = np.unwrap(states[:, 2])
        forces = np.asarray(self.forces, dtype=np.float64).reshape(-1, 1)
        costs = np.asarray(swingup_cost(states[:-1], forces), dtype=np.float64).reshape(-1) if len(forces) \
            else np.zeros(0)
        return states, forces, costs


def cartpole_excitation_for(seed: int) -> CartPoleExcitation:
    """The first 30 steps' excitation of a swing-up (the family's nominal LQR near upright,
    sign-only pumping elsewhere, Perlin forces within ±2 N drawn from ``seed``), the same for
    the learned MPC and the reference."""
    return CartPoleExcitation(1, CARTPOLE_EXCITATION_STEPS, seed=int(seed))


def score(states: np.ndarray, forces: np.ndarray) -> CartPoleScore:
    """The evaluation's scores (:func:`vcnode.mpc.cartpole.success.score_episodes`) of one
    episode: ``states (T+1, 4)``, ``forces (T, 1)``."""
    return score_episodes(np.asarray(states, dtype=np.float64)[None], np.asarray(forces, dtype=np.float64)[None])


def unwrap_states(states: np.ndarray) -> np.ndarray:
    """States (T+1, 4) with θ made continuous."""
    out = np.asarray(states, dtype=np.float64).copy()
    out[:, 2] = np.unwrap(out[:, 2])
    return out
