"""The cart-pole swing-up task: its coordinates, cost and region, and the success rules on
hand-made traces whose outcome is known."""

import math

import numpy as np
import pytest

from vcnode.mpc.cartpole.success import (BALANCE_ANGLE, held, score_episodes, success_balance, success_swingup,
                                         up_time)
from vcnode.mpc.cartpole.task import TRACK_LIMIT, CartPoleSwingUp, swingup_cost
from vcnode.mpc.tasks import TASKS, controller_settings
from vcnode.systems.cartpole import CartPole

T = 500


def test_registered_for_both_cartpoles_with_the_systems_bounds_and_target():
    assert TASKS["cartpole"] is TASKS["mujoco-cartpole"] is CartPoleSwingUp
    task, system = CartPoleSwingUp(), CartPole()
    assert (task.obs_dim, task.act_dim) == (system.obs_dim, system.action_dim) == (5, 1)
    np.testing.assert_array_equal(task.u_low, [-10.0])
    np.testing.assert_array_equal(task.u_high, [10.0])
    np.testing.assert_array_equal(task.target, system.observe(np.zeros((1, 4)))[0])  # upright, centred, at rest
    np.testing.assert_array_equal(task.coordinates(task.target[None])[0], [[0, 0, 0, 0, 0]])
    _, settings_task = controller_settings({"position_weight": 0.2, "cart_speed_weight": 0.01}, "cartpole")
    np.testing.assert_allclose(settings_task.weights, [0.2, 1.0, 0.01, 0.01, 100.0])
    with pytest.raises(ValueError, match="speed_weight"):
        controller_settings({"speed_weight": -1.0}, "cartpole")
    with pytest.raises(ValueError, match="unknown MPC setting"):
        controller_settings({"pump_cap": 0.1}, "cartpole")  # a pendulum setting


def test_coordinates_and_their_jacobian_match_finite_differences():
    rng = np.random.default_rng(0)
    task = CartPoleSwingUp()
    state = rng.uniform(-3, 3, size=(20, 4))
    obs = CartPole().observe(state)
    obs[10:, 2:4] *= rng.uniform(0.5, 1.5, size=(10, 1))  # decoded observations leave the unit circle
    c, dc = task.coordinates(obs)
    np.testing.assert_allclose(c[:10], np.stack([state[:10, 0], np.arctan2(np.sin(state[:10, 2]), np.cos(state[:10, 2])),
                                                 state[:10, 1], state[:10, 3],
                                                 np.maximum(np.abs(state[:10, 0]) - 2.0, 0)], axis=1), atol=1e-12)
    assert (c[:, 4] > 0).any() and (c[:, 4] == 0).any()  # both sides of the wall are tested below
    h = 1e-6
    for j in range(5):
        step = np.zeros(5)
        step[j] = h
        numeric = task.difference(task.coordinates(obs + step)[0], task.coordinates(obs - step)[0]) / (2 * h)
        np.testing.assert_allclose(dc[:, :, j], numeric, atol=1e-6)
    assert task.angular.tolist() == [False, True, False, False, False]


def test_the_planned_cost_with_default_weights_is_the_tasks_cost():
    rng = np.random.default_rng(1)
    task = CartPoleSwingUp()
    state = rng.uniform(-2, 2, size=(50, 4))
    state[:, 2] = rng.uniform(-4 * np.pi, 4 * np.pi, 50)  # unwrapped angles
    force = rng.uniform(-10, 10, size=(50, 1))
    np.testing.assert_allclose(task.stage_cost(CartPole().observe(state), force), swingup_cost(state, force),
                               rtol=1e-12)
    # the formula written out, at one point: θ = 3π/2 wraps to -π/2
    one = swingup_cost(np.array([[1.0, 5.0, 1.5 * np.pi, 2.0]]), np.array([[30.0]]))  # the force is clipped to 10
    assert one[0] == pytest.approx((np.pi / 2) ** 2 + 0.1 + 0.04 + 0.1)
    # the cost's gradient along the coordinates is the residual's (Gauss–Newton's ‖√w diff‖²)
    _, dc = task.coordinates(CartPole().observe(state))
    x = CartPole().observe(state)
    grad = np.zeros_like(x)
    for j in range(5):
        step = np.zeros(5)
        step[j] = 1e-6
        grad[:, j] = (task.stage_cost(x + step, force) - task.stage_cost(x - step, force)) / 2e-6
    c = task.coordinates(x)[0]
    analytic = np.einsum("mp,mpj->mj", 2 * task.weights * task.difference(c, 0.0), dc)
    np.testing.assert_allclose(grad, analytic, atol=1e-5)
    assert task.cart_speed_weight == 0.0  # the cost has no ẋ term
    # beyond the wall's margin the plan pays track_weight (|x| − margin)² more; with weight 0 nothing
    out = np.array([[2.5, 0.0, 0.3, 0.0], [-3.0, 1.0, 2.0, 1.0]])
    f = np.zeros((2, 1))
    extra = task.stage_cost(CartPole().observe(out), f) - swingup_cost(out, f)
    np.testing.assert_allclose(extra, 100.0 * np.array([0.5, 1.0]) ** 2, rtol=1e-12)
    off = CartPoleSwingUp(track_weight=0.0)
    np.testing.assert_allclose(off.stage_cost(CartPole().observe(out), f), swingup_cost(out, f), rtol=1e-12)


