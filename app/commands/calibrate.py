"""``vcnode-app calibrate --model DIR``: measure and write a model's embedding calibration.

Writes ``DIR/embedding_calibration.json`` (:mod:`vcnode.models.embedding_calibration`), which
the latent MPC's ``embedding_shift`` needs; how it is measured is in
:mod:`vcnode.evaluate.embedding_calibration`. A bad checkpoint, an ensemble, a model with
no dynamics embedding, a system that is no pendulum or a checkpoint folder this process
cannot write prints one ``error: --option: ...`` line and exits 2 before any work; nothing
is written then.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import typer


def register(cli: typer.Typer) -> None:
    """Add the ``calibrate`` subcommand to ``cli``."""

    @cli.command("calibrate")
    def calibrate(
        model: Path = typer.Option(..., help="Checkpoint directory to calibrate (the file is written into it)."),
        system: str = typer.Option("pendulum", help="System family whose episodes are identified."),
        instances: int = typer.Option(300, min=1, help="Randomised pendulums per start set (Gymnasium's, hanging down)."),
        seed: int = typer.Option(910, min=0, help="Seed of the pendulums and their start states."),
    ) -> None:
        """Measure where the model's dynamics embedding sits held near upright and swinging."""
        import torch

        from vcnode.evaluate.embedding_calibration import calibrate_embedding
        from vcnode.models.checkpoint import CheckpointError, load_checkpoint
        from vcnode.models.embedding_calibration import write_calibration
        from vcnode.models.predictor import Predictor
        from vcnode.systems import get_system

        from app.commands.errors import bad_argument, check_folder_writable

        torch.set_num_threads(1)
        try:
            loaded = load_checkpoint(model)
        except CheckpointError as exc:
            bad_argument(str(exc), "--model")
        if not getattr(loaded.model.config, "embed_dim", 0):
            bad_argument(f"{model}: a {loaded.kind} model has no dynamics embedding to calibrate", "--model")
        check_folder_writable(model, "--model")
        try:
            spec = get_system(system)
        except ValueError as exc:
            bad_argument(str(exc), "--system")
        try:
            command = "vcnode-app " + " ".join(shlex.quote(a) for a in sys.argv[1:])
            result = calibrate_embedding(Predictor(loaded), spec, instances=instances, seed=seed, command=command)
        except (CheckpointError, ValueError, KeyError) as exc:
            # calibrate_embedding checks the system and the model before it runs
            bad_argument(str(exc), "--system" if "system" in str(exc) else "--model")
        path = write_calibration(model, result)
        p = result.provenance
        typer.echo(f"wrote {path} ({p['windows_held']} windows held, {p['windows_away']} away; "
                   f"|held - away| = {float((result.direction ** 2).sum() ** 0.5):.3f})")
