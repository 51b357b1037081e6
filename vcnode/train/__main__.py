"""``python -m vcnode.train``: the training command as one process of a ``torchrun`` job.

    torchrun --standalone --nproc-per-node 2 -m vcnode.train --system pendulum \\
        --data data/pendulum-100k --out runs/pendulum --device cpu

Every rank runs this module with the same arguments (those of ``vcnode-app train``, plus
``--device`` and ``--timeout``); without ``torchrun`` it is one process. Rank 0 alone prints
the log, the progress bar and the result, and writes the checkpoints. A bad argument prints
one ``error: --option: ...`` line on rank 0 and exits 2; a run that fails exits 1 with one
``error:`` line (a lost rank: on every rank that notices, naming itself).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from typing import NoReturn, Sequence

from vcnode.train.distributed import DEFAULT_TIMEOUT_S, DEVICES

BAD_ARGUMENT, FAILED = 2, 1


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2, as the app's commands
        print(f"error: {' '.join(message.split())}", file=sys.stderr)
        raise SystemExit(BAD_ARGUMENT)


def parser() -> argparse.ArgumentParser:
    """The options (the names and meanings of ``vcnode-app train``'s)."""
    p = _Parser(prog="python -m vcnode.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--system", required=True, help="system family of the data")
    p.add_argument("--model", default="vcnodeti", help="model kind: vcnodeti, vcnodet, cnode, cnode-vae, oracle")
    p.add_argument("--data", action="append", help="dataset .npz (repeatable) or one sharded folder")
    p.add_argument("--out", required=True, help="run folder for best/ and last/")
    p.add_argument("--epochs", type=int)
    p.add_argument("--steps-per-epoch", type=int)
    p.add_argument("--minutes", type=float)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, help="windows per step over all ranks together")
    p.add_argument("--batch-parts", type=int, help="equal parts of a batch, each with its own loss draws "
                   "[default: the number of ranks]")
    p.add_argument("--lr", type=float)
    p.add_argument("--latent-dim", type=int)
    p.add_argument("--param-weight", type=float)
    p.add_argument("--context-lsq", action=argparse.BooleanOptionalAction, default=None)
    p.add_argument("--state-inclusive", action=argparse.BooleanOptionalAction, default=None)
    p.add_argument("--random-context", action=argparse.BooleanOptionalAction, default=None)
    p.add_argument("--threads", type=int, default=1, help="torch threads per rank")
    p.add_argument("--init-from")
    p.add_argument("--keep-every", type=int, default=0)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--verify", action=argparse.BooleanOptionalAction, default=True,
                   help="check every shard's sha256 before training (a sharded --data)")
    p.add_argument("--device", choices=DEVICES, default="auto", help="cuda, cpu or auto (a GPU when there is one)")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S,
                   help="seconds a rank waits for the others before the job fails")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; returns the exit status."""
    args = parser().parse_args(argv)
    import torch

    from vcnode.data.generate import DatasetError
    from vcnode.models.checkpoint import CheckpointError
    from vcnode.train.distributed import DistributedError, init_distributed, launched_by_torchrun, shutdown
    from vcnode.train.loop import TrainError, train
    from vcnode.train.options import OptionError, build_config, check_paths
    from vcnode.train.resume import ResumeError

    torch.set_num_threads(min(2, max(1, args.threads)))
    main_rank = not launched_by_torchrun() or os.environ.get("RANK") == "0"

    def say(message: str, code: int) -> int:
        if main_rank:
            print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
        return code

    try:
        config = build_config(args.system, args.model, epochs=args.epochs, steps_per_epoch=args.steps_per_epoch,
                              minutes=args.minutes, seed=args.seed, batch_size=args.batch_size,
                              batch_parts=args.batch_parts, lr=args.lr, latent_dim=args.latent_dim,
                              param_weight=args.param_weight, context_lsq=args.context_lsq, threads=args.threads,
                              state_inclusive=args.state_inclusive, random_context=args.random_context,
                              init_from=args.init_from, keep_every=args.keep_every, resume=args.resume)
        check_paths(args.data, args.out, args.system, resume=args.resume, init_from=args.init_from, verify=False)
    except OptionError as exc:
        text = str(exc)
        return say(text if exc.option is None or text.startswith(exc.option) else f"{exc.option}: {text}",
                   BAD_ARGUMENT)
    try:
        dist = init_distributed(args.device, args.timeout)
    except DistributedError as exc:
        return say(str(exc), BAD_ARGUMENT if "device" in str(exc) else FAILED)
    prefix = f"torchrun --nproc-per-node {dist.world_size}" if dist.distributed else "python"
    command = " ".join([prefix, "-m", "vcnode.train",
                        *(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))])
    extend = {k: v for k, v in (("epochs", args.epochs), ("minutes", args.minutes)) if v is not None}
    try:
        result = train(config, args.data, args.out, resume=args.resume, show_progress=args.progress,
                       command=command, extend=extend, dist=dist, verify_data=args.verify)
    except DistributedError as exc:  # this rank noticed the loss: it says so itself
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return FAILED
    except (TrainError, DatasetError, ResumeError, CheckpointError, ValueError) as exc:
        return say(str(exc), FAILED)
    finally:
        shutdown(dist)
    if dist.is_main:
        s = result.state
        print(f"trained {s.step} steps ({result.stopped_by}), {s.elapsed_s:.0f}s; best val rmse "
              f"{s.best_val_rmse:.5f} at epoch {s.best_epoch}; best: {result.best_dir}  last: {result.last_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
