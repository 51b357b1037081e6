"""Windows of any length: VCNODETI identifies from the last K of its 30 context steps, K = 1..30.

At K = 30 nothing changes (the identification and the training loss are those of the full window,
bit for bit); at short K the torch model and its numpy copy agree and the shipped model's posterior
stays finite and widens; ``train --random-context`` trains on random K and records it in the card;
``evaluate identify --context`` reports a row per model and K whose K = 30 figures are the default
run's, and refuses a bad K in one line before any work.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from vcnode.data.generate import GenerateConfig, generate_dataset
from vcnode.data.windows import CONTEXT, WINDOW
from vcnode.evaluate.identify import format_context_table, run_identify_benchmark
from vcnode.evaluate.physics import fit_window
from vcnode.models.base import standard_normal_kl
from vcnode.models.checkpoint import load_checkpoint, normalizers_from_dict
from vcnode.models.latent import zoh_discretise
from vcnode.models.numpy_identify import window_fit_np
from vcnode.models.predictor import Predictor
from vcnode.models.window_fit import RIDGE, no_information, window_fit
from vcnode.systems.pendulum import Pendulum
from vcnode.train.distributed import part_generator
from vcnode.train.loop import context_steps

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model(shipped_model_dir):
    return load_checkpoint(shipped_model_dir).model.float().eval()


@pytest.fixture(scope="module")
def windows(shipped_model_dir):
    """12 raw 61-step windows of randomised MuJoCo pendulums (Perlin torques) and the same normalised
    with the shipped model's statistics: ``(x_raw, u_raw, x_n, u_n)``."""
    loaded = load_checkpoint(shipped_model_dir)
    ds = generate_dataset(GenerateConfig(system="mujoco-pendulum", episodes=12, steps=WINDOW + 20, seed=606,
                                         actions="perlin"))
    x, u = ds.x[:, 10:10 + WINDOW], ds.u[:, 10:10 + WINDOW]
    x_norm, u_norm = normalizers_from_dict(loaded.normalizer, 3, 1)
    xn = torch.as_tensor(x_norm.transform(x), dtype=torch.float32)
    un = torch.as_tensor(u_norm.transform(u), dtype=torch.float32)
    return x, u, xn, un


def test_the_full_window_is_identified_as_the_written_out_pipeline(model, windows):
    """K = 30: identify is the model's own pipeline over all 30 steps, bit for bit (encoder, LSTM,
    window fit, heads, ZOH), and the last 30 of a longer-looking slice change nothing."""
    _, _, xn, un = windows
    x, u = xn[:, :CONTEXT], un[:, :CONTEXT]
    with torch.no_grad():
        ident = model.identify(x, u)
        mean, logvar = model.dynamics_encoder(torch.cat([model.encoder(x), u], dim=-1))
        extra_mean, extra_logvar = model.fit_net(window_fit(x, u, model.config.dt)).chunk(2, dim=-1)
        mean, logvar = mean + extra_mean, logvar + extra_logvar
        disc = zoh_discretise(model.system(mean))
        same_slice = model.identify(xn[:, CONTEXT - 30:CONTEXT], un[:, CONTEXT - 30:CONTEXT])
    assert model.config.context_lsq  # the shipped model reads the window fit: both paths are covered
    for got, want in ((ident.d_mean, mean), (ident.d_logvar, logvar), (ident.A_d, disc.A_d), (ident.B_d, disc.B_d),
                      (ident.o_d, disc.o_d), (same_slice.A_d, disc.A_d)):
        assert torch.equal(got, want)


def test_training_on_the_full_window_is_the_default_loss_and_a_short_one_reads_only_its_steps(model, windows):
    _, _, xn, un = windows
    m = model.train()
    params = torch.tensor(Pendulum.nominal, dtype=torch.float32).repeat(len(xn), 1)
    kw = dict(teacher_forcing=0.3, noise_std=0.01, params=params)
    default = m.training_loss(xn, un, generator=torch.Generator().manual_seed(3), **kw)
    full = m.training_loss(xn, un, generator=torch.Generator().manual_seed(3), context_steps=CONTEXT, **kw)
    for key in default:
        assert torch.equal(default[key], full[key]), key
    # with K = 5 the posterior (hence the KL) is that of the last 5 context steps alone
    short = m.training_loss(xn, un, generator=torch.Generator().manual_seed(3), context_steps=5,
                            teacher_forcing=0.0, noise_std=0.0, params=params)
    with torch.no_grad():
        kl5 = standard_normal_kl(*m.posterior(xn[:, 25:30], un[:, 25:30]))
    m.eval()
    torch.testing.assert_close(short["kl"].detach(), kl5, rtol=1e-5, atol=1e-6)
    assert not torch.isclose(short["kl"], default["kl"], rtol=1e-3)
    for bad in (0, 31):
        with pytest.raises(ValueError, match=f"K = {bad}"):
            m.training_loss(xn, un, generator=torch.Generator().manual_seed(3), context_steps=bad, **kw)


