"""Closed loops: the batched runner, the MuJoCo pendulum and Gymnasium's own Pendulum-v1
agree step for step; an identifying controller needs its excitation prefix. (The learned
MPC's own closed-loop cases are in ``test_closed_loop_regressions.py``.)"""

import gymnasium as gym
import numpy as np
import pytest

from vcnode.mpc.pendulum.success import success_strict
from vcnode.mpc.closed_loop import excitation_actions, run_batch, run_env_episode
from vcnode.mpc.energy_lqr import EnergyLQRController
from vcnode.mpc.tasks import latent_mpc
from vcnode.systems import get_system
from vcnode.systems.pendulum import Pendulum

pytestmark = pytest.mark.closed_loop

NOMINAL = np.array([[10.0, 1.0, 1.0]])
DOWN = np.array([[np.pi, 0.0]])


def _strict(ep) -> bool:
    return bool(success_strict(ep.theta, ep.state[..., 1])[0])


def test_gymnasium_pendulum_episode_matches_the_batched_runner():
    params = np.array([[9.0, 1.3, 0.8]])
    exc = excitation_actions(7, 1)
    env = gym.make("Pendulum-v1")
    ep_env = run_env_episode(env, params[0], DOWN[0], EnergyLQRController(params), steps=200, excitation=exc[0])
    ep_sim = run_batch(Pendulum(), params, DOWN, EnergyLQRController(params), steps=200, excitation=exc)
    env.close()
    # Gymnasium computes in float32 observations; returns agree closely
    np.testing.assert_allclose(ep_env.returns, ep_sim.returns, rtol=1e-4)
    np.testing.assert_allclose(ep_env.obs[0], ep_sim.obs[0], atol=1e-4)
    assert _strict(ep_env)


def test_mujoco_pendulum_closed_loop_matches_pendulum_v1():
    exc = excitation_actions(8, 2)
    params = np.vstack([NOMINAL, [[12.0, 0.8, 1.2]]])
    down = np.repeat(DOWN, 2, axis=0)
    ep_mj = run_batch(get_system("mujoco-pendulum"), params, down, EnergyLQRController(params), steps=200, excitation=exc)
    ep_pd = run_batch(Pendulum(), params, down, EnergyLQRController(params), steps=200, excitation=exc)
    np.testing.assert_allclose(ep_mj.theta, ep_pd.theta, atol=1e-3)
    assert success_strict(ep_mj.theta, ep_mj.state[..., 1]).all()


def test_identifying_controllers_need_the_excitation_prefix(shipped_predictor):
    ctrl = latent_mpc(shipped_predictor)
    with pytest.raises(ValueError, match="excitation"):
        run_batch(Pendulum(), NOMINAL, DOWN, ctrl, steps=40, excitation=None)
