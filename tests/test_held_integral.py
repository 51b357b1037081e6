"""The pendulum task's integral action while held (``PendulumSwingUp.held_integral_gain``): a
torque bias, added through ``B`` to the planned offset, that grows with the sum of the angles
observed while held, resets when the instance leaves the held region and is never larger than
``held_integral_limit``; in closed loop it walks pendulums that the controller without it holds
still off upright back to upright."""

import numpy as np
import pytest

from vcnode.evaluate.control import ControlEvalConfig, draw_instances, episode_excitation
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.pendulum.success import success_strict
from vcnode.mpc.tasks import controller_settings, latent_mpc
from vcnode.systems.pendulum import Pendulum


def _obs(theta):
    theta = np.asarray(theta, dtype=np.float64)
    return np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], axis=1)


def _bias(shaping, obs, near):
    """The torque bias (E,) the shaping adds this step: with ``B = 1`` and ``o = 0`` (a latent
    of size 1) the planned offset it returns is the bias itself."""
    E = len(obs)
    _, o = shaping.adjust(obs, np.ones((E, 1, 1)), np.ones((E, 1, 1)), np.zeros((E, 1)), near)
    return o[:, 0]


def test_the_bias_sums_the_held_angles_resets_on_leaving_and_is_clipped(shipped_predictor):
    ctrl = latent_mpc(shipped_predictor, settings=dict(held_integral_gain=0.2, held_integral_limit=1.0))
    angles = _obs([0.1, -0.05, 0.1])
    near = np.array([True, True, False])
    np.testing.assert_allclose(_bias(ctrl.shaping, angles, near), [0.02, -0.01, 0.0], atol=1e-12)
    np.testing.assert_allclose(_bias(ctrl.shaping, angles, near), [0.04, -0.02, 0.0], atol=1e-12)
    # the second instance leaves the held region: its sum starts again from zero
    np.testing.assert_allclose(_bias(ctrl.shaping, angles, np.array([True, False, True])), [0.06, 0.0, 0.02],
                               atol=1e-12)
    for _ in range(100):  # a pendulum that stays off upright: the bias stops at the limit
        last = _bias(ctrl.shaping, angles, np.ones(3, bool))
    np.testing.assert_allclose(last, [1.0, -1.0, 1.0], atol=1e-12)
    ctrl.reset(3)  # a new episode forgets the sums
    np.testing.assert_allclose(_bias(ctrl.shaping, angles, np.ones(3, bool)), [0.02, -0.01, 0.02], atol=1e-12)
    off = latent_mpc(shipped_predictor, settings=dict(held_integral_gain=0.0))
    np.testing.assert_array_equal(_bias(off.shaping, angles, np.ones(3, bool)), 0.0)


#: instances of the development evaluation (seed 505, 1000 instances, Gymnasium starts) that
#: the shipped model without the integral held still off upright (|mean θ| 0.10-0.13 rad over
#: the last 50 steps) or nearly so, with the start states and excitation of that evaluation
HELD_OFF = [514, 890, 895, 9, 22, 42, 54, 64, 89, 137, 153]


@pytest.mark.closed_loop
def test_the_integral_walks_pendulums_held_off_upright_back(shipped_predictor, shipped_model_dir):
    """Over the group the default controller (with the integral) holds them nearer upright than
    the controller without it (here the median |mean θ| of the last 50 steps went from 0.050 to
    0.002 rad) and at least as many by the strict rule (9 and 11 of 11): rates, because single
    such instances are marginal and flip with the batch they run in."""
    system = Pendulum()
    params, starts, exc = draw_instances(system, 1000, 505, 30)
    idx = np.array(HELD_OFF)
    cfg = ControlEvalConfig(model=str(shipped_model_dir))
    results = {}
    for name, settings in (("off", dict(held_integral_gain=0.0)), ("default", {})):
        ep = run_batch(system, params[idx], starts["gym"][idx], latent_mpc(shipped_predictor, settings=settings),
                       steps=200, excitation=episode_excitation(cfg, exc[idx]), history=30)
        results[name] = (success_strict(ep.theta, ep.state[..., 1]), np.abs(ep.theta[:, -50:].mean(axis=1)))
    (strict_off, off_by_off), (strict_on, off_by_on) = results["off"], results["default"]
    assert np.median(off_by_on) < 0.01 and np.median(off_by_on) < 0.5 * np.median(off_by_off)
    assert strict_on.sum() >= max(len(idx) - 2, strict_off.sum())


@pytest.mark.parametrize("name", ["held_integral_gain", "held_integral_limit"])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf")])
def test_the_integral_settings_are_checked(name, value):
    with pytest.raises(ValueError, match=name):
        controller_settings({name: value})
