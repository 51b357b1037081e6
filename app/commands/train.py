"""``vcnode-app train``: train a model on a generated dataset, with best/last checkpoints.

Example: ``vcnode-app train --system pendulum --model vcnodeti --data data/pendulum.npz
--out runs/pendulum --minutes 40``; continue with ``--resume`` (same ``--out``); fine-tune a
checkpoint on more data with ``--init-from DIR``. ``--data`` may be given several times
(files of the same system and episode length). Writes
``OUT/best/`` and ``OUT/last/`` (``weights.safetensors``, ``config.json``, ``card.json``;
``last/`` also holds the optimiser state; ``--keep-every N`` adds ``OUT/epoch-NNN/`` every N
epochs). Bad arguments print one ``error: --option: ...`` line and exit 2 before anything is
written: ``--out``'s folder must exist and be writable (only ``OUT`` itself is created), each
``--data`` must be a ``.npz`` dataset whose observations and actions fit ``--system``. A run
that fails on good arguments exits 1.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import List, Optional

import typer

#: which option a message of the training configuration is about (message word -> option)
_OPTIONS = {"epochs": "--epochs", "steps_per_epoch": "--steps-per-epoch", "batch_size": "--batch-size",
            "threads": "--threads", "keep_every": "--keep-every", "seed": "--seed", "lr": "--lr",
            "minutes": "--minutes", "latent_dim": "--latent-dim", "param_weight": "--param-weight"}


def _npz_shapes(path: Path) -> dict[str, tuple[int, ...]]:
    """Shapes of the arrays in an ``.npz`` read from the headers only (no array is loaded);
    ``ValueError`` if the file is not a readable ``.npz`` archive."""
    import zipfile

    import numpy as np

    if not zipfile.is_zipfile(path):
        raise ValueError("not an .npz archive (a corrupt file, or another format)")
    shapes = {}
    with zipfile.ZipFile(path) as archive:
        for name in archive.namelist():
            if not name.endswith(".npy"):
                continue
            with archive.open(name) as member:
                version = np.lib.format.read_magic(member)
                read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                               else np.lib.format.read_array_header_2_0)
                shape, _, _ = read_header(member)  # the header only
            shapes[name[:-4]] = tuple(int(n) for n in shape)
    return shapes


def _npz_system(path: Path) -> str:
    """The ``system`` name stored in a dataset file ("unknown" if it has none)."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["system"]) if "system" in z.files else "unknown"
    except (OSError, ValueError, KeyError):
        return "unknown"


def check_data(paths: list[str], system: str) -> None:
    """Exit 2 naming ``--data`` unless every file is a ``.npz`` dataset of ``system``'s sizes."""
    from app.commands.errors import bad_argument
    from vcnode.systems import get_system

    spec = get_system(system)
    for item in paths:
        path = Path(item)
        if not path.is_file():
            bad_argument(f"{item!r} does not exist", "--data")
        try:
            shapes = _npz_shapes(path)
        except (OSError, ValueError) as exc:
            bad_argument(f"{item!r}: {exc}", "--data")
        missing = [k for k in ("x", "u") if k not in shapes]
        if missing:
            bad_argument(f"{item!r} is not a vcnode dataset (no {', '.join(missing)})", "--data")
        x, u = shapes["x"], shapes["u"]
        if len(x) != 3 or len(u) != 3 or x[-1] != spec.obs_dim or u[-1] != spec.action_dim:
            bad_argument(f"{item!r} holds {_npz_system(path)} data with {x[-1]} observations and {u[-1]} "
                         f"actions per step; {system} has {spec.obs_dim} and {spec.action_dim}", "--data")


#: peak learning rate of a fine-tune (``--init-from``) unless ``--lr`` is given
FINE_TUNE_LR = 3e-4


