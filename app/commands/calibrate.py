"""``vcnode-app calibrate --model DIR``: measure and write a model's embedding calibration.

Writes ``DIR/embedding_calibration.json`` (:mod:`vcnode.models.embedding_calibration`), which
the latent MPC's ``embedding_shift`` needs; how it is measured is in
:mod:`vcnode.evaluate.embedding_calibration`. A bad checkpoint, an ensemble or a model with
no dynamics embedding prints one ``error: ...`` line and exits 1; nothing is written then.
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
        seed: int = typer.Option(910, help="Seed of the pendulums and their start states."),
    ) -> None:
        """Measure where the model's dynamics embedding sits held near upright and swinging."""
        import torch

        from vcnode.evaluate.embedding_calibration import calibrate_embedding
        from vcnode.models.checkpoint import CheckpointError, load_checkpoint
        from vcnode.models.embedding_calibration import write_calibration
        from vcnode.models.predictor import Predictor
        from vcnode.systems import get_system

        torch.set_num_threads(1)
        try:
            loaded = load_checkpoint(model)
            if not getattr(loaded.model.config, "embed_dim", 0):
                raise ValueError(f"{model}: a {loaded.kind} model has no dynamics embedding to calibrate")
            command = "vcnode-app " + " ".join(shlex.quote(a) for a in sys.argv[1:])
            result = calibrate_embedding(Predictor(loaded), get_system(system), instances=instances, seed=seed,
                                         command=command)
        except (CheckpointError, ValueError, KeyError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=1)
        path = write_calibration(model, result)
        p = result.provenance
        typer.echo(f"wrote {path} ({p['windows_held']} windows held, {p['windows_away']} away; "
                   f"|held - away| = {float((result.direction ** 2).sum() ** 0.5):.3f})")
