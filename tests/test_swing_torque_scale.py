"""The planned torque authority on the approach (``LatentMPCConfig.swing_torque_scale``): the
controller plans the instances in the gated range of cos θ with the identified ``B`` scaled, the
others with ``B`` itself."""

import numpy as np
import pytest
import torch

from vcnode.mpc.controllers import LatentMPCConfig, LatentMPCController, mpc_config
from vcnode.mpc.heaviness import identified_gravity_torque
from vcnode.mpc.sqp import rollout

from test_multi_start import windows  # noqa: F401 - the shared fixture: 8 pumped pendulums' windows

torch.set_num_threads(1)


def test_swinging_instances_are_planned_with_the_scaled_torque_gain(windows):
    model, A, B, o, z0, xh, uh, obs = windows
    cut = float(np.median(obs[:, 0]))
    swinging = obs[:, 0] <= cut
    assert swinging.any() and not swinging.all()
    # away from the held region (no offset correction or integral, the target's own round trip,
    # no embedding shift) the controller plans on exactly the identified (A, B, o) computed
    # above, B scaled or not
    fixed = dict(offset_steps=0, held_integral_gain=0.0, round_trip="target", sqp_starts="shifted", embedding_shift=0.0)
    _, plain = LatentMPCController(model, LatentMPCConfig(swing_torque_scale=1.0, **fixed)).act_batch(xh, uh, obs)
    _, scaled = LatentMPCController(model, LatentMPCConfig(swing_torque_scale=0.7, swing_torque_max_cos=cut,
                                                           swing_torque_min_cos=-1.0, **fixed)).act_batch(xh, uh, obs)
    assert plain.solved.all() and scaled.solved.all()
    gain = np.where(swinging, 0.7, 1.0)[:, None, None]
    np.testing.assert_allclose(scaled.z_pred, rollout(A, gain * B, o, z0, scaled.plan), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(plain.z_pred, rollout(A, B, o, z0, plain.plan), rtol=1e-9, atol=1e-9)
    # the same QPs for the others: OSQP's warm start differs with the solve order, which moves a
    # plan by a few 1e-3 N·m
    np.testing.assert_allclose(scaled.plan[~swinging], plain.plan[~swinging], atol=2e-2)
    assert np.any(np.abs(scaled.plan[swinging] - plain.plan[swinging]) > 0.1)  # the scale mattered


def test_the_weight_gate_scales_only_the_identified_heavy_ones(windows):
    model, A, B, o, z0, xh, uh, obs = windows
    heavy = identified_gravity_torque(model, A, B, o)
    cut = float(np.median(heavy))
    gated = heavy >= cut
    assert gated.any() and not gated.all()
    fixed = dict(offset_steps=0, held_integral_gain=0.0, round_trip="target", sqp_starts="shifted", embedding_shift=0.0,
                 swing_torque_min_cos=-1.0, swing_torque_max_cos=1.0)  # every instance is swinging
    _, info = LatentMPCController(model, LatentMPCConfig(swing_torque_scale=0.7, swing_torque_min_gravity=cut,
                                                         **fixed)).act_batch(xh, uh, obs)
    assert info.solved.all()
    gain = np.where(gated, 0.7, 1.0)[:, None, None]
    np.testing.assert_allclose(info.z_pred, rollout(A, gain * B, o, z0, info.plan), rtol=1e-9, atol=1e-9)


def test_the_identified_weight_is_kept_for_the_episode(windows):
    model, A, B, o, z0, xh, uh, obs = windows
    # the estimate reads the identification the controller plans on (shifted when embedding_shift is on)
    ctrl = LatentMPCController(model, LatentMPCConfig(swing_torque_min_gravity=3.0, embedding_shift=0.0))
    ctrl.act_batch(xh, uh, obs)
    first = ctrl.weight.copy()
    np.testing.assert_allclose(first, identified_gravity_torque(model, A, B, o), rtol=1e-5)
    ctrl.act_batch(xh[::-1], uh[::-1], obs[::-1])  # later windows (here other instances') leave it
    np.testing.assert_array_equal(ctrl.weight, first)
    ctrl.reset(len(A))
    assert ctrl.weight is None


def test_the_default_scales_the_approach_only():
    """The default: ``0.7 B`` for pendulums above horizontal and more than 0.2 rad from upright."""
    cfg = LatentMPCConfig()
    assert (cfg.swing_torque_scale, cfg.swing_torque_min_cos, cfg.swing_torque_max_cos) == (0.7, 0.0, 0.98)
    assert cfg.swing_torque_min_gravity == 0.0  # whatever the weight
    assert mpc_config({"swing_torque_scale": 1.0}).swing_torque_scale == 1.0


@pytest.mark.parametrize("scale", [0.0, -0.5, float("nan")])
def test_swing_torque_scale_is_a_checked_setting(scale):
    with pytest.raises(ValueError, match="swing_torque_scale"):
        mpc_config({"swing_torque_scale": scale})


@pytest.mark.parametrize("weight", [-1.0, float("nan")])
def test_swing_torque_min_gravity_is_a_checked_setting(weight):
    with pytest.raises(ValueError, match="swing_torque_min_gravity"):
        mpc_config({"swing_torque_min_gravity": weight})
