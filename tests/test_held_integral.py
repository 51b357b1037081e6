"""Integral action while held (``LatentMPCConfig.held_integral_gain``): a torque bias that
grows with the sum of the angles observed while held, reset when the instance leaves the
held region and never larger than ``held_integral_limit``; in closed loop it walks pendulums
that the plain controller holds still off upright back to upright."""

import numpy as np
import pytest

from vcnode.evaluate.control import ControlEvalConfig, draw_instances, episode_excitation, success_strict
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.controllers import LatentMPCConfig, LatentMPCController, mpc_config
from vcnode.systems.pendulum import Pendulum

from test_controllers import SHIPPED_MODEL, shipped_predictor


@pytest.fixture(scope="module")
def model():
    """The shipped model, loaded once."""
    return shipped_predictor()


def _obs(theta):
    theta = np.asarray(theta, dtype=np.float64)
    return np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], axis=1)


def test_the_bias_sums_the_held_angles_resets_on_leaving_and_is_clipped(model):
    ctrl = LatentMPCController(model, LatentMPCConfig(held_integral_gain=0.2, held_integral_limit=1.0))
    angles = _obs([0.1, -0.05, 0.1])
    near = np.array([True, True, False])
    np.testing.assert_allclose(ctrl._integral_torque(angles, near)[:, 0], [0.02, -0.01, 0.0], atol=1e-12)
    np.testing.assert_allclose(ctrl._integral_torque(angles, near)[:, 0], [0.04, -0.02, 0.0], atol=1e-12)
    # the second instance leaves the held region: its sum starts again from zero
    np.testing.assert_allclose(ctrl._integral_torque(angles, np.array([True, False, True]))[:, 0],
                               [0.06, 0.0, 0.02], atol=1e-12)
    for _ in range(100):  # a pendulum that stays off upright: the bias stops at the limit
        last = ctrl._integral_torque(angles, np.ones(3, bool))
    np.testing.assert_allclose(last[:, 0], [1.0, -1.0, 1.0], atol=1e-12)
    ctrl.reset(3)  # a new episode forgets the sums
    np.testing.assert_allclose(ctrl._integral_torque(angles, np.ones(3, bool))[:, 0], [0.02, -0.01, 0.02], atol=1e-12)


#: instances of the development evaluation (seed 505, 1000 instances, Gymnasium starts) that
#: the shipped model without the integral held still off upright (|mean θ| 0.10-0.13 rad over
#: the last 50 steps) or nearly so, with the start states and excitation of that evaluation
HELD_OFF = [514, 890, 895, 9, 22, 42, 54, 64, 89, 137, 153]


def test_the_integral_walks_pendulums_held_off_upright_back(model):
    """Over the group the integral (the default) holds them nearer upright than the controller
    without it (here the median |mean θ| of the last 50 steps went from 0.050 to 0.002 rad)
    and at least as many by the strict rule (9 and 11 of 11): rates, because single such
    instances are marginal and flip with the batch they run in."""
    system = Pendulum()
    params, starts, exc = draw_instances(system, 1000, 505, 30)
    idx = np.array(HELD_OFF)
    cfg = ControlEvalConfig(model=str(SHIPPED_MODEL))
    results = {}
    for gain in (0.0, LatentMPCConfig().held_integral_gain):
        ep = run_batch(system, params[idx], starts["gym"][idx], LatentMPCController(model, LatentMPCConfig(held_integral_gain=gain)),
                       steps=200, excitation=episode_excitation(cfg, exc[idx]), history=30)
        results[gain] = (success_strict(ep.theta, ep.state[..., 1]), np.abs(ep.theta[:, -50:].mean(axis=1)))
    (strict_off, off_by_off), (strict_on, off_by_on) = results[0.0], results[0.2]
    assert LatentMPCConfig().held_integral_gain == 0.2
    assert np.median(off_by_on) < 0.01 and np.median(off_by_on) < 0.5 * np.median(off_by_off)
    assert strict_on.sum() >= max(len(idx) - 2, strict_off.sum())


def test_the_integral_settings_are_checked():
    for bad in ({"held_integral_gain": -0.1}, {"held_integral_limit": -1.0}):
        with pytest.raises(ValueError, match="held_integral_gain and held_integral_limit"):
            mpc_config(bad)
