"""Multi-start SQP in the learned latent MPC (``LatentMPCConfig.sqp_starts``): the planned
cost it compares plans by is the task cost along the model's decoded rollout, and the plan it
applies never costs more than the single (shifted-plan) start's."""

import numpy as np
import pytest
import torch

from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.controllers import LatentMPCConfig, LatentMPCController, mpc_config
from vcnode.mpc.excitation import make_excitation
from vcnode.systems.pendulum import Pendulum

from test_controllers import shipped_predictor

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def windows():
    """Model, identified systems and states of 8 randomised pendulums 10 steps after their
    30 pumping steps: ``(model, A, B, o, z0, obs_history, u_history, obs)``."""
    model = shipped_predictor()
    system = Pendulum()
    rng = np.random.default_rng(11)
    E = 8
    params = np.column_stack([rng.uniform(7, 13, E), rng.uniform(0.7, 1.3, E), rng.uniform(0.7, 1.3, E)])
    # the windows were chosen with the controller of 2026-12-17 (before the approach's torque
    # scale, the embedding shift, the terminal energy term and the pump cap)
    driver = LatentMPCController(model, LatentMPCConfig(swing_torque_scale=1.0, embedding_shift=0.0,
                                                        terminal_energy_weight=0.0, pump_cap=float("inf")))
    ep = run_batch(system, params, system.initial_state(rng, E, "gym"), driver, steps=40,
                   excitation=make_excitation("pump", E, 0, 30), history=30)
    xh, uh, obs = ep.obs[:, 10:40], ep.u[:, 10:40], ep.obs[:, 40]
    ident = model.identify(xh, uh)
    A, B, o = (np.asarray(m, dtype=np.float64) for m in (ident.A_d, ident.B_d, ident.o_d))
    return model, A, B, o, np.asarray(model.encode(obs), dtype=np.float64), xh, uh, obs


def test_plan_cost_is_the_task_cost_along_the_decoded_rollout(windows):
    model, A, B, o, z0, *_ = windows
    # no ridge and no terminal extension: the planned cost is exactly the decoded stage costs
    ctrl = LatentMPCController(model, LatentMPCConfig(ridge=0.0, terminal_doublings=0, sqp_starts="shifted"))
    U = np.random.default_rng(0).uniform(-2, 2, (len(A), 24, 1))
    target = np.zeros((len(A), 2))
    z, decoded = z0, []
    for k in range(24):
        z = np.einsum("eij,ej->ei", A, z) + np.einsum("eij,ej->ei", B, U[:, k]) + o
        decoded.append(model.decode(z.astype(np.float32)).astype(np.float64))
    x = np.stack(decoded, axis=1)  # (E, 24, 3)
    task = (np.arctan2(x[..., 1], x[..., 0]) ** 2 + 0.035 * x[..., 2] ** 2).sum(axis=1) + 0.001 * (U[..., 0] ** 2).sum(axis=1)
    np.testing.assert_allclose(ctrl.planner.plan_cost(A, B, o, z0, U, target), task, rtol=1e-4)


def test_multi_start_applies_a_plan_no_costlier_than_the_shifted_start(windows):
    model, A, B, o, z0, xh, uh, obs = windows
    # away from the held region (no offset correction, the target's own round trip, B unscaled)
    # both controllers plan on exactly the identified (A, B, o) computed above
    fixed = dict(offset_steps=0, round_trip="target", sqp_starts_max_cos=1.0, swing_torque_scale=1.0, embedding_shift=0.0)
    single = LatentMPCController(model, LatentMPCConfig(sqp_starts="shifted", **fixed))
    multi = LatentMPCController(model, LatentMPCConfig(sqp_starts="shifted,high,low", **fixed))
    u_single, info_single = single.act_batch(xh, uh, obs)
    u_multi, info_multi = multi.act_batch(xh, uh, obs)
    assert info_single.solved.all() and info_multi.solved.all()
    target = np.broadcast_to(single.gn_target, (len(A), 2))
    cost_single = single.planner.plan_cost(A, B, o, z0, info_single.plan, target)
    cost_multi = single.planner.plan_cost(A, B, o, z0, info_multi.plan, target)
    assert np.all(cost_multi <= cost_single + 1e-9 * np.abs(cost_single))
    assert np.any(cost_multi < 0.99 * cost_single)  # another start won somewhere
    np.testing.assert_array_equal(u_multi, info_multi.plan[:, 0])
    assert np.all(np.abs(u_multi) <= 2.0)


def test_further_starts_only_where_allowed_by_the_angle(windows):
    model, A, B, o, z0, xh, uh, obs = windows
    fixed = dict(offset_steps=0, round_trip="target", swing_torque_scale=1.0, embedding_shift=0.0,
                 terminal_energy_weight=0.0)
    _, single = LatentMPCController(model, LatentMPCConfig(sqp_starts="shifted", **fixed)).act_batch(xh, uh, obs)
    _, everywhere = LatentMPCController(model, LatentMPCConfig(sqp_starts="shifted,high,low", sqp_starts_max_cos=1.0,
                                                               **fixed)).act_batch(xh, uh, obs)
    cut = float(np.median(obs[:, 0]))
    _, below = LatentMPCController(model, LatentMPCConfig(sqp_starts="shifted,high,low", sqp_starts_max_cos=cut,
                                                          **fixed)).act_batch(xh, uh, obs)
    allowed = obs[:, 0] <= cut
    np.testing.assert_array_equal(below.plan[~allowed], single.plan[~allowed])
    # the same choice among the same starts: OSQP's warm start differs with the solve order,
    # which moves a plan by a few 1e-3 N·m (and its cost by up to ~1e-4 relative), while plans from
    # different starts differ by N·m
    ctrl = LatentMPCController(model, LatentMPCConfig(sqp_starts="shifted", **fixed))
    target = np.broadcast_to(ctrl.gn_target, (len(A), 2))
    cost_below, cost_everywhere = (ctrl.planner.plan_cost(A, B, o, z0, p.plan, target)[allowed] for p in (below, everywhere))
    np.testing.assert_allclose(cost_below, cost_everywhere, rtol=1e-3)
    np.testing.assert_allclose(below.plan[allowed], everywhere.plan[allowed], atol=2e-2)
    assert np.any(np.abs(everywhere.plan[~allowed] - single.plan[~allowed]) > 0.1)  # the cut mattered


@pytest.mark.parametrize("starts", ["high", "shifted,high,high", "shifted,left", ""])
def test_sqp_starts_is_a_checked_setting(starts):
    with pytest.raises(ValueError, match="sqp_starts"):
        mpc_config({"sqp_starts": starts})


def test_the_default_explores_away_from_upright_only():
    """The default: the further starts ±2 N·m for pendulums more than 0.2 rad from upright
    (cos θ ≤ 0.98), where they win (see ``LatentMPCConfig.sqp_starts``)."""
    cfg = LatentMPCConfig()
    assert cfg.sqp_starts == "shifted,high,low" and cfg.sqp_starts_max_cos == 0.98
    assert np.cos(0.2) > cfg.sqp_starts_max_cos > np.cos(0.21)


def test_sqp_starts_accepts_named_constant_plans():
    assert mpc_config({"sqp_starts": "shifted,zero,low"}).sqp_starts == "shifted,zero,low"
