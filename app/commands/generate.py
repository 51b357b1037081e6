"""``vcnode-app generate SYSTEM --out FILE.npz``: simulate a randomised dataset and save it.

Example: ``vcnode-app generate pendulum --episodes 10000 --steps 500 --seed 0
--actions perlin --start gym --out data/pendulum.npz``. Same arguments, same bytes.
``--shard-episodes N --out FOLDER`` writes a sharded dataset instead (shards of N episodes and a
``manifest.json`` with counts, seeds, the config and a sha256 per shard; one shard in memory at
a time; :mod:`vcnode.data.shards`): the same episodes as the single file, for data too big
for memory, streamed by ``vcnode-app train --data FOLDER``.
Bad arguments print one ``error: --option: ...`` line and exit 2 without touching ``--out``
(checked, with the other arguments, before anything is simulated).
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
        feedback: str = typer.Option("none", "--feedback", help="Data feedback of the system added to the "
                                     "excitation: none, or the cart-pole's track (a PD pull to the track centre)."),
        shard_episodes: Optional[str] = typer.Option(None, "--shard-episodes", metavar="INT", help="Write a sharded "
                                                     "dataset: --out is a new folder of shards of INT episodes "
                                                     "and a manifest (for data larger than memory)."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    ) -> None:
        """Generate a dataset of randomised system instances driven by exciting actions."""
        from vcnode.data.generate import (DEFAULT_EPISODES, DEFAULT_STEPS, DatasetError, GenerateConfig,
                                          check_writable, generate_dataset, save_dataset)

        from vcnode.data.shards import check_new_folder, write_shards

        from app.commands.errors import bad_argument, failed, option_in

        options = {"episodes": "--episodes", "steps": "--steps", "seed": "--seed", "unknown action": "--actions",
                   "action": "--actions", "parameter distribution": "--params", "nominal": "--nominal",
                   "start": "--start", "feedback": "--feedback", "output": "--out", "cannot write": "--out", "system": "SYSTEM"}

        def integer(name: str, value: Optional[str], default: int) -> int:
            # counts are parsed here, not by click, so a typo gets the same one-line error
            if value is None:
                return default
            try:
                return int(value)
            except ValueError:
                bad_argument(f"--{name} must be an integer, got {value!r}")

        if system is None:
            bad_argument("give a SYSTEM: pendulum, spiral, mujoco-pendulum or cartpole")
        if out is None:
            bad_argument("FILE.npz is required" if shard_episodes is None else "a new folder is required", "--out")
        per_shard = None if shard_episodes is None else integer("shard-episodes", shard_episodes, 0)
        if per_shard is not None and per_shard <= 0:
            bad_argument(f"must be a positive integer, got {per_shard}", "--shard-episodes")
        try:
            path = check_writable(out) if per_shard is None else check_new_folder(out)
        except DatasetError as exc:
            bad_argument(str(exc), "--out")
        defaults = {"spiral": (12_000, 400)}.get(system, (DEFAULT_EPISODES, DEFAULT_STEPS))
        try:
            config = GenerateConfig(
                system=system,
                episodes=integer("episodes", episodes, defaults[0]),
                steps=integer("steps", steps, defaults[1]),
                seed=integer("seed", seed, 0), actions=actions, start=start, randomize=not nominal, params=params,
                feedback=feedback,
            )
            config.validate()
        except DatasetError as exc:
            bad_argument(str(exc), option_in(str(exc), options))
        from vcnode.systems import SYSTEM_NAMES, get_system

        if system not in SYSTEM_NAMES:
            bad_argument(f"unknown system {system!r}; choose one of {', '.join(SYSTEM_NAMES)}", "SYSTEM")
        import numpy as np

        from vcnode.data.randomize import sample_params

        spec = get_system(system)
        if start != "default":
            try:
                spec.initial_state(np.random.default_rng(0), 1, start)
            except ValueError as exc:
                bad_argument(str(exc), "--start")
        try:
            sample_params(spec, 0, np.random.default_rng(0), params)
        except ValueError as exc:
            bad_argument(str(exc), "--params")
        try:
            spec.excitation_feedback(feedback, np.random.default_rng(0), 1)
        except ValueError as exc:
            bad_argument(str(exc), "--feedback")
        show = progress and config.episodes * config.steps >= 200_000
        if per_shard is not None:
            try:
                m = write_shards(config, path, per_shard, progress=show)
            except DatasetError as exc:
                failed(str(exc))
            except MemoryError:
                failed(f"not enough memory for a shard of {per_shard} x {config.steps} steps; use a smaller "
                       "--shard-episodes")
            typer.echo(f"wrote {path}/: {m.system} x ({m.episodes}, {m.steps}, {m.obs_dim}) in {len(m.shards)} shards "
                       f"of up to {m.shard_episodes} episodes, dt {m.dt:.6g} s, seed {m.seed}; manifest.json")
            return
        try:
            ds = generate_dataset(config, progress=show)
            save_dataset(ds, path)
        except DatasetError as exc:
            failed(str(exc))
        except MemoryError:
            failed(f"not enough memory for {config.episodes} x {config.steps} steps; generate fewer episodes "
                   "or write shards (--shard-episodes)")
        typer.echo(f"wrote {path}: {ds.system} x {ds.x.shape}, u {ds.u.shape}, params {ds.params.shape}, "
                   f"dt {ds.dt:.6g} s, seed {ds.seed}")
