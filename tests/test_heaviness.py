"""The identified gravity torque (:mod:`vcnode.mpc.pendulum.heaviness`): read off the shipped
model's identified latent system, it orders pendulums by their true m·g·l/2."""

import numpy as np
import pytest

from vcnode.evaluate.breakdown import gravity_torque
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.energy_lqr import EnergyLQRController
from vcnode.mpc.excitation import make_excitation
from vcnode.mpc.pendulum.heaviness import identified_gravity_torque
from vcnode.systems.pendulum import Pendulum


@pytest.mark.closed_loop
def test_identified_gravity_torque_orders_pendulums_by_weight(shipped_predictor):
    model, system = shipped_predictor, Pendulum()
    # (g, m, l): four light (m g l / 2 <= 2.1 N m), four heavy (>= 7.8 N m), four between
    params = np.array([[7, .6, .7], [8, .7, .6], [10, .6, .6], [7, .7, .8],
                       [10, 1, 1], [9, 1.1, 1], [11, .9, 1.1], [10, 1.2, .8],
                       [12, 1.3, 1.1], [13, 1.2, 1.1], [10, 1.4, 1.3], [11, 1.3, 1.2]], dtype=float)
    true = gravity_torque(params)
    E = len(params)
    ep = run_batch(system, params, np.tile([np.pi, 0.0], (E, 1)), EnergyLQRController(params), steps=30,
                   excitation=make_excitation("pump", E, 0, 30), history=30)
    ident = model.identify(ep.obs[:, :30], ep.u[:, :30])
    est = identified_gravity_torque(model, ident.A_d, ident.B_d, ident.o_d)
    assert est.shape == (E,) and np.all(np.isfinite(est)) and np.all(est > 0)
    ranks = lambda v: np.argsort(np.argsort(v))
    assert np.corrcoef(ranks(est), ranks(true))[0, 1] > 0.8
    assert est[:4].max() < est[8:].min()


def test_a_system_whose_torque_does_nothing_gives_nan(shipped_predictor):
    model = shipped_predictor
    nz = model.encode(np.zeros((1, 3))).shape[-1]
    A, B, o = np.eye(nz)[None], np.zeros((1, nz, 1)), np.zeros((1, nz))
    assert np.isnan(identified_gravity_torque(model, A, B, o)).all()
