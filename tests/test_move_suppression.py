"""Move suppression near upright (``LatentMPCConfig.held_move_weight``, off by default since
the fifth-stage model): its QP terms are the cost they claim to be, and in closed loop it turns
the period-two ±2 N·m chatter of short, light pendulums under the model it was tuned on
(``ft1``) into a still hold; the shipped model holds them without it."""

import numpy as np
import pytest
import torch

from vcnode.models.predictor import Predictor
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.controllers import LatentMPCConfig, LatentMPCController, mpc_config
from vcnode.mpc.cost import move_cost, move_terms
from vcnode.mpc.excitation import make_excitation
from vcnode.systems.pendulum import Pendulum

from test_controllers import SHIPPED_MODEL, shipped_predictor

torch.set_num_threads(1)
#: the default model before the window fit (the ensemble's first member), on which the weight was tuned
PREVIOUS_MODEL = SHIPPED_MODEL.parent / "mujoco-pendulum-vcnodeti-ensemble" / "members" / "ft1"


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


#: two short pendulums (l ≈ 0.45 m; instances 0 and 72 of the seed-2026 evaluation)
SHORT_LIGHT = np.array([[7.62, 1.07, 0.43], [8.02, 0.81, 0.53]])


def _from_hanging_down(model, cfg, params=SHORT_LIGHT):
    system = Pendulum()
    state0 = system.initial_state(np.random.default_rng(0), len(params), "down")
    return run_batch(system, params, state0, LatentMPCController(model, cfg), steps=200,
                     excitation=make_excitation("pump", len(params), 0, 30))


def _chatter(ep):
    """Mean |u_k - u_{k-1}| (N·m) over the last 50 steps, per instance."""
    return np.abs(np.diff(ep.u[:, -50:, 0], axis=1)).mean(axis=1)


@pytest.fixture(scope="module")
def previous():
    """The model the move weight was tuned on (``ft1``), loaded once; it has no embedding
    calibration, so its controllers run with ``embedding_shift=0``."""
    return Predictor.load(PREVIOUS_MODEL)


def test_held_move_suppression_stops_the_chatter_of_short_light_pendulums(previous):
    """With the model the weight was tuned on (``ft1``) the learned MPC holds the two short
    pendulums near upright with torques that flip between about ±2 N·m every step; with the
    suppression (weight 0.01, chatter gate 2 N·m) the torque settles and the strict rule passes."""
    free = _from_hanging_down(previous, LatentMPCConfig(held_move_weight=0.0, embedding_shift=0.0))
    assert np.all(_chatter(free) > 1.0), _chatter(free)
    held = _from_hanging_down(previous, LatentMPCConfig(held_move_weight=0.01, held_move_chatter=2.0, embedding_shift=0.0))
    assert np.all(_chatter(held) < 0.1), _chatter(held)
    assert np.all(np.abs(held.theta[:, -50:]) < 0.1) and np.all(np.abs(held.state[:, -50:, 1]) < 0.5)


def test_the_shipped_default_holds_short_light_pendulums_without_suppression():
    """The shipped model (fifth stage) does not chatter like ``ft1``: with the default
    controller (no move suppression) the two short pendulums are held by the strict rule with
    a small torque ripple, not the ±2 N·m flip (see the README: with this model the
    suppression held such pendulums off upright instead)."""
    assert LatentMPCConfig().held_move_weight == 0.0
    ep = _from_hanging_down(shipped_predictor(), LatentMPCConfig())
    assert np.all(_chatter(ep) < 1.0), _chatter(ep)
    assert np.all(np.abs(ep.theta[:, -50:]) < 0.1) and np.all(np.abs(ep.state[:, -50:, 1]) < 0.5)


def test_the_chatter_gate_switches_on_with_chatter_and_latches_while_held(previous):
    """With ``held_move_chatter`` the suppression starts only once the held torque chatters,
    stays on while the instance is held (a gate that let go would let the chatter return),
    and is off again once it leaves the held region; in closed loop (``ft1``) the short
    pendulum is held still."""
    cfg = LatentMPCConfig(held_move_weight=0.01, held_move_chatter=2.0, embedding_shift=0.0)
    ctrl = LatentMPCController(shipped_predictor(), cfg)
    th = np.full(30, 0.02)
    held_obs = np.stack([np.cos(th), np.sin(th), np.zeros(30)], axis=1)[None]  # (1, 30, 3), held near upright
    steady = np.full((1, 30, 1), 0.1)
    chatter = steady.copy()
    chatter[0, -8:, 0] = [2, -2, 2, -2, 2, -2, 2, -2]
    now = held_obs[:, -1]
    ctrl.act_batch(held_obs, steady, now)
    assert not ctrl.suppressing[0]  # held but steady: no suppression
    ctrl.act_batch(held_obs, chatter, now)
    assert ctrl.suppressing[0]  # held and chattering: on
    ctrl.act_batch(held_obs, steady, now)
    assert ctrl.suppressing[0]  # still held: stays on though the torque is steady now
    swinging = held_obs.copy()
    swinging[0, -1] = [np.cos(1.0), np.sin(1.0), 2.0]
    ctrl.act_batch(swinging, steady, swinging[:, -1])
    assert not ctrl.suppressing[0]  # left the held region: off
    ep = _from_hanging_down(previous, cfg, SHORT_LIGHT[:1])
    assert _chatter(ep)[0] < 0.1 and np.all(np.abs(ep.theta[0, -50:]) < 0.1)


def test_held_move_weight_is_checked():
    assert mpc_config({"held_move_weight": 0.01}).held_move_weight == 0.01
    for bad in ({"held_move_weight": -1.0}, {"held_move_chatter": -0.5}):
        with pytest.raises(ValueError, match="held_move_weight and held_move_chatter"):
            mpc_config(bad)
