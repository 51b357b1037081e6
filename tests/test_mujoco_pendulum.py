"""The MuJoCo pendulum: Pendulum-v1 in "compatible" mode, a physical rod in "physical" mode,
parameters that change at run time, and the Gymnasium environment around it."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vcnode.systems import get_system
from vcnode.systems.gym_env import ENV_ID
from vcnode.systems.mujoco_pendulum import MujocoPendulum, MujocoPendulumSim
from vcnode.systems.pendulum import MAX_SPEED, pendulum_cost


def test_compatible_mode_matches_pendulum_over_200_steps():
    rng = np.random.default_rng(0)
    random_params = np.stack([rng.uniform(4, 16, 6), rng.uniform(0.4, 1.6, 6), rng.uniform(0.4, 1.6, 6)], axis=1)
    clip_params = np.array([[16.0, 0.4, 0.4], [12.0, 0.5, 0.45]])  # light short rods: fast spins
    params = np.concatenate([random_params, clip_params])
    reference, mujoco_pendulum = get_system("pendulum"), get_system("mujoco-pendulum")
    assert isinstance(mujoco_pendulum, MujocoPendulum) and mujoco_pendulum.mode == "compatible"

    state_ref = state_mj = reference.initial_state(rng, len(params), mode="gym")
    max_error, clip_hits = np.zeros(len(params)), np.zeros(len(params), dtype=int)
    for _ in range(200):
        action = rng.uniform(-3.0, 3.0, size=(len(params), 1))
        state_ref = reference.step(state_ref, action, params)
        state_mj = mujoco_pendulum.step(state_mj, action, params)
        max_error = np.maximum(max_error, np.abs(state_mj[:, 0] - state_ref[:, 0]))
        clip_hits += np.abs(state_mj[:, 1]) == MAX_SPEED
    assert np.all(max_error < 1e-3), max_error
    assert np.all(clip_hits[-2:] > 5), f"the fast rods must hit the speed clip: {clip_hits}"


def test_single_instance_sim_steps_like_the_batched_system():
    rng = np.random.default_rng(1)
    sim, system = MujocoPendulumSim(), MujocoPendulum()
    params = np.array([[8.0, 1.3, 0.7]])
    sim.set_params(*params[0])
    state = np.array([[2.5, -0.5]])
    sim.reset(state[0])
    for _ in range(50):
        u = rng.uniform(-2.5, 2.5)
        state = system.step(state, np.array([[u]]), params)
        np.testing.assert_allclose(sim.step(u), state[0], atol=1e-12)


def _rod_ode(g, m, l, torque):
    def f(_t, y):
        return [y[1], 3 * g / (2 * l) * np.sin(y[0]) + 3 / (m * l * l) * torque]

    return f


def test_physical_mode_follows_the_rigid_rod_equation_after_run_time_changes():
    """Each of g, m, l reaches the dynamics: compare with θ̈ = 3g/(2l) sin θ + 3τ/(m l²)."""
    rng = np.random.default_rng(2)
    sim = MujocoPendulumSim(mode="physical")
    sim.step(1.0)  # run a little with the nominal parameters first
    for g, m, l in [(9.81, 2.0, 0.5), (5.0, 0.5, 1.5), (14.0, 1.2, 0.8)]:
        sim.set_params(g, m, l)
        state = sim.reset((rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1)))
        for _ in range(40):
            u = rng.uniform(-2, 2)
            exact = solve_ivp(_rod_ode(g, m, l, u), (0, sim_dt()), state, rtol=1e-11, atol=1e-11).y[:, -1]
            state = sim.step(u)
            np.testing.assert_allclose(state, exact, atol=1e-6, rtol=0)


def sim_dt() -> float:
    return MujocoPendulum.dt


def _period(theta: np.ndarray, dt: float) -> float:
    """Mean period (s) from the upward zero crossings of θ - π, linearly interpolated."""
    x = theta - np.pi
    idx = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    crossings = (idx + x[idx] / (x[idx] - x[idx + 1])) * dt
    assert len(crossings) >= 3
    return float(np.mean(np.diff(crossings)))


def test_small_swing_has_the_period_of_a_rod_after_changing_l_and_m():
    sim = MujocoPendulumSim(mode="physical", params=(9.81, 1.0, 1.0))
    g = 9.81
    measured = {}
    for m, l in [(1.0, 1.0), (2.5, 0.4), (0.6, 1.6)]:
        sim.set_params(g, m, l)
        sim.reset((np.pi + 0.05, 0.0))
        theta = np.array([sim.step(0.0)[0] for _ in range(200)])  # 10 s
        expected = 2 * np.pi * np.sqrt(2 * l / (3 * g))
        measured[(m, l)] = _period(theta, sim_dt())
        assert abs(measured[(m, l)] / expected - 1) < 0.01, (m, l, measured[(m, l)], expected)
        # the geometry follows l: the drawn rod ends l from the pivot, its centre of mass at l/2
        pose = sim.pose()
        assert np.linalg.norm(pose.tip - pose.pivot) == pytest.approx(l)
        assert np.linalg.norm(pose.com - pose.pivot) == pytest.approx(l / 2)
        assert pose.length == pytest.approx(l)
    assert measured[(0.6, 1.6)] > 1.9 * measured[(2.5, 0.4)]  # sqrt(4) = 2: the period moved with l


def test_gym_env_resets_with_params_steps_like_pendulum_and_truncates():
    env = gym.make(ENV_ID)
    rng = np.random.default_rng(3)
    params = np.array([[7.0, 1.4, 0.6]])
    obs, info = env.reset(seed=0, options={"g": 7.0, "m": 1.4, "l": 0.6, "state": (3.0, 0.2)})
    np.testing.assert_allclose(info["params"], params[0])
    np.testing.assert_allclose(obs, [np.cos(3.0), np.sin(3.0), 0.2], atol=1e-6)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    reference, state = get_system("pendulum"), np.array([[3.0, 0.2]])
    for t in range(200):
        u = rng.uniform(-2, 2, size=1).astype(np.float32)
        expected_reward = -pendulum_cost(state, u[None])[0]
        state = reference.step(state, u[None].astype(np.float64), params)
        obs, reward, terminated, truncated, _ = env.step(u)
        np.testing.assert_allclose(obs, reference.observe(state)[0], atol=1e-4)
        assert reward == pytest.approx(expected_reward, abs=1e-6)
        assert not terminated and truncated == (t == 199)
    # parameters not given keep their value; a reset without a state draws one from the seed
    _, info = env.reset(seed=5, options={"l": 1.2})
    np.testing.assert_allclose(info["params"], [7.0, 1.4, 1.2])
    env.close()


def test_gym_env_renders_offscreen_and_the_image_follows_l():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    frames = {}
    for l in (0.5, 1.8):
        env.reset(seed=0, options={"l": l, "state": (0.6, 0.0)})
        frame = env.render()
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
        assert frame.std() > 5  # not blank
        red = (frame[..., 0].astype(int) - frame[..., 1] > 80).sum()  # the rod is the only red thing
        assert red > 50
        frames[l] = (frame, red)
    assert np.abs(frames[0.5][0].astype(int) - frames[1.8][0]).mean() > 0.5
    assert frames[1.8][1] > 2.5 * frames[0.5][1]  # a longer rod covers more pixels
    env.close()


@pytest.mark.parametrize(
    "options, name",
    [({"l": -1.0}, "l"), ({"g": 0.0}, "g"), ({"m": float("nan")}, "m"), ({"l": 50.0}, "l"), ({"mass": 1.0}, "mass")],
)
def test_bad_params_raise_value_error(options, name):
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match=name):
        env.reset(options=options)
    env.close()


def test_bad_input_to_sim_and_system_raises_value_error():
    sim = MujocoPendulumSim()
    with pytest.raises(ValueError, match="m ="):
        sim.set_params(10.0, -1.0, 1.0)
    np.testing.assert_allclose(sim.params, [10.0, 1.0, 1.0])  # a rejected change loses nothing
    with pytest.raises(ValueError, match="state"):
        sim.reset((1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="mode"):
        MujocoPendulum(mode="fast")
    with pytest.raises(ValueError, match="g ="):
        MujocoPendulum().step(np.zeros((2, 2)), np.zeros((2, 1)), np.array([[10.0, 1, 1], [-10.0, 1, 1]]))


def test_importing_the_system_module_registers_the_env():
    code = "import gymnasium, vcnode.systems.mujoco_pendulum as m; assert m.ENV_ID in gymnasium.registry"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