def test_near_target_is_upright_slow_and_on_the_track():
    task = CartPoleSwingUp()
    obs = CartPole().observe(np.array([[0.0, 0.0, 0.0, 0.0], [2.0, 3.0, 0.19, 0.9], [0.0, 0.0, 0.21, 0.0],
                                       [0.0, 0.0, 0.0, 1.1], [2.5, 0.0, 0.0, 0.0], [0.0, 0.0, 2 * np.pi - 0.1, 0.0]]))
    assert task.near_target(obs).tolist() == [True, True, False, False, False, True]
    assert task.near_target(obs.reshape(2, 3, 5)).shape == (2, 3)


def _upright(E: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, θ, θ̇ of E episodes held at the centre for all 500 states."""
    return np.zeros((E, T)), np.zeros((E, T)), np.zeros((E, T))


def test_balance_rule_on_known_traces():
    x, th, _ = _upright()
    assert success_balance(x, th).tolist() == [True]
    assert BALANCE_ANGLE == pytest.approx(math.radians(12))
    cases = {"at the angle limit": (0, 250, BALANCE_ANGLE, True), "past it once": (0, 250, BALANCE_ANGLE + 1e-6, False),
             "past it on the other side": (0, 499, -0.25, False), "a full turn later": (0, 100, 2 * np.pi + 0.1, True),
             "at the track end": (1, 250, 2.4, True), "off the track once": (1, 250, 2.4001, False),
             "off the left end": (1, 0, -2.5, False)}
    for name, (which, t, value, expected) in cases.items():
        x, th, _ = _upright()
        (th if which == 0 else x)[0, t] = value
        assert success_balance(x, th)[0] == expected, name


def _swing(up_at: int = 150) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, θ, θ̇ of one episode that swings up from hanging down and is held from ``up_at`` on."""
    x, th, thd = np.zeros((1, T)), np.zeros((1, T)), np.zeros((1, T))
    th[0, :up_at] = np.linspace(np.pi, 0.5, up_at)
    thd[0, :up_at] = 3.0
    x[0, :up_at] = np.sin(np.linspace(0, 3 * np.pi, up_at))
    return x, th, thd


def test_swingup_rule_on_known_traces():
    assert success_swingup(*_swing()).tolist() == [True]
    assert success_swingup(*_swing(up_at=400)).tolist() == [True]  # held exactly the last 100 states
    assert success_swingup(*_swing(up_at=401)).tolist() == [False]
    cases = {"angle at 0.2": (1, 450, 0.2, True), "angle past 0.2": (1, 450, 0.2001, False),
             "wrapped angle": (1, 450, 4 * np.pi + 0.1, True), "speed just under 1": (2, 499, -0.999, True),
             "speed 1 at the last state": (2, 499, 1.0, False), "off the track while held": (0, 480, 2.41, False),
             "off the track during the swing": (0, 50, -2.5, False), "at the track end": (0, 50, 2.4, True),
             "fast but not yet held": (2, 399, 5.0, True), "down again before the end": (1, 499, np.pi, False)}
    for name, (which, t, value, expected) in cases.items():
        arrays = _swing()
        arrays[which][0, t] = value
        assert success_swingup(*arrays)[0] == expected, name
    several = [np.concatenate(parts) for parts in zip(_swing(), _swing(up_at=450))]
    assert success_swingup(*several).tolist() == [True, False]
    with pytest.raises(ValueError, match="one shape"):
        success_swingup(np.zeros((2, T)), np.zeros((2, T)), np.zeros((1, T)))


def test_up_time_is_when_the_pole_is_held_for_good():
    x, th, thd = _swing(up_at=200)
    th[0, 120] = thd[0, 120] = 0.0  # through the region once, early: not yet for good
    assert held(x, th, thd)[0, 120]
    assert up_time(x, th, thd)[0] == pytest.approx(201 * 0.02)
    x, th, thd = _swing()
    th[0, -1] = 1.0
    assert np.isnan(up_time(x, th, thd)[0])
    assert held(*_swing())[0, 150:].all() and not held(*_swing())[0, :150].any()


def test_score_takes_the_cost_before_each_step_and_the_rules_after_it():
    x, th, thd = _swing()
    state = np.zeros((1, T + 1, 4))
    state[0, 1:, 0], state[0, 1:, 2], state[0, 1:, 3] = x[0], th[0], thd[0]
    state[0, 0] = [3.0, 0.0, np.pi, 0.0]  # the start (off the track) is not judged ...
    force = np.full((1, T, 1), 25.0)  # ... clipped to 10 N: 0.1 per step
    score = score_episodes(state, force)
    assert score.swingup.tolist() == [True] and score.inside.tolist() == [True]
    assert score.balance.tolist() == [False]
    expected = swingup_cost(state[0, :-1], np.full((T, 1), 10.0)).sum()
    assert score.cost[0] == pytest.approx(expected)
    assert score.cost[0] == pytest.approx(np.pi**2 + 0.9 + 0.1 + swingup_cost(state[0, 1:-1], np.full((T - 1, 1), 10.0)).sum())
    state[0, -1, 2] = np.pi  # ... but the last state is judged, and costs nothing
    assert score_episodes(state, force).swingup.tolist() == [False]
    assert score_episodes(state, force).cost[0] == pytest.approx(expected)
    assert score.up_s[0] == pytest.approx(151 * 0.02) and score.max_abs_x[0] == pytest.approx(np.abs(x).max())
    with pytest.raises(ValueError, match="expected state"):
        score_episodes(state, force[:, 1:])


def test_balance_score_of_a_trace_that_falls():
    state = np.zeros((2, T + 1, 4))
    state[1, 300:, 2] = np.linspace(0.0, np.pi, T + 1 - 300)
    score = score_episodes(state, np.zeros((2, T, 1)))
    assert score.balance.tolist() == [True, False]
    assert TRACK_LIMIT == 2.4
