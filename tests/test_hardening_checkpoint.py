"""Crafted checkpoints are refused with one readable message, before any model is built:
``config.json`` is validated completely (finite, positive, whole sizes, the system matching the
weights' shapes) and covered by its digest together with the weights; JSON nests boundedly;
``serve`` refuses what it cannot drive in one ``error:`` line. The shipped checkpoints load.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from app.settings import DEFAULT_MODEL, REPO_ROOT
from serve_process import SERVE_ENV, VCNODE_APP
from vcnode.models.checkpoint import (CheckpointError, config_digest, load_checkpoint, migrate_checkpoint)

SHIPPED = sorted(p.parent for p in (REPO_ROOT / "assets" / "models").glob("**/config.json"))


@pytest.fixture
def copy(tmp_path: Path) -> Path:
    target = tmp_path / "model"
    shutil.copytree(DEFAULT_MODEL, target)
    return target


def _edit(directory: Path, change, rehash: bool = True) -> None:
    """Apply ``change(config)`` to ``config.json`` and (``rehash``) recompute its digest."""
    config = json.loads((directory / "config.json").read_text())
    change(config)
    if rehash:
        config["config_sha256"] = config_digest(config)
    (directory / "config.json").write_text(json.dumps(config))


def _refusal(directory: Path) -> str:
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(directory)
    message = str(info.value)
    assert "\n" not in message and len(message) < 600, message
    return message


@pytest.mark.parametrize("directory", SHIPPED, ids=[str(p.relative_to(REPO_ROOT / "assets" / "models")) for p in SHIPPED])
def test_the_shipped_checkpoints_load_and_carry_both_digests(directory: Path) -> None:
    loaded = load_checkpoint(directory)
    assert loaded.config["config_sha256"] == config_digest(loaded.config)
    assert len(loaded.config["weights_sha256"]) == 64
    assert migrate_checkpoint(directory) is False  # nothing to migrate


def test_an_edited_config_no_longer_matches_its_digest(copy: Path) -> None:
    _edit(copy, lambda c: c.update(dt=0.06), rehash=False)
    assert "changed after it was written" in _refusal(copy)


def test_a_checkpoint_without_the_config_digest_still_loads_and_can_be_migrated(copy: Path) -> None:
    _edit(copy, lambda c: c.pop("config_sha256"), rehash=False)
    load_checkpoint(copy)  # written before the digest existed
    assert migrate_checkpoint(copy) is True
    assert json.loads((copy / "config.json").read_text())["config_sha256"] == config_digest(load_checkpoint(copy).config)


@pytest.mark.parametrize(("change", "words"), [
    (lambda c: c.update(dt=float("nan")), "finite number"),
    (lambda c: c.update(dt=-0.05), "dt must be a positive number"),
    (lambda c: c.update(dt=0.0), "dt must be a positive number"),
    (lambda c: c.update(dt="0.05"), "dt must be a positive number"),
    (lambda c: c["model_config"].update(dt=float("inf")), "finite number"),
    (lambda c: c["model_config"].update(latent_dim=0), "latent_dim must be at least 1"),
    (lambda c: c["model_config"].update(latent_dim=-3), "whole number"),
    (lambda c: c["model_config"].update(latent_dim=16.5), "whole number"),
    (lambda c: c["model_config"].update(hidden=10**9), "whole number in 0–4096"),
    (lambda c: c["model_config"].update(rank_one="no"), "true or false"),
    (lambda c: c["model_config"].update(beta=True), "finite number"),
    (lambda c: c["normalizer"]["x"].update(max=[1.0, 1.0, float("nan")]), "finite number"),
    (lambda c: c.update(system="cartpole"), "system 'cartpole' has 5 observations"),
    (lambda c: c.update(system="spiral"), "system 'spiral' has 2 observations"),
    (lambda c: c.update(system="moon"), "unknown system 'moon'"),
    (lambda c: c.update(model_kind="transformer"), "unknown model kind 'transformer'"),
    (lambda c: c.update(weights_sha256=None), "weights_sha256 is missing"),
])
def test_crafted_configs_are_refused_in_one_line(copy: Path, change, words: str) -> None:
    config = json.loads((copy / "config.json").read_text())
    change(config)
    text = json.dumps(config)  # writes NaN/Infinity as such: tokens JSON does not have
    if "NaN" in text or "Infinity" in text:
        config.pop("config_sha256")  # no digest covers them (canonical JSON refuses them): the value is refused
    else:
        config["config_sha256"] = config_digest(config)  # a crafter who knows the scheme re-hashes
    (copy / "config.json").write_text(json.dumps(config))
    assert words in _refusal(copy)


def test_deep_or_huge_json_is_refused_without_a_traceback(copy: Path) -> None:
    (copy / "card.json").write_text("[" * 100_000 + "]" * 100_000)
    assert "nested deeper than 32 levels" in _refusal(copy)
    nested: object = 1
    for _ in range(40):  # deep, though Python's parser would still read it
        nested = [nested]
    (copy / "card.json").write_text(json.dumps({"a": nested}))
    assert "nested deeper than 32 levels" in _refusal(copy)
    (copy / "card.json").write_text('{"pad": "' + "x" * (17 * 2**20) + '"}')
    assert "more than the" in _refusal(copy)


def test_serve_refuses_a_model_it_cannot_drive_in_one_line(tmp_path: Path) -> None:
    spiral = REPO_ROOT / "assets" / "models" / "spiral-vcnodeti"
    broken = tmp_path / "broken"
    shutil.copytree(DEFAULT_MODEL, broken)
    config = json.loads((broken / "config.json").read_text())
    config.pop("config_sha256")
    (broken / "config.json").write_text(json.dumps(config).replace('"dt": 0.05', '"dt": NaN'))
    before = (broken / "config.json").read_bytes()
    for model, words in ((spiral, "drives a pendulum model"), (broken, "finite number")):
        done = subprocess.run([VCNODE_APP, "serve", "--model", str(model), "--port", "0", "--viser-port", "0",
                               "--no-recordings"], capture_output=True, text=True, env=SERVE_ENV, timeout=120)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert lines[0].startswith("error: --model: cannot load the model") and words in lines[0], lines[0]
    assert (broken / "config.json").read_bytes() == before  # nothing was rewritten
