"""Data-parallel training with ``torchrun``: two gloo ranks on the CPU train exactly what one
process does with the same global batch, a 2-rank checkpoint resumes on 1 rank, and a killed
rank stops the job quickly with a message instead of a hang."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch

from vcnode.data.generate import GenerateConfig, generate_dataset, save_dataset
from vcnode.models.checkpoint import load_checkpoint
from vcnode.train.config import default_config
from vcnode.train.distributed import Dist, DistributedError, my_parts, part_generator, resolve_device
from vcnode.train.loop import TrainError, train

pytestmark = pytest.mark.cli

ROOT = Path(__file__).resolve().parents[1]
STEPS, BATCH = 4, 16
ENV = dict(os.environ, OMP_NUM_THREADS="1")
QUIET = dict(show_progress=False, log=lambda m: None)


@pytest.fixture(scope="module")
def spiral_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "spiral.npz"
    save_dataset(generate_dataset(GenerateConfig(system="spiral", episodes=60, steps=90, seed=3)), path)
    return path


def options(data: Path, out: Path, epochs: int) -> list[str]:
    return ["--system", "spiral", "--data", str(data), "--out", str(out), "--epochs", str(epochs),
            "--steps-per-epoch", str(STEPS), "--batch-size", str(BATCH), "--latent-dim", "2", "--device", "cpu",
            "--no-progress"]


def same_run(epochs: int, parts: int = 2):
    """The config :func:`options` gives, with the batch cut in ``parts``."""
    return default_config("spiral", "vcnodeti", epochs=epochs, steps_per_epoch=STEPS, batch_size=BATCH,
                          batch_parts=parts, model_overrides=dict(latent_dim=2))


def weights(directory: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(directory).model.state_dict()


def close(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.allclose(a[k], b[k], rtol=1e-5, atol=1e-6) for k in a)


@pytest.fixture(scope="module")
def runs(spiral_file, tmp_path_factory) -> dict[str, Path]:
    """2 epochs on two gloo ranks (``vcnode-app train --nproc 2``, i.e. torchrun) and in one process."""
    root = tmp_path_factory.mktemp("ddp")
    r = subprocess.run([sys.executable, "-m", "app.cli", "train", *options(spiral_file, root / "two", 2),
                        "--nproc", "2"], cwd=ROOT, capture_output=True, text=True, timeout=300, env=ENV)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stderr.count("train vcnodeti on spiral") == 1  # rank 0 alone logs
    assert "2 ranks (gloo, cpu), 1 of 2 batch parts each" in r.stderr
    train(same_run(2), [spiral_file], root / "one", **QUIET)
    return dict(two=root / "two", one=root / "one", root=root)


def test_two_gloo_ranks_train_what_one_process_trains(spiral_file, runs, tmp_path):
    one, two = load_checkpoint(runs["one"] / "last"), load_checkpoint(runs["two"] / "last")
    assert close(one.model.state_dict(), two.model.state_dict())
    for h1, h2 in zip(one.card["history"], two.card["history"], strict=True):
        for key in ("train_loss", "train_recon", "val_loss", "val_rmse"):
            assert h1[key] == pytest.approx(h2[key], rel=1e-5, abs=1e-7), key
    assert two.card["training"]["world_size"] == 2 and two.card["training"]["backend"] == "gloo"
    assert two.card["train_config"]["batch_parts"] == 2
    assert sorted(p.name for p in runs["two"].iterdir()) == ["best", "last"]
    # the comparison can fail: the batch in one part (other loss draws) trains another model
    other = train(same_run(2, parts=1), [spiral_file], tmp_path / "p1", **QUIET)
    assert not close(weights(other.last_dir), two.model.state_dict())


def test_a_two_rank_checkpoint_resumes_on_one_rank(runs, tmp_path):
    for name in ("one", "two"):
        shutil.copytree(runs[name], tmp_path / name)
        result = train(same_run(3), None, tmp_path / name, resume=True, extend=dict(epochs=3), **QUIET)
        assert result.state.step == 3 * STEPS and [h["step"] for h in result.state.history] == [4, 8, 12]
    assert close(weights(tmp_path / "one" / "last"), weights(tmp_path / "two" / "last"))
    card = load_checkpoint(tmp_path / "two" / "last").card
    assert card["training"]["world_size"] == 1 and card["train_config"]["batch_parts"] == 2
    # and the resumed 2-rank run moved on: its weights are not the saved ones
    assert not close(weights(runs["two"] / "last"), weights(tmp_path / "two" / "last"))


def test_killed_rank_stops_the_job_with_a_message(spiral_file, tmp_path):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2", "-m",
           "vcnode.train", *options(spiral_file, tmp_path / "k", 500), "--timeout", "60"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=ENV)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
    deadline = time.monotonic() + 120
    while not any("epoch 1 " in line for line in lines) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, "".join(lines)
    victim = rank_pid(proc.pid, 1)
    os.kill(victim, signal.SIGKILL)
    t0 = time.monotonic()
    rc = proc.wait(timeout=90)
    took = time.monotonic() - t0
    time.sleep(0.3)
    text = "".join(lines)
    assert rc != 0 and took < 45, (rc, took)
    assert "error: rank 0 of 2: a collective failed" in text and "another rank died" in text, text[-3000:]
    assert "Signal 9 (SIGKILL)" in text  # torchrun's own report names the killed rank
    assert not any(line.startswith("[rank0]:") for line in lines)  # no traceback from the survivor


def rank_pid(parent: int, rank: int) -> int:
    """The pid of ``torchrun`` worker ``rank`` under the launcher ``parent`` (from /proc)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            env = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == parent and f"RANK={rank}".encode() in env and b"TORCHELASTIC_RUN_ID" in b" ".join(env):
            return int(pid)
    raise AssertionError(f"no rank {rank} under pid {parent}")


