"""The cart-pole's true-dynamics references (energy shaping + LQR catch, iLQR) swing randomised
instances up from hanging down; the same energy + LQR given only the nominal parameters does not."""

import numpy as np
import pytest

from vcnode.data.randomize import sample_params
from vcnode.mpc.cartpole.dynamics import euler_jacobians, euler_step, pole_energy, upright_linearisation
from vcnode.mpc.cartpole.energy_lqr import CartPoleEnergyLQR
from vcnode.mpc.cartpole.ilqr import CartPoleILQR, CartPoleILQRConfig, rollout
from vcnode.mpc.cartpole.success import BALANCE_ANGLE, score_episodes
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.task import wrap_angle
from vcnode.systems.cartpole import CartPole
from vcnode.systems.mujoco_cartpole import MujocoCartPole

STEPS = 500
#: heavy, light, slow and fast corners of the 0.4–1.6× range (g, m_cart, m_pole, l)
CORNERS = np.array([(6.0, 1.4, 0.05, 0.3), (13.0, 0.5, 0.15, 0.75), (15.68, 0.4, 0.16, 0.2), (3.92, 1.6, 0.04, 0.8),
                    (15.68, 1.6, 0.16, 0.8), (3.92, 0.4, 0.04, 0.2)])


def _instances(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` randomised instances drawn as the family is, and their hanging-down starts."""
    system = CartPole()
    return sample_params(system, n, np.random.default_rng(seed)), system.initial_state(np.random.default_rng(seed + 100), n)


def _score(system, params, state0, controller):
    ep = run_batch(system, params, state0, controller, steps=STEPS)
    return score_episodes(ep.state, ep.u)


def test_the_references_equations_are_the_cartpoles_with_exact_jacobians():
    rng = np.random.default_rng(0)
    params, _ = _instances(8, 0)
    state = rng.uniform(-3, 3, size=(8, 4))
    force = rng.uniform(-10, 10, size=8)
    np.testing.assert_allclose(euler_step(state, force, params), CartPole().step(state, force[:, None], params), atol=1e-13)
    A, B = euler_jacobians(state, force, params)
    h = 1e-6
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        np.testing.assert_allclose(A[..., j], (euler_step(state + e, force, params) - euler_step(state - e, force, params)) / (2 * h),
                                   atol=1e-7)
    np.testing.assert_allclose(B, (euler_step(state, force + h, params) - euler_step(state, force - h, params)) / (2 * h), atol=1e-7)
    # energy relative to upright at rest, in m g l: -2 hanging down at rest, 0 upright at rest
    np.testing.assert_allclose(pole_energy(np.array([[0, 0, np.pi, 0], [1, 2, 0, 0]]), CartPole().nominal_params(2)), [-2, 0],
                               atol=1e-12)


def test_the_catch_gain_stabilises_the_upright_linearisation():
    params = np.concatenate([CartPole().nominal_params(1), CORNERS])
    A, B = upright_linearisation(params)
    K = CartPoleEnergyLQR(params).K
    for i in range(len(params)):
        assert np.abs(np.linalg.eigvals(A[i])).max() > 1.0  # upright is unstable without it
        assert np.abs(np.linalg.eigvals(A[i] - B[i] @ K[i])).max() < 1.0


@pytest.mark.closed_loop
def test_energy_lqr_swings_up_randomised_and_corner_instances_and_keeps_to_the_track():
    params, state0 = _instances(10, 1)
    params = np.concatenate([params, CORNERS])
    state0 = np.concatenate([state0, CartPole().initial_state(np.random.default_rng(2), len(CORNERS))])
    score = _score(CartPole(), params, state0, CartPoleEnergyLQR(params))
    assert score.swingup.all(), np.nonzero(~score.swingup)[0]
    assert np.all(score.max_abs_x < 2.4) and np.all(score.up_s < 6.0)
    assert not score.balance.any()  # from hanging down the pole is never within 12° throughout


@pytest.mark.closed_loop
def test_energy_lqr_with_the_nominal_parameters_drops_odd_instances():
    params, state0 = CORNERS, CartPole().initial_state(np.random.default_rng(3), len(CORNERS))
    true = _score(CartPole(), params, state0, CartPoleEnergyLQR(params))
    nominal = _score(CartPole(), params, state0, CartPoleEnergyLQR(CartPole().nominal_params(len(params))))
    assert true.swingup.all()
    assert (~nominal.swingup).sum() >= 2, nominal.swingup  # the same law, only the parameters differ
    assert nominal.cost.mean() > 1.3 * true.cost.mean()


@pytest.mark.closed_loop
def test_energy_lqr_swings_up_the_mujoco_cartpole():
    system = MujocoCartPole()
    params = np.array([[9.8, 1.0, 0.1, 0.5], [12.0, 0.6, 0.14, 0.35]])
    score = _score(system, params, system.initial_state(np.random.default_rng(4), 2), CartPoleEnergyLQR(params))
    assert score.swingup.all()


@pytest.mark.closed_loop
def test_energy_lqr_balances_from_cartpole_v1s_starts():
    params, _ = _instances(8, 5)
    state0 = CartPole().initial_state(np.random.default_rng(6), 8, mode="gym")
    score = _score(CartPole(), params, state0, CartPoleEnergyLQR(params))
    assert score.balance.all() and score.swingup.all()


@pytest.mark.closed_loop
def test_ilqr_swings_up_randomised_instances_cheaper_than_energy_lqr():
    params, state0 = _instances(3, 7)
    params = np.concatenate([params, CORNERS[2:3]])  # and a light, short, fast one
    state0 = np.concatenate([state0, CartPole().initial_state(np.random.default_rng(8), 1)])
    ilqr = _score(CartPole(), params, state0, CartPoleILQR(params, horizon=80))
    energy = _score(CartPole(), params, state0, CartPoleEnergyLQR(params))
    assert ilqr.swingup.all(), ilqr.swingup
    assert ilqr.cost.mean() < energy.cost.mean()


def test_ilqr_plan_lowers_the_true_horizon_cost_within_the_bounds():
    params = np.concatenate([CartPole().nominal_params(1), CORNERS[:2]])
    state = np.array([[0.0, 0.0, np.pi, 0.0], [0.5, -1.0, 2.0, 1.0], [-1.0, 0.0, 0.3, -2.0]])
    controller = CartPoleILQR(params, horizon=40)
    U = controller.plan(state, iterations=15)
    assert U.shape == (3, 40) and np.all(np.abs(U) <= 10.0)
    _, zero_cost = rollout(state, np.zeros_like(U), params, controller.config)
    _, plan_cost = rollout(state, U, params, controller.config)
    assert np.all(plan_cost < zero_cost)
    np.testing.assert_allclose(plan_cost, controller.cost)
    u, _ = controller.act_batch(None, None, CartPole().observe(state))  # the controller's interface
    assert u.shape == (3, 1) and np.all(np.abs(u) <= 10.0)


def test_ilqr_first_plan_from_cartpole_v1s_starts_keeps_the_pole_up():
    """From near upright the zero plan lets the pole fall; iLQR started there alone can settle
    for a full turn (the negative control), the LQR start does not."""
    params, _ = _instances(40, 9)
    state = CartPole().initial_state(np.random.default_rng(10), 40, mode="gym")
    fell = {}
    for lqr_start in (False, True):
        controller = CartPoleILQR(params, config=CartPoleILQRConfig(lqr_start=lqr_start))
        X, _ = rollout(state, controller.plan(state, iterations=30), params, controller.config)
        fell[lqr_start] = np.abs(wrap_angle(X[..., 2])).max(axis=1) > BALANCE_ANGLE
    assert fell[False].any() and not fell[True].any(), fell


def test_bad_parameters_raise_value_error():
    with pytest.raises(ValueError, match="m_pole"):
        CartPoleEnergyLQR(np.array([[9.8, 1.0, -0.1, 0.5]]))
    with pytest.raises(ValueError, match="horizon"):
        CartPoleILQR(CartPole().nominal_params(1), horizon=0)
