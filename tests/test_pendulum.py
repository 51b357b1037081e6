"""The batched ``pendulum`` system is Gymnasium's Pendulum-v1, step for step."""

import gymnasium as gym
import numpy as np
import pytest

from vcnode.systems import get_system
from vcnode.systems.pendulum import MAX_SPEED, angle_normalize, pendulum_cost, theta_from_obs

# (g, m, l): nominal, random draws, and light short rods that hit the speed clip.
PARAM_SETS = [
    (10.0, 1.0, 1.0),
    (9.81, 0.7, 1.3),
    (14.0, 1.5, 0.6),
    (5.0, 0.4, 1.6),
    (16.0, 0.4, 0.4),
    (12.0, 0.5, 0.45),
]


def _gym_rollout(params, state0, actions):
    """Run Pendulum-v1 itself from state0 with g, m, l set on the unwrapped env."""
    env = gym.make("Pendulum-v1", g=params[0]).unwrapped
    env.reset(seed=0)
    env.m, env.l = params[1], params[2]
    env.state = np.array(state0, dtype=np.float64)
    states, rewards, obs = [], [], []
    for u in actions:
        ob, reward, *_ = env.step(np.array([u]))
        states.append(np.array(env.state))
        rewards.append(reward)
        obs.append(ob)
    return np.array(states), np.array(rewards), np.array(obs)


def test_pendulum_matches_gymnasium_step_for_step():
    rng = np.random.default_rng(0)
    system = get_system("pendulum")
    params = np.array(PARAM_SETS)
    state0 = system.initial_state(rng, len(params), mode="gym")
    actions = rng.uniform(-4.0, 4.0, size=(200, len(params)))  # beyond ±2 on purpose

    ours = np.empty((200, len(params), 2))
    costs = np.empty((200, len(params)))
    state = state0
    for t in range(200):
        costs[t] = pendulum_cost(state, actions[t][:, None])
        state = system.step(state, actions[t][:, None], params)
        ours[t] = state

    clipped = 0
    for i, p in enumerate(PARAM_SETS):
        ref_states, ref_rewards, ref_obs = _gym_rollout(p, state0[i], actions[:, i])
        np.testing.assert_allclose(ours[:, i], ref_states, atol=1e-6, rtol=0)
        np.testing.assert_allclose(costs[:, i], -ref_rewards, atol=1e-6, rtol=0)
        np.testing.assert_allclose(system.observe(ours[:, i]), ref_obs, atol=1e-6, rtol=0)
        clipped += int(np.sum(np.abs(ref_states[:, 1]) == MAX_SPEED))
    assert clipped > 10, "the comparison must exercise Pendulum-v1's speed clip"


def test_start_modes():
    system = get_system("pendulum")
    gym_states = system.initial_state(np.random.default_rng(1), 500, mode="gym")
    assert gym_states.shape == (500, 2)
    assert np.all(np.abs(gym_states[:, 0]) <= np.pi) and np.all(np.abs(gym_states[:, 1]) <= 1.0)
    assert gym_states[:, 0].std() > 1.5  # spread over the circle, not a point
    np.testing.assert_array_equal(gym_states, system.initial_state(np.random.default_rng(1), 500, mode="gym"))
    np.testing.assert_array_equal(system.initial_state(np.random.default_rng(1), 3, mode="down"), [[np.pi, 0.0]] * 3)
    with pytest.raises(ValueError, match="start mode"):
        system.initial_state(np.random.default_rng(1), 3, mode="sideways")


def test_observation_mapping():
    system = get_system("pendulum")
    state = np.array([[0.0, 0.5], [np.pi / 2, -1.0], [np.pi, 2.0], [-3.0 * np.pi / 4, 0.0]])
    obs = system.observe(state)
    np.testing.assert_allclose(obs[0], [1.0, 0.0, 0.5], atol=1e-12)  # upright
    np.testing.assert_allclose(obs[1], [0.0, 1.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(obs[2], [-1.0, 0.0, 2.0], atol=1e-12)  # hanging down
    np.testing.assert_allclose(angle_normalize(theta_from_obs(obs) - state[:, 0]), 0.0, atol=1e-9)
    assert np.all(np.abs(theta_from_obs(obs)) <= np.pi)