def test_one_step_has_the_fits_no_information_features_and_two_steps_no_spread():
    rng = np.random.default_rng(1)
    x = torch.as_tensor(rng.uniform(0, 1, (5, 2, 3)))
    u = torch.as_tensor(rng.uniform(0, 1, (5, 2, 1)))
    one = window_fit(x[:, :1], u[:, :1], 0.05)
    assert torch.equal(one, no_information(5, 3, 1, like=x))
    assert torch.all(one[:, :12] == 0) and torch.all(one[:, 12:15] == 0)
    assert torch.allclose(one[:, 15:], torch.full((5, 4), np.log(RIDGE), dtype=torch.float64))
    two = window_fit(x, u, 0.05)
    assert torch.all(two[:, :12] == 0)  # one transition has no spread: no rates
    assert torch.allclose(two[:, 12:15], (x[:, 1] - x[:, 0]) / 0.05)  # but its mean rate
    for n in (1, 2, 5):
        np.testing.assert_allclose(window_fit_np(x[:, :n].numpy(), u[:, :n].numpy(), 0.05),
                                   window_fit(x[:, :n], u[:, :n], 0.05).numpy(), rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="at least 1 step"):
        window_fit(x[:, :0], u[:, :0], 0.05)


@pytest.mark.parametrize("k", [1, 2, 5])
def test_torch_and_numpy_paths_agree_on_short_windows(shipped_model_dir, windows, k):
    """The shipped model at K = 1, 2, 5 through ``Predictor``: its numpy copy (batch <= 8) against the
    torch model, to float32 rounding of each output's scale."""
    x, u, _, _ = windows
    fast, ref = Predictor.load(shipped_model_dir), Predictor.load(shipped_model_dir, numpy_identify=False)
    assert fast._identify_np is not None
    xs, us = x[:6, CONTEXT - k:CONTEXT], u[:6, CONTEXT - k:CONTEXT]
    a, b = fast.identify(xs, us), ref.identify(xs, us)
    for name in ("d_mean", "d_std", "A_d", "B_d", "o_d"):
        want, got = getattr(b, name), getattr(a, name)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=2e-6 * float(np.abs(want).max()), err_msg=name)
    fut = u[:6, CONTEXT:CONTEXT + 30]
    np.testing.assert_allclose(fast.predict(xs, us, x[:6, CONTEXT], fut), ref.predict(xs, us, x[:6, CONTEXT], fut),
                               rtol=1e-4, atol=1e-4)


def test_the_posterior_is_finite_for_every_length_and_wider_for_one_step(shipped_model_dir, windows):
    x, u, _, _ = windows
    pred = Predictor.load(shipped_model_dir)
    widths = {}
    for k in range(1, CONTEXT + 1):
        for batch in (3, 12):  # the numpy copy and the torch model
            ident = pred.identify(x[:batch, CONTEXT - k:CONTEXT], u[:batch, CONTEXT - k:CONTEXT])
            for name in ("d_mean", "d_std", "A_d", "B_d", "o_d"):
                assert np.all(np.isfinite(getattr(ident, name))), (k, batch, name)
            widths[k] = float(ident.d_std.mean())
    assert widths[1] > 2 * widths[CONTEXT], widths


def test_the_numpy_paths_cache_tells_window_lengths_apart(shipped_model_dir, windows):
    x, u, _, _ = windows
    pred, ref = Predictor.load(shipped_model_dir), Predictor.load(shipped_model_dir, numpy_identify=False)
    five = pred.identify(x[:2, 25:30], u[:2, 25:30]).A_d
    thirty = pred.identify(x[:2, :30], u[:2, :30]).A_d
    np.testing.assert_array_equal(pred.identify(x[:2, 25:30], u[:2, 25:30]).A_d, five)
    np.testing.assert_allclose(thirty, ref.identify(x[:2, :30], u[:2, :30]).A_d, atol=1e-5)
    np.testing.assert_allclose(five, ref.identify(x[:2, 25:30], u[:2, 25:30]).A_d, atol=1e-5)
    assert not np.allclose(five, thirty, atol=1e-3)


@pytest.mark.parametrize("k", [0, 31])
def test_a_context_out_of_range_is_refused_naming_k(shipped_model_dir, model, windows, k):
    x, u, xn, un = windows
    xs, us = np.zeros((2, k, 3)), np.zeros((2, k, 1))
    xs[..., 0] = 1.0  # a valid observation (cos θ = 1)
    for batch, numpy_identify in ((2, True), (2, False)):
        pred = Predictor.load(shipped_model_dir, numpy_identify=numpy_identify)
        with pytest.raises(ValueError, match=f"K = {k} is out of range"):
            pred.identify(xs[:batch], us[:batch])
    with pytest.raises(ValueError, match=f"K = {k} is out of range"):
        model.identify(torch.zeros(2, k, 3), torch.zeros(2, k, 1))


