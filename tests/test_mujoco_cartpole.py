"""The MuJoCo cart-pole: Gymnasium's CartPole (and ``systems/cartpole.py``) in "compatible" mode,
the rigid-body equations in "physical" mode, parameters that change at run time, offscreen
rendering."""

import numpy as np
import pytest
from gym_cartpole import gym_env, gym_step
from scipy.integrate import solve_ivp

from vcnode.data.randomize import sample_params
from vcnode.systems import get_system
from vcnode.systems.cartpole import MAX_FORCE, TAU, CartPole
from vcnode.systems.mujoco_cartpole import MujocoCartPole, MujocoCartPoleSim

# (g, m_cart, m_pole, l = half-length): nominal, and corners of the 0.4–1.6× range
PARAM_SETS = [(9.8, 1.0, 0.1, 0.5), (6.0, 1.4, 0.05, 0.3), (13.0, 0.5, 0.15, 0.75), (15.68, 0.4, 0.16, 0.2),
              (3.92, 1.6, 0.04, 0.8)]


def _params(seed: int) -> np.ndarray:
    """The corner sets and 5 instances drawn as the randomised family is, (10, 4)."""
    return np.concatenate([np.array(PARAM_SETS), sample_params(CartPole(), 5, np.random.default_rng(seed))])




def test_registered_and_shaped_like_the_cartpole():
    system = get_system("mujoco-cartpole")
    assert isinstance(system, MujocoCartPole) and system.mode == "compatible"
    reference = CartPole()
    assert system.dt == reference.dt == TAU and system.param_names == reference.param_names
    np.testing.assert_array_equal(system.nominal, reference.nominal)
    np.testing.assert_array_equal(system.action_high, [MAX_FORCE])


def test_compatible_mode_matches_the_cartpole_step_for_step():
    rng = np.random.default_rng(0)
    params = _params(1)
    reference, mujoco_cartpole = CartPole(), MujocoCartPole()
    state_ref = state_mj = reference.initial_state(rng, len(params), mode="swingup")
    one_step, drift = 0.0, 0.0
    for _ in range(200):
        force = rng.uniform(-15.0, 15.0, size=(len(params), 1))  # beyond ±10 on purpose
        # one step from the same state: only MuJoCo's arithmetic differs
        one_step = max(one_step, np.abs(mujoco_cartpole.step(state_ref, force, params)
                                        - reference.step(state_ref, force, params)).max())
        state_ref = reference.step(state_ref, force, params)
        state_mj = mujoco_cartpole.step(state_mj, force, params)
        drift = max(drift, np.abs(state_mj - state_ref).max())
    assert one_step < 1e-12, one_step
    assert drift < 1e-6, drift  # 4 s of a chaotic system grow the 1e-15 differences this far at most
    assert np.ptp(state_ref[:, 2]) > 0.5 and np.abs(state_ref[:, 3]).max() > 3  # the poles really swung


def test_compatible_mode_matches_gymnasiums_cartpole_env_step_for_step():
    rng = np.random.default_rng(2)
    params = _params(3)
    sim = MujocoCartPoleSim()
    for row in params:
        env = gym_env(row)
        sim.set_params(*row)
        start = np.array([rng.uniform(-0.5, 0.5), 0.0, np.pi + rng.uniform(-0.3, 0.3), 0.0])
        env.state = start.copy()
        state = sim.reset(start)
        worst = 0.0
        for _ in range(150):
            force = float(rng.uniform(-MAX_FORCE, MAX_FORCE))
            state = sim.step(force)
            worst = max(worst, np.abs(state - gym_step(env, force)).max())
        assert worst < 1e-6, (row, worst)


def test_the_batched_system_steps_like_the_single_instance_sim():
    rng = np.random.default_rng(4)
    params = np.array([[8.0, 1.3, 0.12, 0.35]])
    sim, system = MujocoCartPoleSim(params=tuple(params[0])), MujocoCartPole()
    state = np.array([[0.3, -0.2, 2.5, 1.0]])
    sim.reset(state[0])
    for _ in range(50):
        f = float(rng.uniform(-12, 12))
        state = system.step(state, np.array([[f]]), params)
        np.testing.assert_allclose(sim.step(f), state[0], atol=1e-12)


def test_parameters_changed_at_run_time_reach_the_dynamics():
    """Mid-episode changes of each parameter: the sim keeps its state and from then on steps as
    the equations with the new parameters."""
    rng = np.random.default_rng(5)
    sim, reference = MujocoCartPoleSim(), CartPole()
    state = sim.reset((0.1, 0.0, np.pi - 0.4, 0.0))
    for new in [(9.8, 1.0, 0.1, 0.5), (4.0, 1.0, 0.1, 0.5), (4.0, 1.6, 0.1, 0.5), (4.0, 1.6, 0.16, 0.5),
                (4.0, 1.6, 0.16, 0.25)]:
        sim.set_params(*new)
        np.testing.assert_array_equal(sim.state, state)  # a change keeps the state
        np.testing.assert_array_equal(sim.params, new)
        for _ in range(40):
            f = float(rng.uniform(-MAX_FORCE, MAX_FORCE))
            expected = reference.step(state[None], np.array([[f]]), np.array([new]))[0]
            state = sim.step(f)
            np.testing.assert_allclose(state, expected, atol=1e-11)
    # the same pushes with the old parameters would have gone elsewhere
    other = reference.step(state[None], np.array([[5.0]]), np.array([PARAM_SETS[0]]))[0]
    assert np.abs(sim.step(5.0) - other).max() > 1e-3


