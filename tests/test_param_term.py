"""VCNODETI's privileged-parameter term (``param_weight``): training only, so that the embedding d
carries the window's physical parameters; identification and prediction still use the window alone."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from vcnode.data.generate import GenerateConfig, generate_dataset, save_dataset
from vcnode.models.checkpoint import load_checkpoint
from vcnode.models.config import VCNODETIConfig
from vcnode.models.vcnodeti import VCNODETI
from vcnode.systems import get_system
from vcnode.train.config import default_config
from vcnode.train.data import load_training_data
from vcnode.train.loop import TrainError, train, trains_on_params, with_fine_tune_options

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
SMALL = dict(latent_dim=4, embed_dim=4, hidden=32, hidden_layers=2, lstm_hidden=16, lstm_layers=1)
PARAMS = dict(param_dim=3, param_center=[10.0, 1.0, 1.0], param_scale=[3.0, 0.3, 0.3])


def model(weight: float, seed: int = 0) -> VCNODETI:
    torch.manual_seed(seed)
    extra = dict(param_weight=weight, **PARAMS) if weight > 0 else {}
    return VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1, **SMALL, **extra))


def windows(batch: int = 6):
    g = torch.Generator().manual_seed(1)
    p = torch.tensor([10.0, 1.0, 1.0]) * (1 + 0.3 * torch.randn(batch, 3, generator=g))
    return torch.rand(batch, 61, 3, generator=g), torch.rand(batch, 61, 1, generator=g), p


@pytest.fixture(scope="module")
def pendulum_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "pendulum.npz"
    save_dataset(generate_dataset(GenerateConfig(system="pendulum", episodes=120, steps=90, seed=5)), path)
    return path


def test_the_term_adds_exactly_its_weighted_error_and_needs_the_parameters():
    x, u, p = windows()
    with_term, without = model(0.5), model(0.0)
    without.load_state_dict({k: v for k, v in with_term.state_dict().items() if not k.startswith("param_head")})
    a = with_term.training_loss(x, u, params=p, generator=torch.Generator().manual_seed(3))
    b = without.training_loss(x, u, generator=torch.Generator().manual_seed(3))
    assert "param" not in b and a["param"].item() > 0
    assert torch.allclose(a["loss"], b["loss"] + 0.5 * a["param"])
    assert torch.allclose(a["recon"], b["recon"])  # the same draws: the term takes none of its own
    with pytest.raises(ValueError, match="needs params"):
        with_term.training_loss(x, u)
    with pytest.raises(ValueError, match=r"params must be \(6, 3\)"):
        with_term.training_loss(x, u, params=p[:, :2])
    assert trains_on_params(with_term) and not trains_on_params(without)


def test_the_terms_gradient_reaches_the_dynamics_encoder_not_the_rollout():
    x, u, p = windows()
    m = model(1.0)
    out = m.training_loss(x, u, params=p, generator=torch.Generator().manual_seed(0))
    out["param"].backward()
    assert m.dynamics_encoder.lstm.weight_ih_l0.grad.abs().sum() > 0
    assert m.param_head.weight.grad.abs().sum() > 0
    assert m.decoder[0].weight.grad is None or m.decoder[0].weight.grad.abs().sum() == 0


def test_a_bad_configuration_is_refused_clearly():
    with pytest.raises(ValueError, match="param_center"):
        VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1, param_weight=0.1))
    with pytest.raises(ValueError, match=">= 0"):
        VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1, param_weight=-1.0))
    with pytest.raises(ValueError, match="non-zero"):
        VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1, param_weight=0.1, param_dim=3,
                                param_center=[10.0, 1.0, 1.0], param_scale=[3.0, 0.0, 0.3]))


def _pendulum_windows(n: int, seed: int):
    """``n`` 30-step windows of random torques on Gymnasium pendulums with l = 1 m and random g, m
    (so both parameters act on the dynamics, through 3g/2l and 3/(m l²)), min-max-normalised
    like training data, and their raw parameters."""
    system = get_system("pendulum")
    rng = np.random.default_rng(seed)
    params = np.stack([rng.uniform(5, 15, n), rng.uniform(0.5, 1.5, n), np.ones(n)], axis=1)
    state, xs, us = system.initial_state(rng, n, "gym"), [], []
    for _ in range(30):
        u = rng.uniform(-2, 2, size=(n, 1))
        xs.append(system.observe(state))
        us.append(u)
        state = system.step(state, u, params)
    lo, hi = np.array([-1.0, -1.0, -8.0]), np.array([1.0, 1.0, 8.0])
    x = (np.stack(xs, 1) - lo) / (hi - lo)
    u = (np.stack(us, 1) + 2.0) / 4.0
    return (torch.tensor(x, dtype=torch.float32), torch.tensor(u, dtype=torch.float32),
            torch.tensor(params, dtype=torch.float32))


def _fitted_param_error(context_lsq: bool, steps: int = 300) -> float:
    """Held-out MSE of ``param_head(posterior mean)`` after ``steps`` Adam steps on the term alone."""
    x, u, p = _pendulum_windows(600, seed=0)
    m = model(1.0)
    if context_lsq:
        torch.manual_seed(0)
        m = VCNODETI(dataclasses.replace(m.config, context_lsq=True))
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    for _ in range(steps):
        i = torch.randint(0, 500, (64,), generator=g)
        loss = m.param_error(m.posterior(x[i], u[i])[0], p[i])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return m.param_error(m.posterior(x[500:], u[500:])[0], p[500:]).item()


def test_the_window_fit_gives_the_posterior_what_the_window_says_about_the_parameters():
    # g and m normalised by 3 and 0.3 spread with variance 1.0 and 0.9; l is fixed at its centre,
    # so the floor is the third's 0 and both others are identifiable from 30 noise-free steps
    lstm_only, fitted = _fitted_param_error(False), _fitted_param_error(True)
    # measured: 0.048 against 0.51 (300 steps, lr 3e-3)
    assert fitted < 0.1 and fitted < 0.25 * lstm_only, (fitted, lstm_only)


def test_a_fine_tune_adds_both_parts_and_keeps_every_weight_and_prediction(pendulum_file, tmp_path):
    base_cfg = default_config("pendulum", "vcnodeti", epochs=1, steps_per_epoch=5, batch_size=16, val_windows=32,
                              model_overrides=SMALL)
    base = train(base_cfg, [pendulum_file], tmp_path / "base", show_progress=False, log=lambda m: None).best_dir
    cfg = default_config("pendulum", "vcnodeti", epochs=1, steps_per_epoch=3, batch_size=16, val_windows=32,
                         lr=1e-12, lr_final=0.0, warmup_steps=0, init_from=str(base),
                         model_overrides=dict(param_weight=0.05, context_lsq=True))
    tuned_dir = train(cfg, [pendulum_file], tmp_path / "ft", show_progress=False, log=lambda m: None).last_dir
    before, after = load_checkpoint(base).model, load_checkpoint(tuned_dir).model
    assert after.config.param_weight == 0.05 and after.config.param_center == [10.0, 1.0, 1.0]
    added = set(after.state_dict()) - set(before.state_dict())
    assert {k.split(".")[0] for k in added} == {"param_head", "fit_net"}
    assert after.config.context_lsq
    assert all(torch.allclose(before.state_dict()[k], v, atol=1e-6)
               for k, v in after.state_dict().items() if k in before.state_dict())
    x, u, _ = windows()
    with torch.no_grad():
        assert torch.allclose(before.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60]),
                              after.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60]), atol=1e-5)


@pytest.mark.parametrize("extra, needle", [
    (["--model", "cnode", "--param-weight", "0.1"], "no privileged-parameter term"),
    (["--param-weight", "-1"], "must be >= 0"),
])
def test_cli_refuses_a_bad_param_weight_in_one_line(extra, needle, pendulum_file, tmp_path):
    r = subprocess.run([sys.executable, "-m", "app.cli", "train", "--system", "pendulum", "--data", str(pendulum_file),
                        "--out", str(tmp_path / "x"), *extra], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_a_fine_tune_cannot_switch_the_window_fit_off(pendulum_file):
    data = load_training_data(pendulum_file, val_fraction=0.25, seed=0)
    m = VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1, context_lsq=True, **SMALL))
    with pytest.raises(TrainError, match="cannot be switched off"):
        with_fine_tune_options(m, dict(context_lsq=False), data)
    assert with_fine_tune_options(m, dict(context_lsq=True, latent_dim=99), data) is m  # nothing to change
