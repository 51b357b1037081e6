"""The pendulum task's terminal energy term (``PendulumSwingUp.terminal_energy_weight``): the
energy deficit of the decoded state (:func:`vcnode.mpc.pendulum.energy.energy_deficit`), its
merge into the Riccati terminal (:func:`vcnode.mpc.cost.add_scalar_terminal`), the identified
gravity acceleration it is scaled by, the planned cost counting it, and the controller planning
with it away from upright (cos θ at most ``upright_cos``) only."""

import numpy as np
import pytest

from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.cost import add_scalar_terminal
from vcnode.mpc.energy_lqr import EnergyLQRController
from vcnode.mpc.excitation import make_excitation
from vcnode.mpc.pendulum.energy import energy_deficit
from vcnode.mpc.pendulum.heaviness import identified_gravity_acceleration
from vcnode.mpc.sqp import rollout
from vcnode.mpc.task import TerminalTerm
from vcnode.mpc.tasks import controller_settings, latent_mpc
from vcnode.systems.pendulum import Pendulum


def test_energy_deficit_is_zero_upright_at_rest_and_minus_two_hanging_still(shipped_predictor):
    model = shipped_predictor
    x = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 3.0]])
    a = np.array([15.0, 15.0, 15.0])
    h, _ = energy_deficit(model, model.encode(x), a)
    # the decoder's round trip is not exact: a few hundredths
    np.testing.assert_allclose(h, [0.0, -2.0, 9.0 / 30.0 - 1.0], atol=0.05)
    # a heavier pull (larger a) makes the same speed worth less energy
    h2, _ = energy_deficit(model, model.encode(x[2:]), np.array([30.0]))
    assert h2[0] < h[2]


def test_energy_deficit_gradient_matches_finite_differences(shipped_predictor):
    model = shipped_predictor
    z = np.asarray(model.encode(np.array([[0.3, 0.95, -2.0], [-0.8, -0.6, 4.0]])), dtype=np.float64)
    a = np.array([12.0, 20.0])
    _, grad = energy_deficit(model, z, a)
    eps = 1e-3
    for i in range(z.shape[1]):
        dz = np.zeros_like(z)
        dz[:, i] = eps
        num = (energy_deficit(model, z + dz, a)[0] - energy_deficit(model, z - dz, a)[0]) / (2 * eps)
        np.testing.assert_allclose(grad[:, i], num, atol=2e-2 * (1 + np.abs(num).max()))


def test_the_merged_terminal_is_the_sum_of_both_quadratics_up_to_a_constant():
    rng = np.random.default_rng(3)
    E, nz = 4, 6
    M = rng.normal(size=(E, nz, nz))
    Qf = M @ M.transpose(0, 2, 1) + 0.1 * np.eye(nz)
    z_f, z_bar, grad = rng.normal(size=(3, E, nz))
    h, w = rng.normal(size=E), np.array([0.0, 1.0, 5.0, 20.0])
    Qn, zn = add_scalar_terminal(Qf, z_f, z_bar, h, grad, w)

    def both(z):
        d = z - z_f
        return np.einsum("ei,eij,ej->e", d, Qf, d) + w * (h + np.einsum("en,en->e", grad, z - z_bar)) ** 2

    def merged(z):
        d = z - zn
        return np.einsum("ei,eij,ej->e", d, Qn, d)

    z1, z2 = rng.normal(size=(2, E, nz))
    np.testing.assert_allclose(both(z1) - merged(z1), both(z2) - merged(z2), rtol=1e-9, atol=1e-8)
    np.testing.assert_array_equal(Qn[0], Qf[0])  # weight 0 keeps the terminal
    np.testing.assert_allclose(zn[0], z_f[0])
    # a non-finite deficit is dropped, not spread
    Qb, zb = add_scalar_terminal(Qf, z_f, z_bar, np.array([np.nan, 1.0, 1.0, 1.0]), grad, np.ones(E))
    assert np.all(np.isfinite(Qb)) and np.all(np.isfinite(zb))
    np.testing.assert_allclose(zb[0], z_f[0])


