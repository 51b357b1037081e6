"""The pendulum task's integral action while held (``PendulumSwingUp.held_integral_gain``): a
torque bias, added through ``B`` to the planned offset, that grows with the sum of the angles
observed while held, resets when the instance leaves the held region and is never larger than
``held_integral_limit``. (Its closed-loop case, pendulums held off upright walked back, is in
``test_closed_loop_regressions.py``.)"""

import numpy as np
import pytest

from vcnode.mpc.tasks import controller_settings, latent_mpc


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


@pytest.mark.parametrize("name", ["held_integral_gain", "held_integral_limit"])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf")])
def test_the_integral_settings_are_checked(name, value):
    with pytest.raises(ValueError, match=name):
        controller_settings({name: value})
