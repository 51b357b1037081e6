"""Move suppression near upright (``LatentMPCConfig.held_move_weight``): its QP terms are the
cost they claim to be, and in closed loop it turns the period-two ±2 N·m chatter of short,
light pendulums into a still hold."""

import numpy as np
import pytest
import torch

from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.controllers import LatentMPCConfig, LatentMPCController, mpc_config
from vcnode.mpc.cost import move_cost, move_terms
from vcnode.mpc.excitation import make_excitation
from vcnode.systems.pendulum import Pendulum

from test_controllers import shipped_predictor

torch.set_num_threads(1)


def test_move_terms_are_the_move_cost_in_the_qp_form():
    rng = np.random.default_rng(0)
    e, H, nu = 5, 24, 1
    w = rng.uniform(0.0, 0.1, e)
    u_last = rng.uniform(-2, 2, (e, nu))
    U = rng.uniform(-2, 2, (e, H, nu))
    dP, dq = move_terms(w, u_last, H)
    flat = U.reshape(e, H * nu)
    qp_form = 0.5 * np.einsum("ei,eij,ej->e", flat, dP, flat) + np.einsum("ei,ei->e", dq, flat)
    np.testing.assert_allclose(qp_form + w * (u_last ** 2).sum(axis=1), move_cost(w, u_last, U), rtol=1e-12)
    direct = w * (((U[:, 0] - u_last) ** 2).sum(axis=1) + ((U[:, 1:] - U[:, :-1]) ** 2).sum(axis=(1, 2)))
    np.testing.assert_allclose(move_cost(w, u_last, U), direct, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(dP) >= -1e-12)  # convex: the QP stays convex


def test_held_move_suppression_stops_the_chatter_of_short_light_pendulums():
    """Two short pendulums (l ≈ 0.45 m; instances 0 and 72 of the seed-2026 evaluation) from
    hanging down: without the weight the learned MPC holds them near upright with torques
    that flip between about ±2 N·m every step; with it the torque settles and the strict rule
    passes."""
    model = shipped_predictor()
    system = Pendulum()
    params = np.array([[7.62, 1.07, 0.43], [8.02, 0.81, 0.53]])
    state0 = system.initial_state(np.random.default_rng(0), 2, "down")
    out = {}
    for w in (0.0, 0.01):
        ctrl = LatentMPCController(model, LatentMPCConfig(held_move_weight=w))
        out[w] = run_batch(system, params, state0, ctrl, steps=200, excitation=make_excitation("pump", 2, 0, 30))
    chatter = np.abs(np.diff(out[0.0].u[:, -50:, 0], axis=1)).mean(axis=1)
    assert np.all(chatter > 1.0), chatter
    held = out[0.01]
    assert np.all(np.abs(np.diff(held.u[:, -50:, 0], axis=1)).mean(axis=1) < 0.1)
    assert np.all(np.abs(held.theta[:, -50:]) < 0.1) and np.all(np.abs(held.state[:, -50:, 1]) < 0.5)


def test_held_move_weight_is_checked():
    assert mpc_config({"held_move_weight": 0.01}).held_move_weight == 0.01
    with pytest.raises(ValueError, match="held_move_weight"):
        mpc_config({"held_move_weight": -1.0})