def test_the_physics_fit_needs_two_transitions_and_recovers_the_instance_from_a_short_window(windows):
    x, u, _, _ = windows
    nominal = np.tile(Pendulum.nominal, (len(x), 1))
    for k in (1, 2):
        np.testing.assert_array_equal(fit_window(x, u, context=k), nominal)
    fitted = fit_window(x, u, context=5)  # 4 transitions of noise-free equations: (2a/3, 3/b, 1) exact
    assert not np.allclose(fitted, nominal)
    np.testing.assert_allclose(fitted, fit_window(x, u, context=CONTEXT), rtol=1e-5)
    with pytest.raises(ValueError, match="within 1..30"):
        fit_window(x, u, context=0)


def test_random_context_draws_cover_one_to_thirty_and_repeat_with_the_seed():
    draws = [context_steps(part_generator(7, step, 0, torch.device("cpu"))) for step in range(600)]
    again = [context_steps(part_generator(7, step, 0, torch.device("cpu"))) for step in range(600)]
    assert draws == again and set(draws) == set(range(1, CONTEXT + 1))


def _cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.cli
def test_random_context_fine_tune_runs_and_is_recorded(shipped_model_dir, tmp_path):
    data = tmp_path / "pend.npz"
    r = _cli("generate", "mujoco-pendulum", "--episodes", "6", "--steps", "100", "--seed", "21", "--out", str(data))
    assert r.returncode == 0, r.stderr
    out = tmp_path / "run"
    r = _cli("train", "--system", "mujoco-pendulum", "--data", str(data), "--out", str(out), "--init-from",
             str(shipped_model_dir), "--context-lsq", "--param-weight", "0.02", "--random-context", "--epochs", "1",
             "--steps-per-epoch", "3", "--batch-size", "8", "--no-progress")
    assert r.returncode == 0, r.stderr
    card = json.loads((out / "best" / "card.json").read_text())
    assert card["train_config"]["random_context"] is True
    assert "--random-context" in card["commands"]["train"]
    assert card["training"]["steps"] == 3 and np.isfinite(card["metrics"]["val_rmse"])
    # another kind cannot: one line, nothing written
    r = _cli("train", "--system", "mujoco-pendulum", "--model", "cnode", "--data", str(data), "--out",
             str(tmp_path / "no"), "--random-context")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--random-context" in r.stderr
    assert not (tmp_path / "no").exists()


@pytest.mark.cli
def test_identify_by_context_rows_and_the_full_window_equals_the_default(shipped_model_dir):
    result = run_identify_benchmark(shipped_model_dir, episodes=3, seed=99, latency=False, contexts=[1, 5, 30])
    default = run_identify_benchmark(shipped_model_dir, episodes=3, seed=99, latency=False)
    assert "by_context" not in default and "measure_by_context" not in default
    assert set(result["by_context"]) == {"1", "5", "30"}
    full = result["by_context"]["30"]
    for name, entry in default["models"].items():
        assert full[name]["rmse"] == entry["rmse"], name
        assert full[name]["rmse_one_step"] == (entry["one_step"] and entry["one_step"]["rmse"]), name
    assert full["nominal equations"]["rmse"] == default["physics"]["nominal equations"]["rmse"]
    ours = result["by_context"]
    assert ours["1"]["mujoco-pendulum-vcnodeti"]["posterior_std"] > ours["30"]["mujoco-pendulum-vcnodeti"]["posterior_std"]
    assert ours["1"]["mujoco-pendulum-oracle"]["posterior_std"] is None
    assert ours["1"]["least-squares fit"]["rmse"] == ours["1"]["nominal equations"]["rmse"]  # K = 1: nominal
    table = format_context_table(result).splitlines()
    names = list(default["models"]) + ["nominal equations", "least-squares fit"]
    for name in names:
        rows = [line for line in table if line.startswith(name + " ")]
        assert [line.split()[-4] for line in rows] == ["1", "5", "30"], (name, rows)


@pytest.mark.cli
@pytest.mark.parametrize("bad", ["0", "31", "x", "5,,"])
def test_identify_bad_context_is_one_error_line_and_writes_nothing(shipped_model_dir, tmp_path, bad):
    rrd = tmp_path / "out.rrd"
    r = _cli("evaluate", "identify", "--model", str(shipped_model_dir), "--episodes", "2", "--context", bad,
             "--rrd", str(rrd), timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stdout == "" and r.stderr.count("\n") == 1 and r.stderr.startswith("error: --context")
    assert not rrd.exists()
