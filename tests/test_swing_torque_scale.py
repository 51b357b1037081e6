"""The pendulum task's planned torque authority on the approach
(``PendulumSwingUp.swing_torque_scale``): the controller plans the instances above horizontal and
away from upright (0 < cos θ ≤ ``upright_cos``) with the identified ``B`` scaled, the others
with ``B`` itself."""

import numpy as np
import pytest

from vcnode.mpc.sqp import rollout
from vcnode.mpc.tasks import controller_settings, latent_mpc


def test_swinging_instances_are_planned_with_the_scaled_torque_gain(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    # "away from upright" moved to the median cos θ of the instances above horizontal, the same for both
    cut = float(np.median(obs[obs[:, 0] > 0, 0]))
    swinging = (obs[:, 0] > 0) & (obs[:, 0] <= cut)
    assert swinging.any() and (obs[:, 0] > cut).any() and (obs[:, 0] <= 0).any()
    # no offset correction or integral, no embedding shift: the controller plans on exactly the
    # identified (A, B, o) computed above, B scaled or not
    fixed = dict(offset_steps=0, held_integral_gain=0.0, sqp_starts="shifted", embedding_shift=0.0, upright_cos=cut)
    _, plain = latent_mpc(model, settings=dict(swing_torque_scale=1.0, **fixed)).act_batch(xh, uh, obs)
    _, scaled = latent_mpc(model, settings=dict(swing_torque_scale=0.7, **fixed)).act_batch(xh, uh, obs)
    assert plain.solved.all() and scaled.solved.all()
    gain = np.where(swinging, 0.7, 1.0)[:, None, None]
    np.testing.assert_allclose(scaled.z_pred, rollout(A, gain * B, o, z0, scaled.plan), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(plain.z_pred, rollout(A, B, o, z0, plain.plan), rtol=1e-9, atol=1e-9)
    # the same QPs for the others (near upright and below horizontal): OSQP's warm start differs
    # with the solve order, which moves a plan by a few 1e-3 N·m
    np.testing.assert_allclose(scaled.plan[~swinging], plain.plan[~swinging], atol=2e-2)
    assert np.any(np.abs(scaled.plan[swinging] - plain.plan[swinging]) > 0.1)  # the scale mattered


@pytest.mark.parametrize("scale", [0.0, -0.5, float("nan")])
def test_swing_torque_scale_is_a_checked_setting(scale):
    with pytest.raises(ValueError, match="swing_torque_scale"):
        controller_settings({"swing_torque_scale": scale})
