"""``vcnode-app evaluate``: benchmarks. ``identify`` (here) and ``control``
(``app/commands/evaluate_control.py``, registered when present).

Example: ``vcnode-app evaluate identify --model assets/models/mujoco-pendulum-vcnodeti
--episodes 1000 --seed 12345 --json [--rrd FILE]``; JSON keys in :mod:`vcnode.evaluate.identify`;
``--context 1,2,5,10,20,30`` adds a table (JSON ``by_context``) of both RMSEs and the posterior
width per model and window length K; ``--rrd`` records the RMSE tables and ``--rrd-windows`` windows (``/eval/identify`` in
:mod:`vcnode.recording.layout`). Both subcommands also run as the ranks of a ``torchrun`` job
(``torchrun --standalone --nproc-per-node N -m app.cli evaluate identify ...``): the ranks share
the work and rank 0 prints the merged result. Bad arguments print one ``error: --option: ...``
line and exit 2 before any work; a run that fails exits 1.
"""

from __future__ import annotations

import importlib.util
import json
from typing import Optional

import typer


def _context_length(text: str) -> int:
    """One K of ``--context``: a decimal integer (range checked by ``check_contexts``)."""
    text = text.strip()
    if not text.lstrip("-").isdigit():
        raise ValueError(f"context length {text!r} is not an integer (give K from 1 to 30, comma-separated)")
    return int(text)


def register(cli: typer.Typer) -> None:
    """Add the ``evaluate`` sub-app (``identify``, and ``control`` when available) to ``cli``."""
    sub = typer.Typer(help="Benchmarks: few-shot identification (identify) and closed-loop control (control).",
                      no_args_is_help=True)

    @sub.command("identify")
    def identify(
        model: str = typer.Option(..., help="Checkpoint folder (or a training run folder with best/)."),
        episodes: int = typer.Option(1000, help="Held-out random instances, one window each."),
        seed: int = typer.Option(12345, help="Seed of the held-out instances (use one not used for training)."),
        baselines: str = typer.Option("all", help="Baselines from --models-dir: all, none, or kinds/folders, comma-separated."),
        models_dir: Optional[str] = typer.Option(None, help="Where to look for baselines [default: assets/models]."),
        solvers: str = typer.Option("exact,euler,rk4,dopri5", help="Solvers to time, comma-separated."),
        latency: bool = typer.Option(True, "--latency/--no-latency", help="Time identify + 30-step predict."),
        rrd: Optional[str] = typer.Option(None, "--rrd", help="Write a Rerun recording (.rrd): RMSE tables and a few windows."),
        rrd_windows: int = typer.Option(4, min=0, help="Windows recorded with --rrd (truth and every model's prediction)."),
        context: Optional[str] = typer.Option(None, "--context", help="Also identify from the last K steps of each "
                                              "window's 30-step context, for each K of a comma-separated list "
                                              "(1 to 30, e.g. 1,2,5,10,20,30): both RMSEs and the posterior width "
                                              "per model and K (JSON: by_context)."),
        as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    ) -> None:
        """RMSE of 30-step predictions after identifying on 30 steps, and latency per solver."""
        import torch

        torch.set_num_threads(1)
        from vcnode.evaluate.identify import (ASSETS_MODELS, BenchmarkError, format_context_table, format_table,
                                              run_identify_benchmark)
        from vcnode.models.checkpoint import CheckpointError
        from vcnode.recording.log_eval import check_eval_path
        from vcnode.recording.session import RecordingError

        from pathlib import Path

        from app.commands.errors import bad_argument, option_in

        if rrd is not None:  # checked before any work
            try:
                check_eval_path(rrd)
            except RecordingError as exc:
                bad_argument(str(exc), "--rrd")
        contexts = None
        if context is not None:
            from vcnode.evaluate.identify import check_contexts

            try:
                contexts = check_contexts([_context_length(s) for s in context.split(",")])
            except (BenchmarkError, ValueError) as exc:
                bad_argument(str(exc), "--context")
        if models_dir is not None and not Path(models_dir).is_dir():
            bad_argument(f"{models_dir}: folder not found", "--models-dir")
        names = [s.strip() for s in baselines.split(",") if s.strip()]
        select = None if names == ["all"] else ([] if names == ["none"] else names)
        from vcnode.train.distributed import DistributedError, init_distributed, launched_by_torchrun, shutdown

        from app.commands.errors import failed

        # under torchrun the ranks share the windows (vcnode.evaluate.identify); rank 0 prints
        try:
            dist = init_distributed("cpu") if launched_by_torchrun() else None
        except DistributedError as exc:
            failed(str(exc))
        try:
            result = run_identify_benchmark(model, episodes, seed, select, models_dir or ASSETS_MODELS,
                                            [s.strip() for s in solvers.split(",") if s.strip()], latency,
                                            rrd=rrd, rrd_windows=rrd_windows, dist=dist, contexts=contexts)
        except (BenchmarkError, CheckpointError) as exc:
            # the benchmark checks its inputs before it runs: what it refuses is an argument
            bad_argument(str(exc), option_in(str(exc), {"episodes": "--episodes", "seed": "--seed",
                                                        "solver": "--solvers", "baseline": "--baselines",
                                                        "checkpoint": "--model", "model": "--model"}))
        except DistributedError as exc:
            failed(str(exc))
        finally:
            if dist is not None:
                shutdown(dist)
        if result is None:  # another rank than 0: rank 0 prints the merged result
            return
        text = json.dumps(result, indent=2) if as_json else format_table(result)
        if "by_context" in result and not as_json:
            text += "\n\n" + format_context_table(result)
        if result.get("rrd") and not as_json:
            text += f"\nrecording: {result['rrd']}"
        typer.echo(text)

    if importlib.util.find_spec("app.commands.evaluate_control") is not None:
        importlib.import_module("app.commands.evaluate_control").register(sub)
    cli.add_typer(sub, name="evaluate")
