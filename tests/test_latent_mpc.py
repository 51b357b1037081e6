"""The latent MPC core (:mod:`vcnode.mpc.core`): bounded controls with solver status, the safe
action on bad input, a guarded model failure that is counted, the Gauss–Newton lifting equal
to the task cost where it is linearised, the offset-free correction, the round-trip zero, and
the same core driving a system with other observation and action sizes (the cart-pole, a small
untrained model, no pendulum task)."""

import numpy as np
import pytest

from vcnode.data.normalize import MinMaxNormalizer
from vcnode.models.checkpoint import save_checkpoint
from vcnode.models.config import VCNODETIConfig
from vcnode.models.predictor import Predictor
from vcnode.models.registry import build_model
from vcnode.mpc.closed_loop import excitation_actions, run_batch
from vcnode.mpc.core import LatentMPC, LatentMPCConfig
from vcnode.mpc.cost import gauss_newton_factors, round_trip_target
from vcnode.mpc.pendulum import PendulumSwingUp
from vcnode.mpc.task import ObservationTask
from vcnode.mpc.tasks import controller_settings, latent_mpc
from vcnode.systems.cartpole import CartPole
from vcnode.systems.pendulum import Pendulum


@pytest.mark.closed_loop
def test_learned_controller_acts_within_bounds_and_reports_status(shipped_predictor):
    ctrl = latent_mpc(shipped_predictor)
    system = Pendulum()
    E = 3
    params = system.nominal_params(E)
    ep = run_batch(system, params, system.initial_state(np.random.default_rng(0), E, "gym"), ctrl, steps=40,
                   excitation=excitation_actions(1, E))
    assert np.all(np.abs(ep.u) <= 2.0)
    assert np.isfinite(ep.qp_s[:, 30:]).all() and np.isnan(ep.qp_s[:, :30]).all()
    assert ep.used_safe_action[:, 30:].mean() < 0.1
    u, info = ctrl.act(ep.obs[0, 10:40], ep.u[0, 10:40], ep.obs[0, 40])
    assert u.shape == (1,) and abs(u[0]) <= 2.0 and info["solved"] and info["plan"].shape == (24, 1)
    assert ctrl.model_failures == 0


def test_non_finite_input_takes_the_safe_action_and_a_wrong_shape_raises(shipped_predictor):
    ctrl = latent_mpc(shipped_predictor)
    obs_hist = np.tile([[-1.0, 0.0, 0.0]], (30, 1))
    u_hist = np.zeros((30, 1))
    obs_hist[5, 2] = np.nan
    u, info = ctrl.act(obs_hist, u_hist, np.array([-1.0, 0.0, 0.0]))
    assert info["used_safe_action"] and not info["solved"] and "non-finite" in info["status"]
    assert u.shape == (1,) and u[0] == 0.0
    with pytest.raises(ValueError, match="obs_history"):
        ctrl.act_batch(obs_hist[None, :, :2][0], u_hist[None], np.array([[-1.0, 0.0, 0.0]]))


class _Failing:
    """The shipped model whose identification raises once it is switched on."""

    def __init__(self, model):
        self.model, self.fail = model, False

    def __getattr__(self, name):
        return getattr(self.model, name)

    def identify(self, *args, **kwargs):
        if self.fail:
            raise RuntimeError("identification broke")
        return self.model.identify(*args, **kwargs)


def test_a_failing_model_call_is_counted_and_reported_not_silent(shipped_predictor):
    model = _Failing(shipped_predictor)
    ctrl = latent_mpc(model)
    rng = np.random.default_rng(2)
    th = rng.uniform(-np.pi, np.pi, (2, 31))
    x = np.stack([np.cos(th), np.sin(th), rng.uniform(-2, 2, (2, 31))], axis=-1)
    u_hist = rng.uniform(-2, 2, (2, 30, 1))
    _, first = ctrl.act_batch(x[:, :30], u_hist, x[:, 30])
    assert first.model_error is None and first.solved.all()
    model.fail = True
    u, info = ctrl.act_batch(x[:, :30], u_hist, x[:, 30])
    assert ctrl.model_failures == 1 and "identification broke" in info.model_error
    assert info.used_safe_action.all() and all("model_error" in s for s in info.status)
    # the safe action is the previous plan shifted by one step
    np.testing.assert_array_equal(u, first.plan[:, 1])


