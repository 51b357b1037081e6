"""``vcnode-app generate SYSTEM --out FILE.npz``: simulate a randomised dataset and save it.

Example: ``vcnode-app generate pendulum --episodes 10000 --steps 500 --seed 0
--actions perlin --start gym --out data/pendulum.npz``. Same arguments, same bytes.
Bad arguments print one ``error: ...`` line and exit 1 without touching ``--out``.
"""

from __future__ import annotations

from typing import Optional

import typer


def register(cli: typer.Typer) -> None:
    """Add the ``generate`` subcommand to ``cli``."""

    @cli.command("generate")
    def generate(
        system: Optional[str] = typer.Argument(None, help="System family: pendulum, spiral, mujoco-pendulum, cartpole."),
        out: Optional[str] = typer.Option(None, "--out", "-o", help="Output .npz file (required)."),
        episodes: Optional[str] = typer.Option(None, metavar="INT", help="Episodes, one randomised instance each "
                                               "(default 12000 for spiral, else 10000)."),
        steps: Optional[str] = typer.Option(None, metavar="INT", help="Observations per episode "
                                            "(default 400 for spiral, else 500)."),
        seed: str = typer.Option("0", metavar="INT", help="Root seed of every random draw."),
        actions: str = typer.Option("perlin", help="Excitation: perlin, uniform or mixed."),
        start: str = typer.Option("default", help="Start-state mode of the system (pendulum: gym, down)."),
        nominal: bool = typer.Option(False, "--nominal", help="Use the nominal parameters (no randomisation)."),
        params: str = typer.Option("normal", "--params", help="Spread of the randomised g, m, l over 0.4-1.6 x nominal: "
                                   "normal (the paper's truncated normal, 30 % std) or uniform."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    ) -> None:
        """Generate a dataset of randomised system instances driven by exciting actions."""
        from vcnode.data.generate import (DEFAULT_EPISODES, DEFAULT_STEPS, DatasetError, GenerateConfig,
                                          check_writable, generate_dataset, save_dataset)

        def fail(message: str) -> None:
            typer.echo(f"error: {message}", err=True)
            raise typer.Exit(code=1)

        def integer(name: str, value: Optional[str], default: int) -> int:
            # counts are parsed here, not by click, so a typo gets the same one-line error
            if value is None:
                return default
            try:
                return int(value)
            except ValueError:
                fail(f"--{name} must be an integer, got {value!r}")

        try:
            if system is None:
                fail("give a SYSTEM: pendulum, spiral, mujoco-pendulum or cartpole")
            if out is None:
                fail("--out FILE.npz is required")
            path = check_writable(out)
            defaults = {"spiral": (12_000, 400)}.get(system, (DEFAULT_EPISODES, DEFAULT_STEPS))
            config = GenerateConfig(
                system=system,
                episodes=integer("episodes", episodes, defaults[0]),
                steps=integer("steps", steps, defaults[1]),
                seed=integer("seed", seed, 0), actions=actions, start=start, randomize=not nominal, params=params,
            )
            ds = generate_dataset(config, progress=progress and config.episodes * config.steps >= 200_000)
            save_dataset(ds, path)
        except DatasetError as exc:
            fail(str(exc))
        except MemoryError:
            fail(f"not enough memory for {config.episodes} x {config.steps} steps; generate fewer episodes")
        typer.echo(f"wrote {path}: {ds.system} x {ds.x.shape}, u {ds.u.shape}, params {ds.params.shape}, "
                   f"dt {ds.dt:.6g} s, seed {ds.seed}")
