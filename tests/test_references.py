"""The true-dynamics references (energy shaping + LQR, iLQR) swing a pendulum up and hold it."""

import numpy as np
import pytest

from vcnode.mpc.closed_loop import excitation_actions, run_batch
from vcnode.mpc.energy_lqr import EnergyLQRController, pendulum_linearisation
from vcnode.mpc.pendulum.success import success_cadm, success_strict
from vcnode.mpc.reference_ilqr import ILQRController, _rollout
from vcnode.systems.pendulum import Pendulum


def _strict(ep):
    return success_strict(ep.theta, ep.state[..., 1])


@pytest.mark.closed_loop
@pytest.mark.parametrize("name", ["energy_lqr", "ilqr"])
def test_references_swing_up_a_nominal_pendulum_from_hanging_down(name):
    system = Pendulum()
    params = system.nominal_params(1)
    cls = {"energy_lqr": EnergyLQRController, "ilqr": ILQRController}[name]
    ep = run_batch(system, params, system.initial_state(None, 1, "down"), cls(params), steps=200,
                   excitation=excitation_actions(0, 1))
    assert _strict(ep).all() and success_cadm(ep.theta).all()
    assert ep.returns[0] > -1000  # a stuck pendulum costs ≈ π² per step: about -1970


@pytest.mark.closed_loop
def test_references_hold_randomised_instances_from_gym_starts():
    system = Pendulum()
    rng = np.random.default_rng(3)
    params = np.column_stack([rng.uniform(7, 13, 6), rng.uniform(0.7, 1.3, 6), rng.uniform(0.7, 1.3, 6)])
    s0 = system.initial_state(np.random.default_rng(4), 6, "gym")
    for ctrl in (EnergyLQRController(params), ILQRController(params)):
        ep = run_batch(system, params, s0, ctrl, steps=200)
        assert success_cadm(ep.theta).mean() >= 5 / 6, ctrl.name


def test_energy_lqr_gain_stabilises_the_linearisation():
    params = np.array([[10.0, 1.0, 1.0], [16.0, 1.6, 0.4], [4.0, 0.4, 1.6]])
    A, B = pendulum_linearisation(params)
    K = EnergyLQRController(params).K
    for i in range(3):
        assert np.abs(np.linalg.eigvals(A[i] - B[i] @ K[i])).max() < 1.0
        assert np.abs(np.linalg.eigvals(A[i])).max() > 1.0  # upright is unstable without it


def test_ilqr_plan_lowers_the_true_horizon_cost():
    params = Pendulum().nominal_params(3)
    state = np.array([[2.0, 0.0], [-1.0, 2.0], [3.0, -1.0]])
    ctrl = ILQRController(params)
    U = ctrl.plan(state, iterations=20)
    _, zero_cost = _rollout(state, np.zeros_like(U), params)
    _, plan_cost = _rollout(state, U, params)
    assert np.all(plan_cost < zero_cost) and np.all(np.abs(U) <= 2.0)
