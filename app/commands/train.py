"""``vcnode-app train``: train a model on a generated dataset, with best/last checkpoints.

Example: ``vcnode-app train --system pendulum --model vcnodeti --data data/pendulum.npz
--out runs/pendulum --minutes 40``; continue with ``--resume`` (same ``--out``); fine-tune a
checkpoint on more data with ``--init-from DIR``. ``--data`` may be given several times
(files of the same system and episode length), or once as a sharded dataset folder
(``vcnode-app generate --shard-episodes``), whose windows are streamed. Writes
``OUT/best/`` and ``OUT/last/`` (``weights.safetensors``, ``config.json``, ``card.json``;
``last/`` also holds the optimiser state; ``--keep-every N`` adds ``OUT/epoch-NNN/`` every N
epochs). ``--nproc N`` trains data-parallel on N local processes: it launches
``torchrun --standalone --nproc-per-node N -m vcnode.train`` with the same options
(``vcnode/train/__main__.py``; ``--device`` picks gloo on CPU or NCCL on GPUs). Bad arguments
print one ``error: --option: ...`` line and exit 2 before anything is written: ``--out``'s
folder must exist and be writable (only ``OUT`` itself is created), each ``--data`` must be a
``.npz`` dataset or a sharded folder (whose shards' checksums are checked) whose observations
and actions fit ``--system``. A run that fails on good arguments exits 1.
"""

from __future__ import annotations

import os
import shlex
import sys
from typing import List, Optional

import typer

def _launch(nproc: int, forwarded: list[str], threads: int) -> None:
    """Run ``torchrun --standalone --nproc-per-node nproc -m vcnode.train FORWARDED`` through
    torch's own launcher in this process; a failed rank ends in one ``error:`` line and exit 1
    (the ranks' own lines and torchrun's log come before it)."""
    from torch.distributed.elastic.multiprocessing.api import SignalException
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.run import get_args_parser, run

    from app.commands.errors import failed

    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    args = get_args_parser().parse_args(["--standalone", "--nproc-per-node", str(nproc), "-m", "vcnode.train",
                                         *forwarded])
    try:
        run(args)
    except ChildFailedError as exc:
        rank, failure = exc.get_first_failure()
        how = (f"was killed by {failure.signal_name()}" if failure.exitcode < 0
               else f"exited with status {failure.exitcode}")
        failed(f"the {nproc}-process run stopped: rank {rank} {how} first (pid {failure.pid}); checkpoints "
               "written so far are in --out (continue with --resume)")
    except SignalException as exc:  # Ctrl-C or SIGTERM: the ranks stop at the same step and rank 0 saves
        failed(f"interrupted ({exc.sigval.name}); the ranks saved --out's last/ where they stopped (continue with "
               "--resume)")


