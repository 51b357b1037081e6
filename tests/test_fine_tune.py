"""Fine-tuning (``--init-from``): starts from the checkpoint's weights, keeps its
normalisation, records where it came from, and refuses a checkpoint of another kind or system."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from vcnode.data.generate import GenerateConfig, generate_dataset, save_dataset
from vcnode.models.checkpoint import load_checkpoint
from vcnode.train.config import default_config
from vcnode.train.loop import TrainError, train

SMALL = dict(latent_dim=2, embed_dim=4, hidden=32, hidden_layers=2, lstm_hidden=16, lstm_layers=1)


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> tuple[Path, Path]:
    """A small spiral model (2 epochs) and a second spiral file with another seed."""
    root = tmp_path_factory.mktemp("ft")
    first, second = root / "a.npz", root / "b.npz"
    save_dataset(generate_dataset(GenerateConfig(system="spiral", episodes=60, steps=80, seed=3)), first)
    save_dataset(generate_dataset(GenerateConfig(system="spiral", episodes=60, steps=80, seed=4, start="box")), second)
    cfg = default_config("spiral", "vcnodeti", epochs=2, steps_per_epoch=30, batch_size=32, val_windows=64,
                         model_overrides=SMALL)
    result = train(cfg, [first], root / "base", show_progress=False, log=lambda m: None)
    return result.best_dir, second


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in load_checkpoint(path).model.state_dict().items()}


def test_fine_tune_starts_from_the_checkpoint_and_keeps_its_normalisation(base_run, tmp_path):
    base, other = base_run
    cfg = default_config("spiral", "vcnodeti", epochs=1, steps_per_epoch=5, batch_size=16, val_windows=32,
                         lr=1e-12, lr_final=0.0, warmup_steps=0, init_from=str(base))
    result = train(cfg, [other], tmp_path / "ft", show_progress=False, log=lambda m: None)
    tuned, start = _weights(result.last_dir), _weights(base)
    assert tuned.keys() == start.keys()
    # with a vanishing learning rate the weights stay the base checkpoint's (a fresh model would not)
    assert all(torch.allclose(tuned[k], start[k], atol=1e-6) for k in start)
    # the normalisation is the base's, not the new file's (which spans another range)
    assert load_checkpoint(result.last_dir).normalizer == load_checkpoint(base).normalizer
    card = json.loads((result.last_dir / "card.json").read_text())
    assert card["init_from"]["weights_sha256"] == hashlib.sha256((base / "weights.safetensors").read_bytes()).hexdigest()
    assert card["init_from"]["steps"] == 60


def test_fine_tune_trains(base_run, tmp_path):
    base, other = base_run
    cfg = default_config("spiral", "vcnodeti", epochs=1, steps_per_epoch=40, batch_size=32, val_windows=64,
                         init_from=str(base))
    result = train(cfg, [other], tmp_path / "ft", show_progress=False, log=lambda m: None)
    tuned, start = _weights(result.last_dir), _weights(base)
    assert any(not torch.allclose(tuned[k], start[k]) for k in start)
    assert np.isfinite(result.state.best_val_rmse)


def test_fine_tune_refuses_another_kind_or_system(base_run, tmp_path):
    base, other = base_run
    with pytest.raises(TrainError, match="holds a VCNODETI"):
        train(default_config("spiral", "cnode", epochs=1, steps_per_epoch=2, init_from=str(base)), [other],
              tmp_path / "a", show_progress=False, log=lambda m: None)
    pend = tmp_path / "p.npz"
    save_dataset(generate_dataset(GenerateConfig(system="pendulum", episodes=10, steps=70, seed=0)), pend)
    with pytest.raises(TrainError, match="trained on 'spiral'"):
        train(default_config("pendulum", "vcnodeti", epochs=1, steps_per_epoch=2, init_from=str(base)), [pend],
              tmp_path / "b", show_progress=False, log=lambda m: None)


def test_cli_init_from_conflicts_fail_with_one_line(base_run, tmp_path):
    base, other = base_run
    for extra, needle in ((["--resume"], "only one of them"), (["--latent-dim", "3"], "drop --latent-dim")):
        r = subprocess.run([sys.executable, "-m", "app.cli", "train", "--system", "spiral", "--data", str(other),
                            "--out", str(tmp_path / "x"), "--init-from", str(base), *extra],
                           capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr
