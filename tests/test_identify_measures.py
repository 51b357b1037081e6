"""The identification benchmark's two measures and its rows that need no training: the one-step
prediction is the model's own one-step predict from the true state; the least-squares fit of
the pendulum's equations recovers noise-free instances, the nominal equations do not."""

import numpy as np
import pytest

from vcnode.data.randomize import sample_params
from vcnode.evaluate.identify import _Runner, run_identify_benchmark
from vcnode.evaluate.physics import fit_window, physics_predictions
from vcnode.models.checkpoint import load_checkpoint
from vcnode.systems.pendulum import Pendulum


def _windows(n: int, seed: int):
    system = Pendulum()
    rng = np.random.default_rng(seed)
    params = sample_params(system, n, rng)
    state = system.initial_state(rng, n, "gym")
    u = rng.uniform(-2.5, 2.5, (n, 61, 1))  # beyond the bounds too: the pendulum clips
    xs = [system.observe(state)]
    for t in range(60):
        state = system.step(state, u[:, t], params)
        xs.append(system.observe(state))
    return np.stack(xs, axis=1), u, params


def test_the_least_squares_fit_recovers_the_instance_and_the_nominal_equations_do_not():
    x, u, params = _windows(40, 3)
    fit = fit_window(x, u)
    a_fit, b_fit = 1.5 * fit[:, 0] / fit[:, 2], 3 / (fit[:, 1] * fit[:, 2] ** 2)
    a, b = 1.5 * params[:, 0] / params[:, 2], 3 / (params[:, 1] * params[:, 2] ** 2)
    np.testing.assert_allclose(a_fit, a, rtol=1e-6)
    np.testing.assert_allclose(b_fit, b, rtol=1e-6)
    rows = physics_predictions(x, u)
    truth = x[:, 31:61]
    fitted_open, fitted_one = rows["least-squares fit"]
    nominal_open, nominal_one = rows["nominal equations"]
    assert np.abs(fitted_open - truth).max() < 1e-6 and np.abs(fitted_one - truth).max() < 1e-9
    assert np.abs(nominal_open - truth).max() > 0.1 and np.abs(nominal_one - truth).max() > 1e-3


def test_the_one_step_measure_is_the_models_own_one_step_prediction(shipped_model_dir, shipped_predictor):
    x, u, params = _windows(3, 5)
    runner = _Runner(load_checkpoint(shipped_model_dir))
    one = runner.predict_one_step_raw(x, u, params)
    assert one.shape == (3, 30, 3)
    for k in (0, 17, 29):
        direct = shipped_predictor.predict(x[:, :30], u[:, :30], x[:, 30 + k], u[:, 30 + k:31 + k])[0, :, 0]
        np.testing.assert_allclose(one[:, k], direct, atol=1e-5)


@pytest.mark.cli
def test_the_benchmark_reports_both_measures_for_models_and_physics(shipped_model_dir):
    out = run_identify_benchmark(shipped_model_dir, episodes=40, seed=9, baselines=["cnode_vae"], latency=False)
    main = out["models"]["mujoco-pendulum-vcnodeti"]
    assert main["one_step"]["rmse"] < main["rmse"]  # errors compound open loop
    assert len(main["one_step"]["rmse_per_step"]) == 30
    assert out["models"]["mujoco-pendulum-cnode-vae"]["one_step"] is None  # it cannot start from x0
    assert set(out["physics"]) == {"nominal equations", "least-squares fit"}
    assert out["rmse_one_step"]["least-squares fit"] < 1e-4 < out["rmse_one_step"]["nominal equations"]
    assert out["rmse"]["hold"] > out["rmse_one_step"]["hold"]
