"""The continuous-force ``cartpole`` is Gymnasium's CartPole, step for step."""

import numpy as np
import pytest
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from gym_cartpole import gym_env, gym_step

from vcnode.systems import get_system
from vcnode.systems.cartpole import MAX_FORCE

# (g, m_cart, m_pole, l = half-length)
PARAM_SETS = [(9.8, 1.0, 0.1, 0.5), (6.0, 1.4, 0.05, 0.3), (13.0, 0.5, 0.15, 0.75), (9.8, 0.45, 0.16, 0.2)]




def test_nominal_parameters_are_gymnasiums():
    env, system = CartPoleEnv(), get_system("cartpole")
    np.testing.assert_array_equal(system.nominal, [env.gravity, env.masscart, env.masspole, env.length])
    assert system.dt == env.tau and env.kinematics_integrator == "euler"
    assert system.action_high[0] == env.force_mag == MAX_FORCE


def test_cartpole_matches_gymnasium_step_for_step():
    rng = np.random.default_rng(0)
    system = get_system("cartpole")
    params = np.array(PARAM_SETS)
    state = system.initial_state(rng, len(params), mode="swingup")
    envs = [gym_env(p) for p in PARAM_SETS]
    for env, s in zip(envs, state):
        env.state = s.copy()
    for _ in range(200):
        force = rng.uniform(-15.0, 15.0, size=(len(params), 1))  # beyond ±10 on purpose
        state = system.step(state, force, params)
        reference = np.array([gym_step(env, float(np.clip(f, -MAX_FORCE, MAX_FORCE))) for env, f in zip(envs, force[:, 0])])
        np.testing.assert_allclose(state, reference, atol=1e-9, rtol=0)
    assert np.ptp(state[:, 2]) > 0.1  # the instances went their own ways


def test_batched_parameters_are_respected():
    rng = np.random.default_rng(1)
    system = get_system("cartpole")
    params = np.array(PARAM_SETS)
    state0 = system.initial_state(rng, 1, mode="swingup").repeat(len(params), axis=0)
    force = np.full((len(params), 1), 3.0)
    batched = system.step(state0, force, params)
    for i in range(len(params)):
        alone = system.step(state0[i : i + 1], force[i : i + 1], params[i : i + 1])
        np.testing.assert_array_equal(batched[i], alone[0])
    assert len(np.unique(batched[:, 1])) == len(params)  # same start, same push, different carts


def test_force_is_clipped_to_ten_newtons():
    system = get_system("cartpole")
    state, params = np.zeros((1, 4)), system.nominal_params(1)
    np.testing.assert_array_equal(system.step(state, np.array([[100.0]]), params), system.step(state, np.array([[10.0]]), params))
    assert system.step(state, np.array([[5.0]]), params)[0, 1] > 0  # a positive force pushes right


def test_swingup_start_hangs_down_and_stays_down_without_force():
    system = get_system("cartpole")
    state = system.initial_state(np.random.default_rng(2), 256, mode="swingup")
    obs = system.observe(state)
    assert np.all(obs[:, 2] < -0.99)  # cos θ ≈ -1: hanging down
    assert np.all(np.abs(state[:, [0, 1, 3]]) <= 0.05) and np.all(np.abs(state[:, 2] - np.pi) <= 0.05)
    np.testing.assert_array_equal(state, system.initial_state(np.random.default_rng(2), 256, mode="swingup"))
    params = system.nominal_params(len(state))
    for _ in range(200):  # hanging down is the stable equilibrium
        state = system.step(state, np.zeros((len(state), 1)), params)
    assert np.all(np.cos(state[:, 2]) < -0.95)
    assert np.allclose(system.initial_state(np.random.default_rng(2), 8, mode="default")[:, 2], np.pi, atol=0.05)


def test_gym_start_is_upright_and_falls():
    system = get_system("cartpole")
    state = system.initial_state(np.random.default_rng(3), 64, mode="gym")
    assert np.all(np.abs(state) <= 0.05)
    params = system.nominal_params(len(state))
    fell = np.zeros(len(state), dtype=bool)
    for _ in range(150):  # 3 s: upright is unstable
        state = system.step(state, np.zeros((len(state), 1)), params)
        fell |= np.cos(state[:, 2]) < 0.0
    assert fell.mean() > 0.9
    with pytest.raises(ValueError, match="start mode"):
        system.initial_state(np.random.default_rng(3), 2, mode="inverted")


def test_observation_mapping():
    system = get_system("cartpole")
    obs = system.observe(np.array([[0.3, -0.2, 0.0, 1.5], [-1.0, 0.4, np.pi, -2.0]]))
    np.testing.assert_allclose(obs, [[0.3, -0.2, 1.0, 0.0, 1.5], [-1.0, 0.4, -1.0, 0.0, -2.0]], atol=1e-12)


@pytest.mark.parametrize("column, value", [(0, -9.8), (1, 0.0), (2, np.nan), (3, np.inf)])
def test_bad_params_raise_value_error(column, value):
    system = get_system("cartpole")
    params = system.nominal_params(3)
    params[1, column] = value
    with pytest.raises(ValueError, match=system.param_names[column]):
        system.step(np.zeros((3, 4)), np.zeros((3, 1)), params)
