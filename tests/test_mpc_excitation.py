"""The closed loop's model-free excitations (vcnode.mpc.excitation): energy pumping does
positive work on the real pendulum and leaves it with more energy than Perlin torques, it gives the same episode through
Gymnasium's Pendulum-v1 as through the batched runner, and the shipped model swings a
nominal pendulum up after it, on the MuJoCo pendulum and on Pendulum-v1."""

import gymnasium as gym
import numpy as np
import pytest

from vcnode.data.randomize import sample_params
from vcnode.mpc.closed_loop import run_batch, run_env_episode
from vcnode.mpc.energy_lqr import EnergyLQRController
from vcnode.mpc.excitation import (
    EXCITATION_STEPS, EnergyPumpExcitation, OpenLoopExcitation, as_excitation, excitation_actions, make_excitation,
)
from vcnode.mpc.pendulum.success import success_cadm, success_strict
from vcnode.mpc.tasks import latent_mpc
from vcnode.systems import get_system
from vcnode.systems.pendulum import Pendulum

#: the nominal pendulum (g, m, l) and the start hanging down at rest (θ, θ̇)
NOMINAL = np.array([[10.0, 1.0, 1.0]])
DOWN = np.array([[np.pi, 0.0]])


def _strict(ep) -> bool:
    """The first episode of ``ep`` is held upright and still at its end (the strict rule)."""
    return bool(success_strict(ep.theta, ep.state[..., 1])[0])


class _Coast:
    """A controller that applies no torque (only the excitation acts)."""

    name = "coast"
    needs_history = False

    def reset(self, n=None):
        pass

    def act_batch(self, obs_history, u_history, obs):
        return np.zeros((len(obs), 1)), {}


def _energy(state, params):
    """Pendulum-v1 energy (J) of states (E, T, 2) for params (E, 3), upright θ = 0 at +m g l/2."""
    g, m, l = (params[:, i:i + 1] for i in range(3))
    return 0.5 * (m * l * l / 3.0) * state[..., 1] ** 2 + 0.5 * m * g * l * np.cos(state[..., 0])


def test_pump_torque_is_saturated_along_the_velocity_below_and_zero_above():
    pump = EnergyPumpExcitation()
    theta = np.array([np.pi, 2.5, -2.5, 1.0, -0.3, np.pi])
    theta_dot = np.array([0.0, -1.0, 2.0, 3.0, -3.0, -0.5])
    obs = np.stack([np.cos(theta), np.sin(theta), theta_dot], axis=1)
    np.testing.assert_array_equal(pump(0, obs)[:, 0], [2.0, -2.0, 2.0, 0.0, 0.0, -2.0])
    assert pump.steps == EXCITATION_STEPS


@pytest.mark.closed_loop
def test_pumping_raises_the_energy_of_real_pendulums_and_beats_perlin():
    system = Pendulum()
    n = 64
    params = sample_params(system, n, np.random.default_rng(3))
    state0 = system.initial_state(np.random.default_rng(4), n, "gym")
    pumped = run_batch(system, params, state0, _Coast(), steps=EXCITATION_STEPS,
                       excitation=make_excitation("pump", n, 0), history=0)
    perlin = run_batch(system, params, state0, _Coast(), steps=EXCITATION_STEPS,
                       excitation=make_excitation("perlin", n, 5), history=0)
    e = _energy(pumped.state, params)
    # the power u·θ̇ is never negative, so a swing ends with at least the energy it started
    # with, unless Pendulum-v1 clipped its speed at 8 rad/s (semi-implicit Euler's own energy
    # error is a few percent per step at speed and averages out over a swing)
    free = np.all(np.abs(pumped.state[..., 1]) < 8.0, axis=1)
    assert free.sum() > n // 2
    assert np.all(e[free, -1] - e[free, 0] > 0.0), (e[free, -1] - e[free, 0]).min()
    assert np.all(pumped.u[..., 0] * pumped.state[:, :-1, 1] >= 0.0)
    gain_pump = (e[:, -1] - e[:, 0]).mean()
    gain_perlin = (_energy(perlin.state, params)[:, -1] - e[:, 0]).mean()
    assert gain_pump > 0 and gain_pump > 2 * gain_perlin, (gain_pump, gain_perlin)


def test_open_loop_torques_pass_through_unchanged():
    torques = excitation_actions(2, 3)
    exc = as_excitation(torques)
    assert isinstance(exc, OpenLoopExcitation) and exc.steps == EXCITATION_STEPS
    np.testing.assert_array_equal(exc(4, np.zeros((3, 3))), torques[:, 4])
    assert as_excitation(None) is None
    with pytest.raises(ValueError, match="unknown excitation"):
        make_excitation("chirp", 1, 0)
    with pytest.raises(ValueError, match="E, steps, du"):
        OpenLoopExcitation(np.zeros((30, 1)))


@pytest.mark.closed_loop
def test_pumped_episode_is_the_same_through_gymnasium_and_the_batched_runner():
    params = np.array([[9.0, 1.3, 0.8]])
    env = gym.make("Pendulum-v1")
    ep_env = run_env_episode(env, params[0], DOWN[0], EnergyLQRController(params), steps=200,
                             excitation=EnergyPumpExcitation())
    env.close()
    ep_sim = run_batch(Pendulum(), params, DOWN, EnergyLQRController(params), steps=200,
                       excitation=EnergyPumpExcitation())
    np.testing.assert_allclose(ep_env.obs[0], ep_sim.obs[0], atol=1e-4)
    np.testing.assert_allclose(ep_env.u[0, :EXCITATION_STEPS], ep_sim.u[0, :EXCITATION_STEPS])
    assert np.abs(ep_sim.u[0, :EXCITATION_STEPS]).max() == 2.0


@pytest.fixture(scope="module")
def learned(shipped_predictor):
    """The default learned controller of the shipped model."""
    return latent_mpc(shipped_predictor)


@pytest.mark.closed_loop
def test_learned_mpc_swings_up_after_pumping_on_mujoco_pendulum(learned):
    ep = run_batch(get_system("mujoco-pendulum"), NOMINAL, DOWN, learned, steps=200,
                   excitation=EnergyPumpExcitation())
    assert _strict(ep), f"final |θ| {np.abs(ep.theta[0, -50:]).max():.3f}, return {ep.returns[0]:.1f}"
    assert not ep.used_safe_action[0, EXCITATION_STEPS:].any()


@pytest.mark.closed_loop
def test_learned_mpc_swings_up_after_pumping_on_gymnasium_pendulum_v1(learned):
    """Through Gymnasium's Pendulum-v1: the nominal pendulum and 7 within ±10 % of it, each
    pumped and then swung up; all by CaDM's rule, the nominal one and at least 6 more held by
    the strict one (the others a rate: see
    ``test_closed_loop_regressions.test_learned_mpc_swings_up_and_holds_on_gymnasium_pendulum_v1``)."""
    params = np.vstack([NOMINAL, NOMINAL * np.random.default_rng(0).uniform(0.9, 1.1, (7, 3))])
    env = gym.make("Pendulum-v1")
    eps = [run_env_episode(env, p, DOWN[0], learned, steps=200, excitation=EnergyPumpExcitation()) for p in params]
    env.close()
    assert all(success_cadm(ep.theta)[0] for ep in eps)
    final = [f"{np.abs(ep.theta[0, -50:]).max():.3f}" for ep in eps]
    assert _strict(eps[0]) and sum(_strict(ep) for ep in eps) >= 7, final