def test_batch_parts_and_their_draws():
    assert list(my_parts(4, Dist(rank=1, world_size=2, backend="gloo"))) == [2, 3]
    assert list(my_parts(2, Dist())) == [0, 1]
    with pytest.raises(DistributedError, match="3 ranks cannot share"):
        my_parts(4, Dist(rank=0, world_size=3, backend="gloo"))
    a = torch.rand(5, generator=part_generator(0, 7, 1))
    assert torch.equal(a, torch.rand(5, generator=part_generator(0, 7, 1)))
    for other in (part_generator(0, 7, 0), part_generator(0, 8, 1), part_generator(1, 7, 1)):
        assert not torch.equal(a, torch.rand(5, generator=other))
    with pytest.raises(ValueError, match="batch_parts"):
        default_config("spiral", batch_size=10, batch_parts=3).validate()


def test_parts_that_ranks_cannot_share_are_refused(spiral_file, tmp_path):
    cfg = default_config("spiral", epochs=1, steps_per_epoch=1, batch_size=12, batch_parts=3)
    with pytest.raises(TrainError, match="cannot be shared by 2 ranks"):
        train(cfg, [spiral_file], tmp_path / "x", dist=Dist(world_size=2, backend="gloo"), show_progress=False)
    assert not (tmp_path / "x").exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error of a machine without CUDA")
def test_cuda_without_a_gpu_is_one_clear_error(spiral_file, tmp_path):
    with pytest.raises(DistributedError, match="no CUDA device"):
        resolve_device("cuda")
    for command in (["-m", "app.cli", "train"], ["-m", "vcnode.train"]):
        r = subprocess.run([sys.executable, *command, *options(spiral_file, tmp_path / "c", 1)[:-3],
                            "--device", "cuda"], cwd=ROOT, capture_output=True, text=True, timeout=120)
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert r.returncode == 2 and len(lines) == 1 and "no CUDA device" in lines[0], r.stderr
    assert not (tmp_path / "c").exists()