def register(cli: typer.Typer) -> None:
    """Add the ``train`` subcommand to ``cli``."""

    @cli.command("train")
    def train(
        system: str = typer.Option(..., help="System family of the data: spiral, pendulum, mujoco-pendulum, cartpole."),
        model: str = typer.Option("vcnodeti", help="Model kind: vcnodeti, vcnodet, cnode, cnode-vae, oracle."),
        data: Optional[List[str]] = typer.Option(None, "--data", help="Dataset .npz (repeatable; optional with --resume)."),
        out: str = typer.Option(..., "--out", help="Run directory for best/ and last/ checkpoints."),
        epochs: Optional[int] = typer.Option(None, help="Epochs [default: per system]."),
        steps_per_epoch: Optional[int] = typer.Option(None, help="Optimiser steps per epoch [default: per system]."),
        minutes: Optional[float] = typer.Option(None, help="Training time budget in minutes (all sessions together)."),
        seed: int = typer.Option(0, help="Seed of every random draw."),
        batch_size: Optional[int] = typer.Option(None, help="Windows per step [default: per system]."),
        lr: Optional[float] = typer.Option(None, help="Peak learning rate [default: 1e-3]."),
        latent_dim: Optional[int] = typer.Option(None, help="Latent size nz [default: per system]."),
        param_weight: Optional[float] = typer.Option(None, "--param-weight", help="VCNODETI: weight of the privileged-"
                                                     "parameter term (during training only, d must also predict the "
                                                     "true g, m, l linearly; identification still uses the window "
                                                     "alone) [default: 0, the paper's ELBO]; allowed with --init-from."),
        context_lsq: Optional[bool] = typer.Option(None, "--context-lsq/--no-context-lsq", help="VCNODETI: the dynamics "
                                                   "encoder also reads the window's least-squares fit of its one-step "
                                                   "changes [default: off, the paper's LSTM alone]; allowed with --init-from."),
        threads: int = typer.Option(1, help="torch threads (1 is fastest on a loaded 2-core machine)."),
        init_from: Optional[str] = typer.Option(None, "--init-from", help="Fine-tune the checkpoint in this directory "
                                                "(same kind; its normalisation; lr 3e-4 and no teacher forcing unless set)."),
        keep_every: int = typer.Option(0, "--keep-every", help="Also keep a checkpoint every N epochs in OUT/epoch-NNN/ "
                                       "(to choose one afterwards by control success); 0 = only best/ and last/."),
        resume: bool = typer.Option(False, "--resume", help="Continue from OUT/last/ (its settings; --epochs/--minutes extend)."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a tqdm progress bar."),
    ) -> None:
        """Train a model (ELBO, decaying teacher forcing, noise augmentation) and save checkpoints."""
        import torch

        torch.set_num_threads(min(2, max(1, threads)))
        from vcnode.data.generate import DatasetError
        from vcnode.models.checkpoint import CheckpointError
        import dataclasses

        from vcnode.models.registry import MODEL_KINDS
        from vcnode.systems import SYSTEM_NAMES
        from vcnode.train.config import default_config
        from vcnode.train.loop import TrainError, resolve_kind, train as run_training
        from vcnode.train.resume import ResumeError

        from app.commands.errors import bad_argument, check_folder_writable, failed, option_in

        def fail(message: str, option: str | None = None) -> None:
            bad_argument(message, option)

        if system not in SYSTEM_NAMES:
            fail(f"unknown system {system!r}; choose one of {', '.join(SYSTEM_NAMES)}", "--system")
        try:
            model = resolve_kind(model)
        except TrainError as exc:
            fail(str(exc), "--model")
        fields = {f.name for f in dataclasses.fields(MODEL_KINDS[model][0])}
        if latent_dim is not None and "latent_dim" not in fields:
            fail(f"model {model!r} has no latent size to set; drop --latent-dim")
        overrides = dict(epochs=epochs, steps_per_epoch=steps_per_epoch, minutes=minutes, seed=seed,
                         batch_size=batch_size, lr=lr, threads=threads, keep_every=keep_every)
        if param_weight is not None and "param_weight" not in fields:
            fail(f"model {model!r} has no privileged-parameter term; drop --param-weight")
        if context_lsq is not None and "context_lsq" not in fields:
            fail(f"model {model!r} has no window fit to read; drop --context-lsq")
        if param_weight is not None and param_weight < 0:
            fail(f"--param-weight must be >= 0, got {param_weight}")
        model_overrides = dict(latent_dim=latent_dim, param_weight=param_weight, context_lsq=context_lsq)
        model_overrides = {k: v for k, v in model_overrides.items() if v is not None}
        if model_overrides:
            overrides["model_overrides"] = model_overrides
        if init_from is not None:
            if resume:
                fail("--init-from starts a new run; --resume continues one: give only one of them")
            if latent_dim is not None:
                fail("--init-from keeps the checkpoint's architecture; drop --latent-dim")
            # a fine-tune starts from a model that already predicts on its own
            overrides.update(init_from=init_from, lr=FINE_TUNE_LR if lr is None else lr, tf_start=0.0)
        config = default_config(system, model, **overrides)
        try:
            config.validate()
        except ValueError as exc:
            fail(str(exc), option_in(str(exc), _OPTIONS))
        if not data and not resume:
            fail("FILE.npz is required (unless --resume)", "--data")
        # the output and inputs, before any work: nothing is written for a bad argument
        out_path = Path(out).expanduser()
        if out_path.exists() and not out_path.is_dir():
            fail(f"{out!r} is a file, not a run folder", "--out")
        if resume and not (out_path / "last").is_dir():
            fail(f"nothing to resume: {out!r} has no last/ checkpoint", "--out")
        check_folder_writable(out_path if out_path.is_dir() else out_path.parent, "--out")
        if data:
            check_data(list(data), system)
        if init_from is not None and not Path(init_from).is_dir():
            fail(f"{init_from!r}: checkpoint directory not found", "--init-from")
        command = " ".join(shlex.quote(a) for a in ["vcnode-app", *sys.argv[1:]])
        try:
            extend = {k: v for k, v in (("epochs", epochs), ("minutes", minutes)) if v is not None}
            result = run_training(config, data, out, resume=resume, show_progress=progress, command=command,
                                  extend=extend)
        except (TrainError, DatasetError, ResumeError, CheckpointError, ValueError) as exc:
            failed(str(exc))
        s = result.state
        typer.echo(f"trained {s.step} steps ({result.stopped_by}), {s.elapsed_s:.0f}s; best val rmse "
                   f"{s.best_val_rmse:.5f} at epoch {s.best_epoch}; best: {result.best_dir}  last: {result.last_dir}")
