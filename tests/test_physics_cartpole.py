"""The cart-pole's rows that need no training: the least-squares fit of its equations recovers
(g, m_cart, m_pole, l) of random instances from the 30-step context (exactly on noise-free
windows, within a stated tolerance with noisy observations), its open-loop prediction is far
better than the nominal equations', and a window that cannot be fitted falls back to nominal."""

from pathlib import Path

import numpy as np
import pytest

from vcnode.data.randomize import sample_params
from vcnode.evaluate.identify import run_identify_benchmark
from vcnode.evaluate.physics import physics_predictions
from vcnode.evaluate.physics_cartpole import fit_window
from vcnode.systems.cartpole import CartPole
from vcnode.systems.mujoco_cartpole import MujocoCartPole

CARTPOLE_MODEL = Path(__file__).resolve().parents[1] / "assets" / "models" / "mujoco-cartpole-vcnodeti"


def _windows(system, n: int, seed: int, noise: float = 0.0):
    """61-step windows of ``n`` random instances from CartPole's ``random`` starts under uniform
    forces beyond the ±10 N bound (the cart-pole clips), observations with Gaussian noise."""
    rng = np.random.default_rng(seed)
    params = sample_params(system, n, rng)
    state = system.initial_state(rng, n, "random")
    u = rng.uniform(-12.0, 12.0, (n, 61, 1))
    xs = [system.observe(state)]
    for t in range(60):
        state = system.step(state, u[:, t], params)
        xs.append(system.observe(state))
    x = np.stack(xs, axis=1)
    return x + noise * rng.standard_normal(x.shape), u, params


def _rmse(pred: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(((pred - truth) ** 2).mean()))


@pytest.mark.parametrize("system", [CartPole(), MujocoCartPole()], ids=["cartpole", "mujoco-cartpole"])
def test_the_fit_recovers_noise_free_instances_and_beats_the_nominal_equations(system):
    x, u, params = _windows(system, 60, 4)
    np.testing.assert_allclose(fit_window(x, u), params, rtol=1e-8)
    rows = physics_predictions(x, u, system.name)
    truth = x[:, 31:61]
    fitted_open, fitted_one = rows["least-squares fit"]
    nominal_open, nominal_one = rows["nominal equations"]
    assert fitted_open.shape == fitted_one.shape == truth.shape == (60, 30, 5)
    assert _rmse(fitted_open, truth) < 1e-9 and _rmse(fitted_one, truth) < 1e-9
    assert _rmse(nominal_open, truth) > 0.05 and _rmse(nominal_one, truth) > 1e-3


def test_with_noisy_observations_the_fit_stays_close_and_far_better_than_nominal():
    x, u, params = _windows(CartPole(), 200, 7, noise=1e-4)
    rel = np.abs(fit_window(x, u) / params - 1)
    # the pole's mass enters only through m_pole·l in the cart's equation, its weakest term
    assert np.all(np.median(rel, axis=0) < [0.005, 0.005, 0.02, 0.005]), np.median(rel, axis=0)
    rows = physics_predictions(x, u, "cartpole")
    truth = x[:, 31:61]
    assert _rmse(rows["least-squares fit"][0], truth) < 0.05 * _rmse(rows["nominal equations"][0], truth)


def test_a_window_that_cannot_be_fitted_falls_back_to_nominal():
    x, u, params = _windows(CartPole(), 3, 9)
    x[0] = x[0, :1]  # at rest for the whole window: no acceleration, a singular fit
    u[0] = 0.0
    x[1, :31, 4] *= -1.0  # the pole's speed mirrored: the fitted length comes out negative
    fit = fit_window(x, u)
    np.testing.assert_array_equal(fit[0], CartPole.nominal)
    np.testing.assert_array_equal(fit[1], CartPole.nominal)
    np.testing.assert_allclose(fit[2], params[2], rtol=1e-8)


def test_the_pendulum_rows_are_unchanged_by_the_dispatch():
    rng = np.random.default_rng(0)
    x, u = rng.normal(size=(4, 61, 3)), rng.uniform(-2, 2, (4, 61, 1))
    x[..., :2] /= np.linalg.norm(x[..., :2], axis=-1, keepdims=True)
    default, named = physics_predictions(x, u), physics_predictions(x, u, "mujoco-pendulum")
    for name in default:
        np.testing.assert_array_equal(default[name][0], named[name][0])


@pytest.mark.cli
def test_the_benchmark_reports_the_cartpole_physics_rows():
    out = run_identify_benchmark(CARTPOLE_MODEL, episodes=30, seed=11, baselines=[], latency=False)
    assert set(out["physics"]) == {"nominal equations", "least-squares fit"}
    assert out["rmse"]["least-squares fit"] < 1e-6 < 0.01 < out["rmse"]["nominal equations"]
    assert len(out["physics"]["least-squares fit"]["rmse_per_feature"]) == 5