def register(cli: typer.Typer) -> None:
    """Add the ``train`` subcommand to ``cli``."""

    @cli.command("train")
    def train(
        system: str = typer.Option(..., help="System family of the data: spiral, pendulum, mujoco-pendulum, cartpole."),
        model: str = typer.Option("vcnodeti", help="Model kind: vcnodeti, vcnodet, cnode, cnode-vae, oracle."),
        data: Optional[List[str]] = typer.Option(None, "--data", help="Dataset .npz (repeatable) or one sharded "
                                                 "dataset folder (streamed); optional with --resume."),
        out: str = typer.Option(..., "--out", help="Run directory for best/ and last/ checkpoints."),
        epochs: Optional[int] = typer.Option(None, help="Epochs [default: per system]."),
        steps_per_epoch: Optional[int] = typer.Option(None, help="Optimiser steps per epoch [default: per system]."),
        minutes: Optional[float] = typer.Option(None, help="Training time budget in minutes (all sessions together)."),
        seed: int = typer.Option(0, help="Seed of every random draw."),
        batch_size: Optional[int] = typer.Option(None, help="Windows per step, all processes together "
                                                 "[default: per system]."),
        batch_parts: Optional[int] = typer.Option(None, "--batch-parts", help="Cut each batch into this many equal "
                                                  "parts with their own loss draws, so N processes give the same "
                                                  "run as one [default: --nproc]."),
        lr: Optional[float] = typer.Option(None, help="Peak learning rate [default: 1e-3]."),
        latent_dim: Optional[int] = typer.Option(None, help="Latent size nz [default: per system]."),
        param_weight: Optional[float] = typer.Option(None, "--param-weight", help="VCNODETI: weight of the privileged-"
                                                     "parameter term (during training only, d must also predict the "
                                                     "true g, m, l linearly; identification still uses the window "
                                                     "alone) [default: 0, the paper's ELBO]; allowed with --init-from."),
        context_lsq: Optional[bool] = typer.Option(None, "--context-lsq/--no-context-lsq", help="VCNODETI: the dynamics "
                                                   "encoder also reads the window's least-squares fit of its one-step "
                                                   "changes [default: off, the paper's LSTM alone]; allowed with --init-from."),
        state_inclusive: Optional[bool] = typer.Option(None, "--state-inclusive/--no-state-inclusive", help="VCNODETI: "
                                                       "the latent contains the observation, z = [x, ψ(x)], decoded "
                                                       "exactly (no reconstruction floor) [default: off, the paper's "
                                                       "MLP decoder]."),
        random_context: bool = typer.Option(False, "--random-context", help="VCNODETI: each batch identifies from "
                                            "the last K steps of its 30-step context, K drawn uniformly from 1..30 "
                                            "per batch (seeded), so the model also identifies from short windows "
                                            "[default: off, always all 30]; allowed with --init-from."),
        threads: int = typer.Option(1, help="torch threads per process (1 is fastest on a loaded 2-core machine)."),
        init_from: Optional[str] = typer.Option(None, "--init-from", help="Fine-tune the checkpoint in this directory "
                                                "(same kind; its normalisation; lr 3e-4 and no teacher forcing unless set)."),
        keep_every: int = typer.Option(0, "--keep-every", help="Also keep a checkpoint every N epochs in OUT/epoch-NNN/ "
                                       "(to choose one afterwards by control success); 0 = only best/ and last/."),
        resume: bool = typer.Option(False, "--resume", help="Continue from OUT/last/ (its settings; --epochs/--minutes "
                                    "extend); on any number of processes."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a tqdm progress bar."),
        nproc: int = typer.Option(1, "--nproc", min=1, help="Train data-parallel on this many local processes "
                                  "(torchrun; 1 = in this process)."),
        device: str = typer.Option("auto", "--device", help="cuda, cpu or auto (a GPU when there is one)."),
        timeout: float = typer.Option(600.0, "--timeout", help="Seconds a process waits for the others before the "
                                      "run fails (--nproc > 1)."),
    ) -> None:
        """Train a model (ELBO, decaying teacher forcing, noise augmentation) and save checkpoints."""
        import torch

        torch.set_num_threads(min(2, max(1, threads)))
        from vcnode.data.generate import DatasetError
        from vcnode.models.checkpoint import CheckpointError
        from vcnode.train.distributed import DEVICES, DistributedError, init_distributed
        from vcnode.train.loop import TrainError, train as run_training
        from vcnode.train.options import OptionError, build_config, check_paths, torchrun_args
        from vcnode.train.resume import ResumeError

        from app.commands.errors import bad_argument, failed

        try:
            config = build_config(system, model, epochs=epochs, steps_per_epoch=steps_per_epoch, minutes=minutes,
                                  seed=seed, batch_size=batch_size, batch_parts=batch_parts, lr=lr,
                                  latent_dim=latent_dim, param_weight=param_weight, context_lsq=context_lsq,
                                  state_inclusive=state_inclusive, random_context=random_context,
                                  threads=threads, init_from=init_from, keep_every=keep_every, resume=resume)
            # the output and inputs, before any work: nothing is written for a bad argument
            check_paths(data, out, system, resume=resume, init_from=init_from, verify=True)
        except OptionError as exc:
            bad_argument(str(exc), exc.option)
        if device not in DEVICES:
            bad_argument(f"unknown device {device!r}; choose one of {', '.join(DEVICES)}", "--device")
        if not timeout > 0:
            bad_argument(f"must be positive, got {timeout}", "--timeout")
        if device == "cuda" and not torch.cuda.is_available():
            bad_argument("this torch build or machine has no CUDA device; use --device cpu", "--device")
        if nproc > 1:
            if config.batch_size % nproc:
                bad_argument(f"batch size {config.batch_size} cannot be shared by {nproc} processes; use a multiple "
                             f"of {nproc}", "--batch-size")
            if device in ("cuda", "auto") and torch.cuda.is_available() and torch.cuda.device_count() < nproc:
                bad_argument(f"{nproc} processes need {nproc} GPUs, this machine has {torch.cuda.device_count()}",
                             "--nproc")
            forwarded = torchrun_args(dict(
                system=system, model=model, data=data, out=out, epochs=epochs, steps_per_epoch=steps_per_epoch,
                minutes=minutes, seed=seed, batch_size=batch_size, batch_parts=batch_parts, lr=lr,
                latent_dim=latent_dim, param_weight=param_weight, context_lsq=context_lsq, threads=threads,
                state_inclusive=state_inclusive, random_context=random_context or None, init_from=init_from, keep_every=keep_every, resume=resume, progress=progress,
                verify=False,  # checked above
                device=device, timeout=timeout))
            _launch(nproc, forwarded, threads)
            return
        command = " ".join(shlex.quote(a) for a in ["vcnode-app", *sys.argv[1:]])
        try:
            dist = init_distributed(device, timeout)
            extend = {k: v for k, v in (("epochs", epochs), ("minutes", minutes)) if v is not None}
            result = run_training(config, data, out, resume=resume, show_progress=progress, command=command,
                                  extend=extend, dist=dist, verify_data=False)
        except (TrainError, DatasetError, ResumeError, CheckpointError, DistributedError, ValueError) as exc:
            failed(str(exc))
        s = result.state
        typer.echo(f"trained {s.step} steps ({result.stopped_by}), {s.elapsed_s:.0f}s; best val rmse "
                   f"{s.best_val_rmse:.5f} at epoch {s.best_epoch}; best: {result.best_dir}  last: {result.last_dir}")
