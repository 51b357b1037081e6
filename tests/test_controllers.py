"""Controllers: the true-dynamics references swing a pendulum up and hold it; the learned
latent MPC (shipped checkpoint) produces bounded controls, reports its solver status, and
turns bad inputs into the safe action instead of raising."""

from pathlib import Path

import numpy as np
import pytest
import torch

from vcnode.evaluate.control import success_cadm, success_strict
from vcnode.mpc.closed_loop import excitation_actions, run_batch
from vcnode.mpc.energy_lqr import EnergyLQRController, pendulum_linearisation
from vcnode.mpc.reference_ilqr import ILQRController
from vcnode.systems.pendulum import Pendulum

torch.set_num_threads(1)  # 2 shared cores: more threads only contend

#: the checkpoint the learned-controller tests run against (shipped by the training task)
SHIPPED_MODEL = Path(__file__).resolve().parents[1] / "assets" / "models" / "mujoco-pendulum-vcnodeti"


def shipped_predictor():
    from vcnode.models.checkpoint import load_checkpoint
    from vcnode.models.predictor import Predictor

    assert SHIPPED_MODEL.is_dir(), f"shipped model missing: {SHIPPED_MODEL} (the training task ships it)"
    return Predictor(load_checkpoint(SHIPPED_MODEL))


def _strict(ep):
    return success_strict(ep.theta, ep.state[..., 1])


@pytest.mark.parametrize("name", ["energy_lqr", "ilqr"])
def test_references_swing_up_a_nominal_pendulum_from_hanging_down(name):
    system = Pendulum()
    params = system.nominal_params(1)
    cls = {"energy_lqr": EnergyLQRController, "ilqr": ILQRController}[name]
    ep = run_batch(system, params, system.initial_state(None, 1, "down"), cls(params), steps=200,
                   excitation=excitation_actions(0, 1))
    assert _strict(ep).all() and success_cadm(ep.theta).all()
    assert ep.returns[0] > -1000  # a stuck pendulum costs ≈ π² per step: about -1970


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
    from vcnode.mpc.reference_ilqr import _rollout

    params = Pendulum().nominal_params(3)
    state = np.array([[2.0, 0.0], [-1.0, 2.0], [3.0, -1.0]])
    ctrl = ILQRController(params)
    U = ctrl.plan(state, iterations=20)
    _, zero_cost = _rollout(state, np.zeros_like(U), params)
    _, plan_cost = _rollout(state, U, params)
    assert np.all(plan_cost < zero_cost) and np.all(np.abs(U) <= 2.0)


def test_learned_controller_acts_within_bounds_and_reports_status():
    from vcnode.mpc.controllers import LatentMPCController

    ctrl = LatentMPCController(shipped_predictor())
    system = Pendulum()
    E = 3
    params = system.nominal_params(E)
    ep = run_batch(system, params, system.initial_state(np.random.default_rng(0), E, "gym"), ctrl, steps=40,
                   excitation=excitation_actions(1, E))
    assert np.all(np.abs(ep.u) <= 2.0)
    assert np.isfinite(ep.qp_s[:, 30:]).all() and np.isnan(ep.qp_s[:, :30]).all()
    assert ep.used_safe_action[:, 30:].mean() < 0.1
    # single-instance interface
    u, info = ctrl.act(ep.obs[0, 10:40], ep.u[0, 10:40], ep.obs[0, 40])
    assert u.shape == (1,) and abs(u[0]) <= 2.0 and info["solved"] and info["plan"].shape == (24, 1)


def test_learned_controller_takes_the_safe_action_on_bad_input():
    from vcnode.mpc.controllers import LatentMPCController

    ctrl = LatentMPCController(shipped_predictor())
    obs_hist = np.tile([[-1.0, 0.0, 0.0]], (30, 1))
    u_hist = np.zeros((30, 1))
    obs_hist[5, 2] = np.nan
    u, info = ctrl.act(obs_hist, u_hist, np.array([-1.0, 0.0, 0.0]))
    assert info["used_safe_action"] and not info["solved"]
    assert u.shape == (1,) and u[0] == 0.0
    u, info = ctrl.act(obs_hist[:, :2], u_hist, np.array([-1.0, 0.0, 0.0]))  # wrong shape
    assert info["used_safe_action"] and "identify_error" in info["status"]


