"""Gymnasium's own ``CartPoleEnv`` as a reference for the cart-pole tests: set to parameters,
stepped with a continuous force through its own equations."""

import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleEnv


def gym_step(env: CartPoleEnv, force: float) -> np.ndarray:
    """Gymnasium's own step with force ``force``: action 1 pushes with +force_mag, 0 with -force_mag."""
    env.force_mag = abs(force)
    env.steps_beyond_terminated = None  # we ignore termination: keep Gymnasium quiet
    env.step(1 if force >= 0 else 0)
    return np.array(env.state)


def gym_env(params) -> CartPoleEnv:
    """A reset ``CartPoleEnv`` with ``params = (g, m_cart, m_pole, l)``."""
    env = CartPoleEnv()
    env.reset(seed=0)
    env.gravity, env.masscart, env.masspole, env.length = params
    env.total_mass = env.masspole + env.masscart  # derived in __init__: keep them consistent
    env.polemass_length = env.masspole * env.length
    return env
