"""Sharded datasets: the same episodes as one ``.npz``, a manifest whose checksums catch a damaged
shard (one ``error:`` line naming it, nothing written), and streamed windows equal to the
in-memory ones for the same seed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from vcnode.data.generate import DatasetError, GenerateConfig, generate_dataset, load_dataset, save_dataset
from vcnode.data.shards import MANIFEST, read_manifest, sha256_file, verify_shards, write_shards
from vcnode.data.stream import ShardedEpisodes
from vcnode.models.checkpoint import load_checkpoint
from vcnode.train.config import default_config
from vcnode.train.data import InMemoryEpisodes, StreamedEpisodes, fixed_windows, load_training_data, sample_from
from vcnode.train.loop import train

ROOT = Path(__file__).resolve().parents[1]
#: chunks of 10 episodes, shards of 15: shard edges cut through chunks
CONFIG = GenerateConfig(system="pendulum", episodes=53, steps=75, seed=4, chunk_episodes=10, actions="mixed")


@pytest.fixture(scope="module")
def both(tmp_path_factory) -> tuple[Path, Path]:
    """The same config as one ``.npz`` and as shards."""
    root = tmp_path_factory.mktemp("shards")
    save_dataset(generate_dataset(CONFIG), root / "one.npz")
    write_shards(CONFIG, root / "sharded", shard_episodes=15)
    return root / "one.npz", root / "sharded"


def corrupt(path: Path, offset: int = 4000) -> None:
    with open(path, "r+b") as fh:
        fh.seek(offset)
        byte = fh.read(1)
        fh.seek(offset)
        fh.write(bytes([byte[0] ^ 0xFF]))


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def test_shards_hold_the_episodes_of_the_single_file_and_a_full_manifest(both):
    one, sharded = both
    ds = load_dataset(one)
    m = read_manifest(sharded)
    assert [s.episodes for s in m.shards] == [15, 15, 15, 8] and m.episodes == 53 and m.steps == 75
    assert [s.first_episode for s in m.shards] == [0, 15, 30, 45]
    assert [s.chunks for s in m.shards] == [(0, 2), (1, 3), (3, 5), (4, 6)]
    assert m.seed == 4 and m.config == ds.config and m.param_names == ds.param_names and m.dt == ds.dt
    for s in m.shards:
        assert sha256_file(sharded / s.file) == s.sha256 and (sharded / s.file).stat().st_size == s.bytes
    raw = json.loads((sharded / MANIFEST).read_text())
    assert raw["format"] == "vcnode-shards" and "SeedSequence" in raw["chunk_seeds"]
    parts = [load_dataset(sharded / s.file) for s in m.shards]  # each shard is an ordinary dataset file
    for key in ("x", "u", "state", "params"):
        assert np.array_equal(np.concatenate([getattr(p, key) for p in parts]), getattr(ds, key)), key
    assert parts[2].config["shard"] == dict(index=2, of=4, first_episode=30, episodes=15)
    again = sharded.parent / "again"
    write_shards(CONFIG, again, shard_episodes=15)  # same config, same bytes
    assert all((again / s.file).read_bytes() == (sharded / s.file).read_bytes() for s in m.shards)


def test_windows_read_from_the_shards_equal_the_arrays(both):
    one, sharded = both
    ds = load_dataset(one)
    episodes = ShardedEpisodes(sharded)
    blocks = list(episodes.blocks(block=4))
    assert np.array_equal(np.concatenate([b[0] for b in blocks]), ds.x)
    assert np.array_equal(np.concatenate([b[1] for b in blocks]), ds.u)
    rng = np.random.default_rng(0)
    e, s = rng.integers(0, 53, 300), rng.integers(0, 75 - 61 + 1, 300)
    x, u = episodes.gather(e, s, 61)
    steps = s[:, None] + np.arange(61)
    assert np.array_equal(x, ds.x[e[:, None], steps]) and np.array_equal(u, ds.u[e[:, None], steps])
    assert np.array_equal(episodes.params, ds.params)
    with pytest.raises(IndexError):
        episodes.gather(np.array([53]), np.array([0]), 61)


def test_streamed_loader_gives_the_in_memory_windows_for_the_same_seed(both):
    one, sharded = both
    mem = load_training_data(one, val_fraction=0.25, seed=7)
    streamed = load_training_data(sharded, val_fraction=0.25, seed=7)
    assert isinstance(mem.train, InMemoryEpisodes) and isinstance(streamed.train, StreamedEpisodes)
    assert streamed.streamed and not mem.streamed
    assert np.array_equal(mem.train_idx, streamed.train_idx) and np.array_equal(mem.val_idx, streamed.val_idx)
    assert mem.normalizer() == streamed.normalizer()
    assert torch.equal(mem.p_train, streamed.p_train)
    for seed in (0, 1):
        a = sample_from(mem.train, 64, torch.Generator().manual_seed(seed))
        b = sample_from(streamed.train, 64, torch.Generator().manual_seed(seed))
        assert all(torch.equal(p, q) for p, q in zip(a, b))
    va, vb = fixed_windows(mem.val, None, 50, 3), fixed_windows(streamed.val, None, 50, 3)
    assert all(torch.equal(p, q) for p, q in zip(va, vb))
    # a different seed draws other windows: the comparison can fail
    c = sample_from(streamed.train, 64, torch.Generator().manual_seed(9))
    assert not torch.equal(a[0], c[0])
    with pytest.raises(TypeError, match="streamed"):
        streamed.x_train


def test_training_on_shards_equals_training_on_the_file(both, tmp_path):
    one, sharded = both
    cfg = default_config("pendulum", "vcnodeti", epochs=1, steps_per_epoch=4, batch_size=8, val_windows=16,
                         model_overrides=dict(latent_dim=3, embed_dim=3, hidden=16, hidden_layers=1, lstm_hidden=8))
    quiet = dict(show_progress=False, log=lambda m: None)
    a = train(cfg, [one], tmp_path / "file", **quiet)
    b = train(cfg, [sharded], tmp_path / "shards", **quiet)
    wa, wb = load_checkpoint(a.last_dir).model.state_dict(), load_checkpoint(b.last_dir).model.state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert a.state.history[0]["val_rmse"] == b.state.history[0]["val_rmse"]
    card = load_checkpoint(b.last_dir).card
    assert card["data"]["streamed"] is True and "--shard-episodes 15" in card["commands"]["data"][0]


def test_a_damaged_or_missing_shard_is_named(both, tmp_path):
    _, sharded = both
    bad = tmp_path / "bad"
    write_shards(CONFIG, bad, shard_episodes=15)
    corrupt(bad / "shard-00002.npz")
    with pytest.raises(DatasetError, match="shard-00002.npz.*sha256"):
        verify_shards(bad)
    with pytest.raises(DatasetError, match="shard-00002.npz"):
        load_training_data(bad)
    (bad / "shard-00002.npz").unlink()
    with pytest.raises(DatasetError, match="shard-00002.npz.* is missing"):
        verify_shards(bad)
    manifest = json.loads((sharded / MANIFEST).read_text())
    for i, (change, needle) in enumerate([(dict(format="other"), "not a vcnode shard manifest"),
                                          (dict(episodes=54), "the shards hold 53 episodes"),
                                          (dict(shards=manifest["shards"][:2]), "the shards hold 30 episodes")]):
        folder = tmp_path / f"m{i}"
        folder.mkdir()
        (folder / MANIFEST).write_text(json.dumps(dict(manifest, **change)))
        with pytest.raises(DatasetError, match=needle):
            read_manifest(folder)


@pytest.mark.cli
def test_train_cli_names_the_damaged_shard_in_one_line_and_writes_nothing(tmp_path):
    data = tmp_path / "data"
    write_shards(CONFIG, data, shard_episodes=15)
    corrupt(data / "shard-00001.npz")
    for command in (["-m", "app.cli", "train"], ["-m", "vcnode.train"]):
        r = subprocess.run([sys.executable, *command, "--system", "pendulum", "--data", str(data),
                            "--out", str(tmp_path / "run"), "--epochs", "1", "--no-progress"],
                           cwd=ROOT, capture_output=True, text=True, timeout=300)
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert r.returncode in (1, 2) and len(lines) == 1, r.stderr
        assert lines[0].startswith("error:") and "shard-00001.npz" in lines[0] and "sha256" in lines[0]
        assert not (tmp_path / "run").exists()


@pytest.mark.cli
def test_generate_cli_writes_shards_and_leaves_nothing_on_bad_input(tmp_path):
    r = cli("generate", "pendulum", "--episodes", "30", "--steps", "70", "--seed", "2", "--shard-episodes", "12",
            "--out", str(tmp_path / "d"), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "3 shards" in r.stdout
    m = read_manifest(tmp_path / "d")
    assert [s.episodes for s in m.shards] == [12, 12, 6]
    single = generate_dataset(GenerateConfig(system="pendulum", episodes=30, steps=70, seed=2))
    assert np.array_equal(ShardedEpisodes(tmp_path / "d").params, single.params)
    before = sorted(os.listdir(tmp_path))
    for args, needle in [(["--shard-episodes", "0", "--out", str(tmp_path / "e")], "--shard-episodes"),
                         (["--shard-episodes", "5", "--out", str(tmp_path / "e.npz")], "is a folder"),
                         (["--shard-episodes", "5", "--out", str(tmp_path / "d")], "not empty"),
                         (["--shard-episodes", "5", "--actions", "sine", "--out", str(tmp_path / "e")], "--actions"),
                         (["--shard-episodes", "many", "--out", str(tmp_path / "e")], "must be an integer")]:
        r = cli("generate", "pendulum", "--episodes", "30", "--steps", "70", *args)
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], r.stderr
        assert sorted(os.listdir(tmp_path)) == before  # nothing new, no temporary folder
    assert read_manifest(tmp_path / "d") == m  # the existing folder is untouched


def test_a_failed_write_leaves_no_folder(tmp_path, monkeypatch):
    import vcnode.data.shards as shards

    calls = []

    def failing(path, arrays):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(path, arrays)

    real = shards.write_npz
    monkeypatch.setattr(shards, "write_npz", failing)
    with pytest.raises(DatasetError, match="No space left"):
        write_shards(CONFIG, tmp_path / "d", shard_episodes=15)
    assert os.listdir(tmp_path) == []