@pytest.mark.parametrize("speed_weight", [0.1, 0.035])
def test_gauss_newton_latent_cost_equals_the_task_cost_at_its_linearisation_points(shipped_predictor, speed_weight):
    model, task = shipped_predictor, PendulumSwingUp(speed_weight=speed_weight)
    th = np.array([0.0, 0.3, -1.0, 2.0, 3.0])
    w = np.array([0.0, 1.0, -2.0, 3.0, 0.5])
    z_bar = model.encode(np.stack([np.cos(th), np.sin(th), w], axis=1))[None].astype(np.float64)
    J, rho, z_t = gauss_newton_factors(model, task, z_bar, 0.0, np.zeros(2))
    Q = np.swapaxes(J, -1, -2) @ J
    x = model.decode(z_bar[0].astype(np.float32)).astype(np.float64)
    cost = np.arctan2(x[:, 1], x[:, 0]) ** 2 + speed_weight * x[:, 2] ** 2
    d = z_bar[0] - z_t[0]
    np.testing.assert_allclose(np.einsum("ki,kij,kj->k", d, Q[0], d), cost, rtol=1e-3, atol=1e-4)
    assert np.all(np.linalg.eigvalsh(Q[0]) > -1e-9)


@pytest.mark.parametrize("bad, needle", [({"speed_weight": 0.0}, "speed_weight"), ({"horizon": 0}, "horizon"),
                                         ({"sqp_starts": "high"}, "sqp_starts"), ({"ridge": -1.0}, "ridge"),
                                         ({"upright_cos": 1.5}, "upright_cos"), ({"pump_cap": float("nan")}, "pump_cap"),
                                         ({"nonsense": 1}, "unknown MPC setting"), ({"horizon": 2.5}, "horizon must be int")])
def test_bad_settings_are_refused_by_name(bad, needle):
    with pytest.raises(ValueError, match=needle):
        controller_settings(bad)


def test_settings_go_to_the_core_or_the_task():
    config, task = controller_settings({"sqp_iterations": 1, "speed_weight": 0.1, "multi_start_away": False})
    assert (config.sqp_iterations, task.speed_weight, task.multi_start_away) == (1, 0.1, False)
    assert isinstance(task, PendulumSwingUp) and not hasattr(config, "speed_weight")


class _Hold:
    """A gentle fixed torque pattern (for making a trajectory)."""

    name = "hold"
    needs_history = False

    def reset(self, n=None):
        self.t = 0

    def act_batch(self, obs_history, u_history, obs):
        self.t += 1
        return np.full((len(obs), 1), 0.5 * np.sin(0.3 * self.t)), {}


def test_offset_correction_recovers_a_constant_torque_bias(shipped_predictor):
    """If the observed latents follow the model with every torque shifted by 0.3 N·m, the fitted
    bias is 0.3 and the correction is ``B_d · 0.3``."""
    pred = shipped_predictor
    system = Pendulum()
    E, k = 2, 5
    ep = run_batch(system, system.nominal_params(E), system.initial_state(np.random.default_rng(3), E, "gym"),
                   _Hold(), steps=30, excitation=None, history=0)
    xh, uh, obs = ep.obs[:, :-1], ep.u, ep.obs[:, -1]
    ident = pred.identify(xh, uh)
    A, B = ident.A_d.astype(np.float64), ident.B_d.astype(np.float64)
    z = pred.encode(np.concatenate([xh[:, -k:], obs[:, None]], axis=1)).astype(np.float64)
    drive = z[:, 1:] - np.einsum("eij,ekj->eki", A, z[:, :-1]) - np.einsum("eij,ekj->eki", B, uh[:, -k:])
    o = drive.mean(axis=1) - 0.3 * B[:, :, 0]  # so the mean residual is B·0.3
    ctrl = LatentMPC(pred, PendulumSwingUp(), LatentMPCConfig(offset_steps=k))
    np.testing.assert_allclose(ctrl._offset_correction(xh[:, -k:], uh[:, -k:], obs, A, B, o), 0.3 * B[:, :, 0],
                               rtol=1e-6, atol=1e-9)
    o_wrong = o + 0.1 * B[:, :, 0]
    assert not np.allclose(ctrl._offset_correction(xh[:, -k:], uh[:, -k:], obs, A, B, o_wrong), 0.3 * B[:, :, 0])


def test_round_trip_target_makes_the_lifted_cost_of_the_current_state_its_task_cost(shipped_predictor):
    """With the state's own round-trip error as the residual's zero, the Gauss–Newton cost at
    ``encode(x)`` is exactly ``θ² + w θ̇²`` of the observed x (the shipped decoder reads states
    near upright off by a few hundredths of a radian, so the target's error alone is not)."""
    model, task = shipped_predictor, PendulumSwingUp()
    th = np.array([-0.1, -0.07, 0.0, 0.05, 0.15])
    w = np.array([0.0, 0.2, -0.3, 0.0, 0.5])
    obs = np.stack([np.cos(th), np.sin(th), w], axis=1)
    zero = round_trip_target(model, task, obs)
    assert zero.shape == (5, 2) and np.abs(zero[1, 0]) > 2e-3
    z_bar = model.encode(obs)[:, None].astype(np.float64)
    J, rho, z_t = gauss_newton_factors(model, task, z_bar, 0.0, zero)
    r = np.einsum("ekij,ekj->eki", J, z_bar - z_t)[:, 0]
    np.testing.assert_allclose((r ** 2).sum(axis=1), th ** 2 + 0.035 * w ** 2, rtol=1e-4, atol=1e-7)