def _ode(g, m_cart, m_pole, l, force):  # noqa: E741
    """Gymnasium's continuous-time cart-pole for a held force: d/dt (x, ẋ, θ, θ̇)."""
    def f(_t, y):
        _, x_dot, theta, theta_dot = y
        total = m_cart + m_pole
        cos, sin = np.cos(theta), np.sin(theta)
        temp = (force + m_pole * l * theta_dot**2 * sin) / total
        theta_acc = (g * sin - cos * temp) / (l * (4.0 / 3.0 - m_pole * cos**2 / total))
        return [x_dot, temp - m_pole * l * theta_acc * cos / total, theta_dot, theta_acc]

    return f


def test_physical_mode_follows_the_rigid_body_equations_after_run_time_changes():
    rng = np.random.default_rng(6)
    sim = MujocoCartPoleSim(mode="physical")
    sim.step(3.0)  # run a little with the nominal parameters first
    for row in PARAM_SETS[1:]:
        sim.set_params(*row)
        state = sim.reset((rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi), rng.uniform(-2, 2)))
        for _ in range(40):
            f = float(rng.uniform(-MAX_FORCE, MAX_FORCE))
            exact = solve_ivp(_ode(*row, f), (0, TAU), state, rtol=1e-11, atol=1e-11).y[:, -1]
            state = sim.step(f)
            np.testing.assert_allclose(state, exact, atol=1e-6, rtol=0)


def test_pose_follows_the_state_and_the_half_length():
    sim = MujocoCartPoleSim(params=(9.8, 1.0, 0.1, 0.7))
    sim.reset((1.5, 0.0, np.pi / 2, 0.0))  # pole horizontal, pointing to +x
    pose = sim.pose()
    assert pose.cart[0] == pytest.approx(1.5) and pose.length == pytest.approx(1.4)
    np.testing.assert_allclose(pose.tip - pose.pivot, [1.4, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.com - pose.pivot, [0.7, 0.0, 0.0], atol=1e-12)


def _red(frame: np.ndarray) -> np.ndarray:
    """Pixels of the pole (the only red thing)."""
    f = frame.astype(int)
    return (f[..., 0] - f[..., 1] > 80) & (f[..., 0] - f[..., 2] > 60)


def _blue(frame: np.ndarray) -> np.ndarray:
    """Pixels of the cart (the only blue thing)."""
    f = frame.astype(int)
    return (f[..., 2] - f[..., 0] > 60) & (f[..., 2] > 120)


def test_renders_offscreen_and_the_image_follows_the_state_and_l():
    sim = MujocoCartPoleSim(width=320, height=240)
    try:
        frames = {}
        for x, l in [(0.0, 0.3), (0.0, 0.8), (1.5, 0.8)]:
            sim.set_params(9.8, 1.0, 0.1, l)
            sim.reset((x, 0.0, 0.0, 0.0))
            frame = sim.render()
            assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
            assert frame.std() > 5  # not blank
            frames[x, l] = frame
        assert _red(frames[0.0, 0.8]).sum() > 2.0 * _red(frames[0.0, 0.3]).sum() > 50  # a longer pole covers more
        centre = {k: np.nonzero(_blue(f))[1].mean() for k, f in frames.items()}
        assert _blue(frames[0.0, 0.8]).sum() > 50
        assert centre[1.5, 0.8] > centre[0.0, 0.8] + 30  # +x is to the right in the image
        # a pole leaning to +θ reaches to the right of the cart
        sim.reset((0.0, 0.0, 0.6, 0.0))
        assert np.nonzero(_red(sim.render()))[1].mean() > centre[0.0, 0.8] + 20
    finally:
        sim.close()


def test_bad_input_raises_value_error_and_loses_nothing():
    sim = MujocoCartPoleSim()
    with pytest.raises(ValueError, match="m_pole ="):
        sim.set_params(9.8, 1.0, -0.1, 0.5)
    with pytest.raises(ValueError, match="l ="):
        sim.set_params(9.8, 1.0, 0.1, 50.0)
    np.testing.assert_allclose(sim.params, [9.8, 1.0, 0.1, 0.5])  # a rejected change loses nothing
    with pytest.raises(ValueError, match="state"):
        sim.reset((1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="mode"):
        MujocoCartPole(mode="fast")
    params = CartPole().nominal_params(2)
    params[1, 0] = np.nan
    with pytest.raises(ValueError, match="g ="):
        MujocoCartPole().step(np.zeros((2, 4)), np.zeros((2, 1)), params)
    with pytest.raises(ValueError, match="expected state"):
        MujocoCartPole().step(np.zeros((2, 4)), np.zeros((3, 1)), CartPole().nominal_params(2))
