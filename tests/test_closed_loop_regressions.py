"""Closed-loop regression cases of the learned MPC on particular instances, each with where it
came from. A rate over several seeds, not one episode, wherever the outcome of one episode
can turn on the last bits of the arithmetic.

- The plans of the controller before the real-time step, on recorded episodes: in
  ``tests/test_realtime_plans.py``.
- **A nominal pendulum hanging down** (g 10, m 1, l 1) after open-loop Perlin excitation seeds:
  seed 1 on mujoco-pendulum (single episode), seeds 0–5 through Gymnasium's own Pendulum-v1
  (at least 5 held), seeds 0–11 batched (at least 10 held). With the shipped model all 12
  seeds were held when these cases were written.
- **Pendulums held off upright** (``HELD_OFF``): instances of a development evaluation
  (``draw_instances(Pendulum(), 1000, 505, 30)``, Gymnasium's starts) that the shipped model
  without the integral action held still 0.10–0.13 rad off upright, or nearly so; the default
  (with it) holds them nearer upright.
"""

import gymnasium as gym
import numpy as np
import pytest

from vcnode.evaluate.control import ControlEvalConfig, draw_instances, episode_excitation
from vcnode.mpc.closed_loop import excitation_actions, run_batch, run_env_episode
from vcnode.mpc.pendulum.success import success_strict
from vcnode.mpc.tasks import latent_mpc
from vcnode.systems import get_system
from vcnode.systems.pendulum import Pendulum

pytestmark = pytest.mark.closed_loop

NOMINAL = np.array([[10.0, 1.0, 1.0]])
DOWN = np.array([[np.pi, 0.0]])
SWING_SEED = 1


def _strict(ep) -> bool:
    return bool(success_strict(ep.theta, ep.state[..., 1])[0])


@pytest.fixture(scope="module")
def learned(shipped_predictor):
    return latent_mpc(shipped_predictor)


def test_learned_mpc_swings_up_and_holds_on_mujoco_pendulum(learned):
    ep = run_batch(get_system("mujoco-pendulum"), NOMINAL, DOWN, learned, steps=200,
                   excitation=excitation_actions(SWING_SEED, 1))
    assert _strict(ep), f"final |θ| {np.abs(ep.theta[0, -50:]).max():.3f}, return {ep.returns[0]:.1f}"
    assert not ep.used_safe_action[0, 30:].any()


def test_learned_mpc_swings_up_and_holds_on_gymnasium_pendulum_v1(learned):
    """Through Gymnasium's own ``reset``/``step`` (float32 observations): a nominal pendulum
    after each of 6 excitation seeds. A rate, not one episode: near upright the closed loop
    can settle either still or into a slow ±0.15 rad cycle, and which one a single episode
    ends in can turn on the last bits of the arithmetic (it did between two CPUs)."""
    env = gym.make("Pendulum-v1")
    eps = [run_env_episode(env, NOMINAL[0], DOWN[0], learned, steps=200, excitation=excitation_actions(s, 1)[0])
           for s in range(6)]
    env.close()
    ok = [_strict(ep) for ep in eps]
    assert sum(ok) >= 5, [f"{np.abs(ep.theta[0, -50:]).max():.3f}" for ep in eps]


def test_learned_mpc_swing_up_rate_over_excitation_seeds(learned):
    seeds = range(12)
    exc = np.concatenate([excitation_actions(s, 1) for s in seeds])
    n = len(exc)
    ep = run_batch(Pendulum(), np.repeat(NOMINAL, n, 0), np.repeat(DOWN, n, 0), learned, steps=200, excitation=exc)
    ok = success_strict(ep.theta, ep.state[..., 1])
    assert ok.sum() >= 10, f"strict successes {ok.astype(int)}"


#: instances of the development evaluation (seed 505, 1000 instances, Gymnasium starts) that
#: the shipped model without the integral held still off upright (|mean θ| 0.10-0.13 rad over
#: the last 50 steps) or nearly so, with the start states and excitation of that evaluation
HELD_OFF = [514, 890, 895, 9, 22, 42, 54, 64, 89, 137, 153]


@pytest.mark.closed_loop
def test_the_integral_walks_pendulums_held_off_upright_back(shipped_predictor, shipped_model_dir):
    """Over the group the default controller (with the integral) holds them nearer upright than
    the controller without it (here the median |mean θ| of the last 50 steps went from 0.050 to
    0.002 rad) and at least as many by the strict rule (9 and 11 of 11): rates, because single
    such instances are marginal and flip with the batch they run in."""
    system = Pendulum()
    params, starts, exc = draw_instances(system, 1000, 505, 30)
    idx = np.array(HELD_OFF)
    cfg = ControlEvalConfig(model=str(shipped_model_dir))
    results = {}
    for name, settings in (("off", dict(held_integral_gain=0.0)), ("default", {})):
        ep = run_batch(system, params[idx], starts["gym"][idx], latent_mpc(shipped_predictor, settings=settings),
                       steps=200, excitation=episode_excitation(cfg, exc[idx]), history=30)
        results[name] = (success_strict(ep.theta, ep.state[..., 1]), np.abs(ep.theta[:, -50:].mean(axis=1)))
    (strict_off, off_by_off), (strict_on, off_by_on) = results["off"], results["default"]
    assert np.median(off_by_on) < 0.01 and np.median(off_by_on) < 0.5 * np.median(off_by_off)
    assert strict_on.sum() >= max(len(idx) - 2, strict_off.sum())