@pytest.mark.parametrize("speed_weight", [0.1, 0.035])
def test_gauss_newton_latent_cost_equals_the_task_cost_at_its_linearisation_points(speed_weight):
    from vcnode.mpc.cost import gauss_newton_stage_costs

    model = shipped_predictor()
    th = np.array([0.0, 0.3, -1.0, 2.0, 3.0])
    w = np.array([0.0, 1.0, -2.0, 3.0, 0.5])
    z_bar = model.encode(np.stack([np.cos(th), np.sin(th), w], axis=1))[None].astype(np.float64)
    Q, z_t = gauss_newton_stage_costs(model, z_bar, ridge=0.0, speed_weight=speed_weight, target=np.zeros(2))
    x = model.decode(z_bar[0].astype(np.float32)).astype(np.float64)
    task = np.arctan2(x[:, 1], x[:, 0]) ** 2 + speed_weight * x[:, 2] ** 2
    d = z_bar[0] - z_t[0]
    lifted = np.einsum("ki,kij,kj->k", d, Q[0], d)
    np.testing.assert_allclose(lifted, task, rtol=1e-3, atol=1e-4)
    assert np.all(np.linalg.eigvalsh(Q[0]) > -1e-9)  # positive semi-definite


def test_the_planned_speed_weight_is_a_checked_setting():
    from vcnode.mpc.controllers import LatentMPCConfig, mpc_config

    assert LatentMPCConfig().speed_weight == 0.035
    assert mpc_config({"speed_weight": 0.1}).speed_weight == 0.1
    with pytest.raises(ValueError, match="speed_weight must be positive"):
        mpc_config({"speed_weight": 0.0})


def test_offset_correction_recovers_a_constant_torque_bias():
    """The input-disturbance estimate: if the observed latents follow the model with every torque
    shifted by d = 0.3 N·m, the fitted bias is 0.3 and the correction is B_d·0.3; the latent
    variant returns the mean residual itself."""
    from vcnode.mpc.controllers import LatentMPCConfig, LatentMPCController

    pred = shipped_predictor()
    system = Pendulum()
    E = 2
    ep = run_batch(system, system.nominal_params(E), system.initial_state(np.random.default_rng(3), E, "gym"),
                   _Hold(), steps=30, excitation=None, history=0)
    xh, uh, obs = ep.obs[:, :-1], ep.u, ep.obs[:, -1]
    ident = pred.identify(xh, uh)
    A, B = ident.A_d.astype(np.float64), ident.B_d.astype(np.float64)
    k = 5
    z = pred.encode(np.concatenate([xh[:, -k:], obs[:, None]], axis=1)).astype(np.float64)
    drive = z[:, 1:] - np.einsum("eij,ekj->eki", A, z[:, :-1]) - np.einsum("eij,ekj->eki", B, uh[:, -k:])
    o = drive.mean(axis=1) - 0.3 * B[:, :, 0]  # so the mean residual is B·0.3
    ctrl = LatentMPCController(pred, LatentMPCConfig(offset_steps=k, offset_model="input"))
    np.testing.assert_allclose(ctrl._offset_correction(xh, uh, obs, A, B, o), 0.3 * B[:, :, 0], rtol=1e-6, atol=1e-9)
    latent = LatentMPCController(pred, LatentMPCConfig(offset_steps=k, offset_model="latent"))
    np.testing.assert_allclose(latent._offset_correction(xh, uh, obs, A, B, o), 0.3 * B[:, :, 0], rtol=1e-6, atol=1e-9)
    off = LatentMPCController(pred, LatentMPCConfig(offset_steps=0))
    assert np.all(off._offset_correction(xh, uh, obs, A, B, o) == 0.0)
    with pytest.raises(ValueError, match="offset_model"):
        LatentMPCController(pred, LatentMPCConfig(offset_model="both"))


