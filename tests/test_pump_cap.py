"""The pendulum task's energy cap on the applied torque (``PendulumSwingUp.pump_cap``,
:mod:`vcnode.mpc.pendulum.energy`): the energy it reads, the torques it stops (away from
upright: cos θ at most ``upright_cos``), and the controller applying it, to its first control only."""

import numpy as np
import pytest

from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.excitation import make_excitation
from vcnode.mpc.pendulum.energy import cap_pumping, energy_excess
from vcnode.mpc.tasks import controller_settings, latent_mpc
from vcnode.systems.pendulum import Pendulum


def obs_of(theta, theta_dot):
    theta, theta_dot = np.atleast_1d(theta), np.atleast_1d(theta_dot)
    return np.column_stack([np.cos(theta), np.sin(theta), theta_dot])


def test_energy_excess_is_zero_upright_at_rest_and_minus_two_hanging_still():
    obs = obs_of([0.0, np.pi, np.pi, np.pi / 2], [0.0, 0.0, 6.0, 3.0])
    h = energy_excess(obs, np.array([9.0, 9.0, 9.0, 9.0]))
    # hanging with θ̇² / (2a) = 2: just enough to reach upright
    np.testing.assert_allclose(h, [0.0, -2.0, 0.0, 0.5 - 1.0])
    assert np.isnan(energy_excess(obs[:2], np.array([np.nan, 0.0]))).all()


def test_only_torques_that_add_energy_above_the_cap_away_from_upright_are_stopped():
    a = np.full(6, 10.0)
    # 0, 1: too much energy, pushing along θ̇ (stopped) and against it (braking, kept);
    # 2: too much energy but within the cos gate; 3: below the cap; 4: no identified a;
    # 5: too much energy, θ̇ < 0, pushing along it
    obs = obs_of([np.pi, np.pi, 0.1, np.pi, np.pi, -2.0], [8.0, 8.0, 6.0, 5.0, 8.0, -7.0])
    a[4] = np.nan
    u = np.array([[2.0], [-2.0], [2.0], [2.0], [2.0], [-1.5]])
    capped_u, capped = cap_pumping(u, obs, a, cap=0.3, max_cos=0.98)
    np.testing.assert_array_equal(capped, [True, False, False, False, False, True])
    np.testing.assert_array_equal(capped_u[:, 0], [0.0, -2.0, 2.0, 2.0, 2.0, 0.0])
    np.testing.assert_array_equal(u[:, 0], [2.0, -2.0, 2.0, 2.0, 2.0, -1.5])  # the input is not changed


def test_the_controller_caps_its_first_control_only(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    fixed = dict(sqp_starts="shifted", terminal_energy_weight=0.0)
    _, free = latent_mpc(model, settings=dict(pump_cap=float("inf"), **fixed)).act_batch(xh, uh, obs)
    # a cap below any energy stops every torque that adds energy away from upright
    ctrl = latent_mpc(model, settings=dict(pump_cap=-3.0, **fixed))
    u, capped = ctrl.act_batch(xh, uh, obs)
    pumping = (free.plan[:, 0, 0] * obs[:, 2] > 0) & (obs[:, 0] <= ctrl.task.upright_cos)
    assert pumping.any() and not pumping.all()
    np.testing.assert_array_equal(u[pumping, 0], 0.0)
    np.testing.assert_allclose(u[~pumping], free.plan[~pumping, 0], atol=1e-9)
    np.testing.assert_allclose(capped.plan[:, 1:], free.plan[:, 1:], atol=1e-9)
    assert np.isfinite(ctrl.shaping.accel).all()


@pytest.mark.closed_loop
def test_in_closed_loop_no_torque_adds_energy_above_the_cap(shipped_predictor):
    model, system = shipped_predictor, Pendulum()
    params = np.array([[10.0, 1.3, 1.05], [9.0, 1.5, 1.0], [12.0, 1.1, 1.0]])
    E, cap = len(params), 0.1
    ctrl = latent_mpc(model, settings=dict(pump_cap=cap))
    ep = run_batch(system, params, np.tile([np.pi, 0.0], (E, 1)), ctrl, steps=110,
                   excitation=make_excitation("pump", E, 0, 30), history=30)
    x, u = ep.obs[:, 30:110], ep.u[:, 30:110, 0]
    h = energy_excess(x.reshape(-1, 3), np.repeat(ctrl.shaping.accel, 80)).reshape(E, 80)
    over = (h > cap) & (x[..., 0] <= ctrl.task.upright_cos)
    assert over.any()  # the case arose
    assert np.all(u[over] * x[..., 2][over] <= 0)


def test_the_cap_and_the_away_region_are_checked_settings():
    assert controller_settings({"pump_cap": float("inf")})[1].pump_cap == float("inf")  # inf: off
    with pytest.raises(ValueError, match="pump_cap"):
        controller_settings({"pump_cap": float("nan")})
    for bad in (1.5, -1.01, float("nan")):
        with pytest.raises(ValueError, match="upright_cos"):
            controller_settings({"upright_cos": bad})
