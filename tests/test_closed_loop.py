"""Closed loops: the batched runner, the MuJoCo pendulum and Gymnasium's own Pendulum-v1
agree step for step; the learned latent MPC (shipped checkpoint) swings a nominal pendulum
up from hanging down and holds it, on mujoco-pendulum and on Gymnasium's Pendulum-v1.

The swing-up depends on the 30-step excitation the model identifies from. With the shipped
model (on-policy fine-tuned) and the controller's defaults a nominal pendulum hanging down was
swung up and held (strict rule) after all 12 excitation seeds 0–11; the previous model did
so after 5 (7 with today's offset-free correction) (measured 2026-12-13); with the planned
speed weight 0.035 and three SQP iterations still all 12 (2026-12-14). The single-episode test on
mujoco-pendulum uses seed 1, the Gymnasium one seeds 0–5 (at least 5 held); the batch test
asserts at least 10 of the 12 seeds succeed. These tests keep the Perlin excitation;
``test_mpc_excitation.py`` runs the default energy pumping."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from test_controllers import shipped_predictor
from vcnode.evaluate.control import success_strict
from vcnode.mpc.closed_loop import excitation_actions, run_batch, run_env_episode
from vcnode.mpc.energy_lqr import EnergyLQRController
from vcnode.systems import get_system
from vcnode.systems.pendulum import Pendulum

torch.set_num_threads(1)  # 2 shared cores: more threads only contend

NOMINAL = np.array([[10.0, 1.0, 1.0]])
DOWN = np.array([[np.pi, 0.0]])
#: excitation seed of the single-episode swing-up tests (see the module docstring)
SWING_SEED = 1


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


def test_identifying_controllers_need_the_excitation_prefix():
    from vcnode.mpc.controllers import LatentMPCController

    ctrl = LatentMPCController(shipped_predictor())
    with pytest.raises(ValueError, match="excitation"):
        run_batch(Pendulum(), NOMINAL, DOWN, ctrl, steps=40, excitation=None)


@pytest.fixture(scope="module")
def learned():
    from vcnode.mpc.controllers import LatentMPCController

    return LatentMPCController(shipped_predictor())


def test_learned_mpc_swings_up_and_holds_on_mujoco_pendulum(learned):
    ep = run_batch(get_system("mujoco-pendulum"), NOMINAL, DOWN, learned, steps=200,
                   excitation=excitation_actions(SWING_SEED, 1))
    assert _strict(ep), f"final |θ| {np.abs(ep.theta[0, -50:]).max():.3f}, return {ep.returns[0]:.1f}"
    assert not ep.used_safe_action[0, 30:].any()


def test_learned_mpc_swings_up_and_holds_on_gymnasium_pendulum_v1(learned):
    """Through Gymnasium's own ``reset``/``step`` (float32 observations): a nominal pendulum
    after each of 6 excitation seeds. A rate, not one episode: near upright the closed loop
    can settle either still or into a slow ±0.15 rad cycle, and which one a single episode
    ends in can turn on the last bits of the arithmetic (it did between two CPUs)."""
    env = gym.make("Pendulum-v1")
    eps = [run_env_episode(env, NOMINAL[0], DOWN[0], learned, steps=200, excitation=excitation_actions(s, 1)[0])
           for s in range(6)]
    env.close()
    ok = [_strict(ep) for ep in eps]
    assert sum(ok) >= 5, [f"{np.abs(ep.theta[0, -50:]).max():.3f}" for ep in eps]


def test_learned_mpc_swing_up_rate_over_excitation_seeds(learned):
    seeds = range(12)
    exc = np.concatenate([excitation_actions(s, 1) for s in seeds])
    n = len(exc)
    ep = run_batch(Pendulum(), np.repeat(NOMINAL, n, 0), np.repeat(DOWN, n, 0), learned, steps=200, excitation=exc)
    ok = success_strict(ep.theta, ep.state[..., 1])
    assert ok.sum() >= 10, f"strict successes {ok.astype(int)}"