class _Hold:
    """A controller that applies a fixed gentle torque pattern (for making a trajectory)."""

    name = "hold"
    needs_history = False

    def reset(self, n=None):
        self.t = 0

    def act_batch(self, obs_history, u_history, obs):
        self.t += 1
        return np.full((len(obs), 1), 0.5 * np.sin(0.3 * self.t)), {}


def test_round_trip_target_makes_the_lifted_cost_of_the_current_state_its_task_cost():
    """With the state's own autoencoder round-trip error as the zero of the residual, the
    Gauss–Newton cost at ``encode(x)`` is exactly ``θ² + w θ̇²`` of the observed x (the
    shipped decoder reads states near upright off by up to a few hundredths of a radian, so the
    global target alone is not), and per-instance targets equal one call per instance."""
    from vcnode.mpc.cost import gauss_newton_factors, round_trip_target

    model = shipped_predictor()
    th = np.array([-0.1, -0.07, 0.0, 0.05, 0.15])
    w = np.array([0.0, 0.2, -0.3, 0.0, 0.5])
    obs = np.stack([np.cos(th), np.sin(th), w], axis=1)
    target = round_trip_target(model, obs)
    assert target.shape == (5, 2) and np.abs(target[1, 0]) > 2e-3  # the shipped decoder's error at -0.07 rad (0.022)
    z_bar = model.encode(obs)[:, None].astype(np.float64)  # (E, K=1, nz)
    J, rho, z_t = gauss_newton_factors(model, z_bar, ridge=0.0, speed_weight=0.035, target=target)
    # the linearised residual at z̄ is r̄ = J (z̄ - z_t), so its cost is ‖J (z̄ - z_t)‖²
    r = np.einsum("ekij,ekj->eki", J, z_bar - z_t)[:, 0]
    np.testing.assert_allclose((r ** 2).sum(axis=1), th ** 2 + 0.035 * w ** 2, rtol=1e-4, atol=1e-7)
    for e in (0, 3):
        one = gauss_newton_factors(model, z_bar[e:e + 1], ridge=0.0, speed_weight=0.035, target=target[e])
        np.testing.assert_allclose(one[2][0], z_t[e], rtol=1e-4, atol=1e-5)  # float32 decoder, batch of 1


def test_the_held_round_trip_target_holds_the_pendulum_nearer_upright():
    """Closed loop on randomised pendulums: with the decoder's error at the target as the
    residual's zero, the shipped model holds them a few hundredths of a radian off upright
    (it reads -0.07 rad as -0.03); with the error at the held state itself (the default)
    the hold is nearer upright."""
    from vcnode.data.randomize import sample_params
    from vcnode.mpc.controllers import LatentMPCConfig, LatentMPCController
    from vcnode.mpc.excitation import make_excitation

    model = shipped_predictor()
    system, E = Pendulum(), 8
    params = sample_params(system, E, np.random.default_rng(5))
    params[:, 1] = np.minimum(params[:, 1], 1.0)  # light enough for every instance to be held
    state0 = system.initial_state(np.random.default_rng(6), E, "gym")
    assert LatentMPCConfig().round_trip == "held"
    episodes = {mode: run_batch(system, params, state0, LatentMPCController(model, LatentMPCConfig(round_trip=mode)),
                                steps=200, excitation=make_excitation("pump", E, 0, 30)) for mode in ("target", "held")}
    both = _strict(episodes["target"]) & _strict(episodes["held"])
    assert both.sum() >= 6, both
    hold = {mode: np.abs(ep.theta[both, -50:]).mean() for mode, ep in episodes.items()}
    assert hold["held"] < 0.6 * hold["target"], hold