@pytest.mark.closed_loop
def test_identified_gravity_acceleration_follows_3g_over_2l(shipped_predictor):
    model, system = shipped_predictor, Pendulum()
    params = np.array([[6, 1, 1.3], [8, 1, 1], [10, 1, 1], [12, 1, 0.8], [14, 1, 0.7]], dtype=float)
    E = len(params)
    ep = run_batch(system, params, np.tile([np.pi, 0.0], (E, 1)), EnergyLQRController(params), steps=30,
                   excitation=make_excitation("pump", E, 0, 30), history=30)
    ident = model.identify(ep.obs[:, :30], ep.u[:, :30])
    a = identified_gravity_acceleration(model, ident.A_d, ident.o_d)
    true = 1.5 * params[:, 0] / params[:, 2]  # 6.9 ... 30 rad/s²
    assert np.all(np.abs(a / true - 1) < 0.3)
    assert np.all(np.diff(a) > 0)  # ordered as the truth is


def test_the_controller_plans_with_the_energy_term_away_from_upright_only(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    cut = float(np.median(obs[:, 0]))
    away = obs[:, 0] <= cut
    assert away.any() and not away.all()
    # "away from upright" moved to the median cos θ of the batch, the same for both
    fixed = dict(offset_steps=0, held_integral_gain=0.0, sqp_starts="shifted", embedding_shift=0.0,
                 swing_torque_scale=1.0, upright_cos=cut)
    _, plain = latent_mpc(model, settings=dict(terminal_energy_weight=0.0, **fixed)).act_batch(xh, uh, obs)
    ctrl = latent_mpc(model, settings=dict(terminal_energy_weight=20.0, **fixed))
    _, energy = ctrl.act_batch(xh, uh, obs)
    assert plain.solved.all() and energy.solved.all()
    np.testing.assert_allclose(ctrl.shaping.accel, identified_gravity_acceleration(model, A, o), rtol=1e-5)
    np.testing.assert_allclose(energy.plan[~away], plain.plan[~away], atol=2e-2)
    assert np.any(np.abs(energy.plan[away] - plain.plan[away]) > 0.1)  # the term mattered
    # its plans end with less energy missing than those planned without it
    a = ctrl.shaping.accel[away]
    h_energy = energy_deficit(model, rollout(A, B, o, z0, energy.plan)[away, -1], a)[0]
    h_plain = energy_deficit(model, rollout(A, B, o, z0, plain.plan)[away, -1], a)[0]
    assert np.mean(np.abs(h_energy)) < np.mean(np.abs(h_plain))
    ctrl.reset(len(A))
    assert ctrl.shaping.accel is None


def test_the_planned_cost_counts_the_energy_term(pendulum_windows):
    model, A, B, o, z0, *_ = pendulum_windows
    ctrl = latent_mpc(model, settings=dict(sqp_starts="shifted"))
    U = np.random.default_rng(0).uniform(-2, 2, (len(A), 24, 1))
    target = np.zeros((len(A), 2))
    accel = identified_gravity_acceleration(model, A, o)
    term = TerminalTerm(np.full(len(A), 7.0), accel, lambda z, a: energy_deficit(model, z, a))
    base = ctrl.planner.plan_cost(A, B, o, z0, U, target)
    with_energy = ctrl.planner.plan_cost(A, B, o, z0, U, target, terminal=term)
    h, _ = energy_deficit(model, rollout(A, B, o, z0, U)[:, -1], accel)
    np.testing.assert_allclose(with_energy - base, 7.0 * h**2, rtol=1e-9)


def test_the_terminal_term_is_the_tasks_energy_term_away_from_upright(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    ctrl = latent_mpc(model, settings=dict(terminal_energy_weight=7.0))
    ctrl.act_batch(xh, uh, obs)
    term = ctrl.shaping.terminal(obs)
    away = obs[:, 0] <= ctrl.task.upright_cos
    np.testing.assert_array_equal(term.weight, np.where(away, 7.0, 0.0))
    np.testing.assert_array_equal(term.arg[away], ctrl.shaping.accel[away])
    h, dh = term.fn(z0, term.arg)
    np.testing.assert_array_equal(h, energy_deficit(model, z0, term.arg)[0])
    assert latent_mpc(model, settings=dict(terminal_energy_weight=0.0)).shaping.terminal(obs) is None


@pytest.mark.parametrize("weight", [-1.0, float("nan"), float("inf")])
def test_terminal_energy_weight_is_a_checked_setting(weight):
    with pytest.raises(ValueError, match="terminal_energy_weight"):
        controller_settings({"terminal_energy_weight": weight})
    assert controller_settings({"terminal_energy_weight": 0})[1].terminal_energy_weight == 0.0  # 0: off
