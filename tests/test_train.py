"""Training: real optimisation on small spiral sets, exact resume, and the ``train`` CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from vcnode.data.generate import GenerateConfig, generate_dataset, save_dataset
from vcnode.models.checkpoint import load_checkpoint
from vcnode.train.config import default_config
from vcnode.train.data import load_training_data
from vcnode.train.loop import learning_rate, progress, teacher_forcing, train

REPO = Path(__file__).resolve().parents[1]
#: a small architecture so a few hundred real steps take seconds
SMALL = dict(latent_dim=2, embed_dim=4, hidden=32, hidden_layers=2, lstm_hidden=16, lstm_layers=1)


@pytest.fixture(scope="module")
def spiral_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "spiral.npz"
    save_dataset(generate_dataset(GenerateConfig(system="spiral", episodes=80, steps=100, seed=3)), path)
    return path


def small_config(**kw):
    base = dict(epochs=4, steps_per_epoch=40, batch_size=32, val_windows=128, threads=1, seed=0,
                model_overrides=SMALL)
    base.update(kw)
    return default_config("spiral", "vcnodeti", **base)


def test_data_is_split_by_instance_and_normalised_on_training_instances(spiral_file):
    data = load_training_data(spiral_file, val_fraction=0.25, seed=1)
    assert len(set(data.train_idx) & set(data.val_idx)) == 0
    assert len(data.train_idx) + len(data.val_idx) == 80 and len(data.val_idx) == 20
    # the statistics come from the training episodes: those span exactly [0, 1]
    flat = data.x_train.reshape(-1, 2)
    assert torch.allclose(flat.min(0).values, torch.zeros(2), atol=1e-6)
    assert torch.allclose(flat.max(0).values, torch.ones(2), atol=1e-6)
    assert data.u_train.shape[-1] == 0


def test_schedules_decay_with_progress():
    cfg = default_config("pendulum", epochs=10, steps_per_epoch=100, warmup_steps=0)
    assert teacher_forcing(0.0, cfg) == pytest.approx(0.5)
    assert teacher_forcing(cfg.tf_decay / 2, cfg) == pytest.approx(0.25)
    assert teacher_forcing(1.0, cfg) == 0.0
    assert learning_rate(0, 0.0, cfg) == pytest.approx(cfg.lr)
    assert learning_rate(1000, 1.0, cfg) == pytest.approx(cfg.lr_final)
    timed = default_config("pendulum", epochs=10, steps_per_epoch=100, minutes=1.0)
    assert progress(10, 30.0, timed) == pytest.approx(0.5)  # the time budget dominates


def test_short_training_lowers_validation_loss(spiral_file, tmp_path):
    result = train(small_config(), [spiral_file], tmp_path / "run", show_progress=False, log=lambda m: None)
    hist = result.state.history
    assert [h["epoch"] for h in hist] == [1, 2, 3, 4] and result.state.step == 160
    assert hist[-1]["val_loss"] < 0.7 * hist[0]["val_loss"], hist
    assert hist[-1]["val_rmse"] < hist[0]["val_rmse"], hist
    best = load_checkpoint(result.best_dir)
    assert best.card["metrics"]["best_val_rmse"] == pytest.approx(min(h["val_rmse"] for h in hist), rel=1e-4)
    assert best.card["commands"]["data"][0].startswith("vcnode-app generate spiral --episodes 80 --steps 100 --seed 3")
    for name in ("weights.safetensors", "config.json", "card.json", "optimizer.safetensors", "optimizer.json",
                 "train_state.json"):
        assert (result.last_dir / name).is_file(), name


def test_keep_every_keeps_a_loadable_snapshot_every_k_epochs(spiral_file, tmp_path):
    result = train(small_config(keep_every=2), [spiral_file], tmp_path / "k", show_progress=False, log=lambda m: None)
    kept = sorted(p.name for p in (tmp_path / "k").glob("epoch-*"))
    assert kept == ["epoch-002", "epoch-004"]
    snap = load_checkpoint(tmp_path / "k" / "epoch-002")
    assert snap.card["training"]["epochs"] == 2 and not (tmp_path / "k" / "epoch-002" / "optimizer.safetensors").exists()
    last = load_checkpoint(result.last_dir).model.state_dict()
    four = load_checkpoint(tmp_path / "k" / "epoch-004").model.state_dict()
    assert all(torch.equal(last[k], four[k]) for k in last)
    with pytest.raises(ValueError, match="keep_every"):
        small_config(keep_every=-1).validate()


def test_resume_continues_exactly_from_the_saved_step(spiral_file, tmp_path):
    # constant schedules, so a run split in two must equal the uninterrupted run bit for bit
    flat = dict(steps_per_epoch=6, lr_final=1e-3, warmup_steps=0, tf_start=0.3, tf_end=0.3, kl_warmup=0.0)
    straight = train(small_config(epochs=3, **flat), [spiral_file], tmp_path / "a", show_progress=False,
                     log=lambda m: None)
    first = train(small_config(epochs=2, **flat), [spiral_file], tmp_path / "b", show_progress=False,
                  log=lambda m: None)
    assert first.state.step == 12
    saved = json.loads((first.last_dir / "train_state.json").read_text())
    assert saved["state"]["step"] == 12
    resumed = train(small_config(epochs=3, **flat), None, tmp_path / "b", resume=True, show_progress=False,
                    log=lambda m: None)
    assert resumed.state.step == 18 and [h["step"] for h in resumed.state.history] == [6, 12, 18]
    a = load_checkpoint(straight.last_dir).model.state_dict()
    b = load_checkpoint(resumed.last_dir).model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_time_budget_stops_cleanly_and_saves(spiral_file, tmp_path):
    result = train(small_config(epochs=1000, minutes=0.05), [spiral_file], tmp_path / "t", show_progress=False,
                   log=lambda m: None)
    assert result.stopped_by == "minutes"
    assert 2.5 < result.state.elapsed_s < 30
    card = load_checkpoint(result.last_dir).card
    assert card["training"]["stopped_by"] == "minutes" and card["metrics"]["val_rmse"] > 0


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=300)


def test_train_cli_runs_and_writes_checkpoints(spiral_file, tmp_path):
    out = tmp_path / "cli"
    r = run_cli("train", "--system", "spiral", "--data", str(spiral_file), "--out", str(out), "--epochs", "1",
                "--steps-per-epoch", "3", "--batch-size", "8", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "best val rmse" in r.stdout
    card = json.loads((out / "best" / "card.json").read_text())
    assert card["commands"]["train"].startswith("vcnode-app train --system spiral")
    assert card["training"]["steps"] == 3


@pytest.mark.parametrize("args, needle", [
    (["--system", "nowhere", "--data", "x.npz", "--out", "o"], "unknown system"),
    (["--system", "spiral", "--model", "transformer", "--data", "x.npz", "--out", "o"], "unknown model kind"),
    (["--system", "spiral", "--data", "/nonexistent/x.npz", "--out", "o"], "does not exist"),
    (["--system", "spiral", "--out", "o"], "--data"),
    (["--system", "spiral", "--data", "x.npz", "--out", "o", "--epochs", "0"], "epochs must be"),
    (["--system", "spiral", "--out", "/nonexistent/run", "--resume"], "nothing to resume"),
])
def test_train_cli_bad_arguments_fail_with_one_line(args, needle, tmp_path):
    r = run_cli("train", *args)
    assert r.returncode == 2
    lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], r.stderr


def test_train_cli_wrong_system_for_the_data(spiral_file, tmp_path):
    r = run_cli("train", "--system", "pendulum", "--data", str(spiral_file), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and r.stderr.startswith("error:") and "spiral" in r.stderr
    assert not (tmp_path / "o").exists()