@pytest.fixture(scope="module")
def cartpole_model(tmp_path_factory):
    """A small untrained VCNODETI of the cart-pole (obs 5, force 1) saved and loaded as a checkpoint."""
    system = CartPole()
    cfg = VCNODETIConfig(obs_dim=system.obs_dim, action_dim=system.action_dim, dt=system.dt, latent_dim=6,
                         embed_dim=4, hidden=16, hidden_layers=2, lstm_hidden=8, lstm_layers=1)
    import torch

    torch.manual_seed(0)
    norm = {"x": MinMaxNormalizer([-2.4, -1, -1, -5, -10], [2.4, 1, 1, 5, 10]),
            "u": MinMaxNormalizer.from_bounds(system.action_low, system.action_high)}
    path = save_checkpoint(tmp_path_factory.mktemp("cartpole") / "ckpt", build_model("vcnodeti", cfg), norm,
                           {"system": "cartpole"}, system="cartpole")
    return system, Predictor.load(path)


def test_the_core_drives_a_cartpole_model_with_a_generic_task(cartpole_model):
    system, model = cartpole_model
    target = system.observe(np.zeros((1, 4)))[0]  # upright, at rest, track centre
    task = ObservationTask(system, target, weights=np.ones(system.obs_dim), near=np.full(system.obs_dim, 0.1))
    ctrl = LatentMPC(model, task, LatentMPCConfig(horizon=10, sqp_iterations=2, sqp_starts="shifted,high,low"))
    E = 3
    rng = np.random.default_rng(0)
    params = system.nominal_params(E)
    ep = run_batch(system, params, system.initial_state(rng, E, "gym"), ctrl, steps=36,
                   excitation=rng.uniform(-10, 10, (E, 30, 1)), history=30)
    u = ep.u[:, 30:]
    assert u.shape == (E, 6, 1) and np.all(np.abs(u) <= system.action_high[0])
    assert ctrl.model_failures == 0 and not np.all(u == 0)  # it planned something
    assert ep.used_safe_action[:, 30:].mean() < 0.5
    _, info = ctrl.act_batch(ep.obs[:, -31:-1], ep.u[:, -30:], ep.obs[:, -1])
    assert info.plan.shape == (E, 10, 1) and info.z_pred.shape == (E, 10, 6) and np.isfinite(info.z_pred).all()
    bad = ep.obs[:, -31:-1].copy()
    bad[0, 3, 1] = np.nan
    u_bad, after = ctrl.act_batch(bad, ep.u[:, -30:], ep.obs[:, -1])
    assert after.used_safe_action[0] and not after.used_safe_action[1:].any()
    np.testing.assert_array_equal(u_bad[0], info.plan[0, 1])  # the previous plan, shifted


@pytest.mark.closed_loop
def test_a_plan_does_not_depend_on_what_the_workspace_solved_before(shipped_predictor):
    """OSQP adapts its step size rho during a solve and keeps it: without restoring it, the same
    step planned after another episode differed by 3e-3 N·m (now 2e-10, rounding)."""
    from vcnode.mpc.excitation import make_excitation
    from vcnode.mpc.tasks import latent_mpc
    from vcnode.systems.pendulum import Pendulum

    params, start = np.array([[9.0, 1.1, 0.9], [12.0, 0.8, 1.1]]), np.array([[np.pi, 0.0], [1.0, -0.5]])
    first = run_batch(Pendulum(), params, start, latent_mpc(shipped_predictor), steps=31,
                      excitation=make_excitation("pump", 2, 0, 30), history=30)
    window = (first.obs[:, :30], first.u[:, :30], first.obs[:, 30])
    mpc = latent_mpc(shipped_predictor)
    _, fresh = mpc.act_batch(*window)
    run_batch(Pendulum(), params[::-1], start, mpc, steps=80, excitation=make_excitation("pump", 2, 0, 30), history=30)
    mpc.reset(2)
    _, again = mpc.act_batch(*window)
    np.testing.assert_allclose(again.plan, fresh.plan, rtol=0, atol=1e-8)
