"""Multi-start SQP in the learned latent MPC (``LatentMPCConfig.sqp_starts``, gated by
``PendulumSwingUp.multi_start_away``): the planned cost it compares plans by is the task cost
along the model's decoded rollout, the plan it applies never costs more than the single
(shifted-plan) start's, and away from upright only, the further starts run only for the
instances with cos θ at most ``upright_cos``."""

import numpy as np
import pytest

from vcnode.mpc.cost import round_trip_target
from vcnode.mpc.qp import QPSettings
from vcnode.mpc.tasks import controller_settings, latent_mpc


def _planned_zero(ctrl, obs):
    """``(E, 2)``: the residual's zero the core plans each instance with, the decoded target or,
    where the instance is held (``offset_steps=0``: its current observation decides), the
    round trip at its observed state."""
    zero = np.broadcast_to(ctrl.zero, (len(obs), len(ctrl.zero))).copy()
    near = ctrl.task.near_target(obs)
    zero[near] = round_trip_target(ctrl.model, ctrl.task, obs[near])
    return zero


def test_plan_cost_is_the_task_cost_along_the_decoded_rollout(pendulum_windows):
    model, A, B, o, z0, *_ = pendulum_windows
    # no ridge and no terminal extension: the planned cost is exactly the decoded stage costs
    ctrl = latent_mpc(model, settings=dict(ridge=0.0, terminal_doublings=0, sqp_starts="shifted"))
    U = np.random.default_rng(0).uniform(-2, 2, (len(A), 24, 1))
    target = np.zeros((len(A), 2))
    z, decoded = z0, []
    for k in range(24):
        z = np.einsum("eij,ej->ei", A, z) + np.einsum("eij,ej->ei", B, U[:, k]) + o
        decoded.append(model.decode(z.astype(np.float32)).astype(np.float64))
    x = np.stack(decoded, axis=1)  # (E, 24, 3)
    task = (np.arctan2(x[..., 1], x[..., 0]) ** 2 + 0.035 * x[..., 2] ** 2).sum(axis=1) + 0.001 * (U[..., 0] ** 2).sum(axis=1)
    np.testing.assert_allclose(ctrl.planner.plan_cost(A, B, o, z0, U, target), task, rtol=1e-4)


def test_multi_start_applies_a_plan_no_costlier_than_the_shifted_start(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    # no offset correction or integral, B unscaled, no embedding shift: both controllers plan on
    # exactly the identified (A, B, o) computed above; no pump cap: they apply the plan they chose
    fixed = dict(offset_steps=0, held_integral_gain=0.0, multi_start_away=False, swing_torque_scale=1.0,
                 embedding_shift=0.0, pump_cap=float("inf"))
    single = latent_mpc(model, settings=dict(sqp_starts="shifted", **fixed))
    multi = latent_mpc(model, settings=dict(sqp_starts="shifted,high,low", **fixed))
    u_single, info_single = single.act_batch(xh, uh, obs)
    u_multi, info_multi = multi.act_batch(xh, uh, obs)
    assert info_single.solved.all() and info_multi.solved.all()
    zero, terminal = _planned_zero(single, obs), single.shaping.terminal(obs)
    cost_single = single.planner.plan_cost(A, B, o, z0, info_single.plan, zero, terminal)
    cost_multi = single.planner.plan_cost(A, B, o, z0, info_multi.plan, zero, terminal)
    # (the multi-start controller plans its shifted start in a larger batch of rows, whose float32
    # decoder calls round differently: its shifted plan's cost can be ~1e-6 relative above the single one's)
    assert np.all(cost_multi <= cost_single + 1e-5 * np.abs(cost_single))
    assert np.any(cost_multi < 0.99 * cost_single)  # another start won somewhere
    np.testing.assert_array_equal(u_multi, info_multi.plan[:, 0])
    assert np.all(np.abs(u_multi) <= 2.0)


def test_further_starts_only_away_from_upright(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    # "away from upright" moved to the median cos θ of the batch, the same for all three. The QPs
    # are solved to 1e-8: at the default 1e-6 the SQP of one start of one instance here (an
    # ill-conditioned QP, three rounds) ends 0.18 N·m apart depending on what the shared OSQP
    # workspace solved before it, so the same choice among the same starts would not compare
    qp = QPSettings(eps_abs=1e-8, eps_rel=1e-8)
    fixed = dict(offset_steps=0, swing_torque_scale=1.0, embedding_shift=0.0, terminal_energy_weight=0.0,
                 upright_cos=float(np.median(obs[:, 0])))
    _, single = latent_mpc(model, settings=dict(sqp_starts="shifted", **fixed), qp=qp).act_batch(xh, uh, obs)
    _, everywhere = latent_mpc(model, settings=dict(sqp_starts="shifted,high,low", multi_start_away=False, **fixed),
                               qp=qp).act_batch(xh, uh, obs)
    _, away = latent_mpc(model, settings=dict(sqp_starts="shifted,high,low", multi_start_away=True, **fixed),
                         qp=qp).act_batch(xh, uh, obs)
    assert single.solved.all() and everywhere.solved.all() and away.solved.all()
    allowed = obs[:, 0] <= fixed["upright_cos"]
    assert allowed.any() and not allowed.all()
    # the instances that may not explore plan as with one start, to the float32 rounding of a decoder call
    # over a batch of different size (all starts run as one batch)
    np.testing.assert_allclose(away.plan[~allowed], single.plan[~allowed], atol=1e-4)
    # the same choice among the same starts where allowed, while plans from different starts differ by N·m
    ctrl = latent_mpc(model, settings=dict(sqp_starts="shifted", **fixed))
    target = np.broadcast_to(ctrl.zero, (len(A), 2))
    cost_away, cost_everywhere = (ctrl.planner.plan_cost(A, B, o, z0, p.plan, target)[allowed]
                                  for p in (away, everywhere))
    np.testing.assert_allclose(cost_away, cost_everywhere, rtol=1e-5)
    np.testing.assert_allclose(away.plan[allowed], everywhere.plan[allowed], atol=2e-3)
    assert np.any(np.abs(everywhere.plan[~allowed] - single.plan[~allowed]) > 0.1)  # the cut mattered


@pytest.mark.parametrize("starts", ["high", "shifted,high,high", "shifted,left", ""])
def test_sqp_starts_is_a_checked_setting(starts):
    with pytest.raises(ValueError, match="sqp_starts"):
        controller_settings({"sqp_starts": starts})


def test_sqp_starts_accepts_named_constant_plans():
    assert controller_settings({"sqp_starts": "shifted,zero,low"})[0].sqp_starts == "shifted,zero,low"
