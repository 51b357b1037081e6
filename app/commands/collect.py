"""``vcnode-app collect --model DIR --out FILE.npz``: on-policy data from the learned MPC
(``--policy ilqr``: expert data from the true-dynamics iLQR reference, no model).

Example: ``vcnode-app collect --model assets/models/mujoco-pendulum-vcnodeti --episodes 4000
--steps 300 --seed 30 --start mixed --noise 0,1 --out data/mujoco-pendulum-mpc.npz``, then
fine-tune on it together with the generated files: ``vcnode-app train ... --data
data/mujoco-pendulum-gym.npz --data data/mujoco-pendulum-mpc.npz --init-from DIR``.
See :mod:`vcnode.mpc.collect`. Bad arguments (the settings, ``--out``'s folder and the
model, all checked before any episode runs) print one ``error: --option: ...`` line and exit
2 without touching ``--out``; a run that fails exits 1.
"""

from __future__ import annotations

import typer

from app.commands.mpc_settings import mpc_option, parse_mpc_settings


def register(cli: typer.Typer) -> None:
    """Add the ``collect`` subcommand to ``cli``."""

    @cli.command("collect")
    def collect(
        model: str = typer.Option("", "--model", help="Checkpoint directory of the controlling model (--policy mpc)."),
        policy: str = typer.Option(
            "mpc", help="Who controls: mpc (the learned latent MPC of --model) or ilqr (the true-dynamics "
                        "reference, expert data; no model); for the cart-pole energy_lqr (its true-dynamics "
                        "energy + LQR reference, vcnode.mpc.cartpole.collect)."),
        out: str = typer.Option(..., "--out", "-o", help="Output .npz file."),
        system: str = typer.Option("mujoco-pendulum", help="Simulated system (dataset label): mujoco-pendulum, pendulum, "
                                                                      "mujoco-cartpole or cartpole."),
        episodes: int = typer.Option(2000, help="Episodes, one randomised instance each."),
        steps: int = typer.Option(300, help="Observations per episode (as the generated files)."),
        seed: int = typer.Option(0, help="Root seed of every random draw."),
        start: str = typer.Option("mixed", help="Start states: gym, down or mixed (half each); the cart-pole's "
                                                "swingup, gym or mixed."),
        noise: str = typer.Option("0,1", help="Range LOW,HIGH of the per-episode exploration-noise gain (N·m; N "
                                              "for the cart-pole)."),
        min_gravity_torque: float = typer.Option(
            0.0, help="Only instances with m·g·l/2 at least this (N·m), drawn from the training distribution; 0: all."),
        params: str = typer.Option("normal", "--params", help="Spread of g, m, l over 0.4-1.6 x nominal: normal "
                                   "(the training distribution) or uniform."),
        mpc: list[str] = mpc_option(),
        workers: int = typer.Option(2, help="Worker processes."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    ) -> None:
        """Run the learned latent MPC (or the iLQR reference) with exploration noise on randomised instances and save the episodes."""
        import math

        from app.commands.errors import bad_argument, failed, option_in
        from vcnode.data.generate import DatasetError, check_writable, save_dataset
        from vcnode.mpc.collect import CollectConfig, collect_dataset

        options = {"episodes": "--episodes", "chunk": "--workers", "workers": "--workers", "steps": "--steps",
                   "seed": "--seed", "unknown start": "--start", "noise": "--noise", "policy": "--policy",
                   "model": "--model", "--mpc": "--mpc", "mpc setting": "--mpc", "min_gravity_torque":
                   "--min-gravity-torque", "parameter distribution": "--params", "system": "--system"}
        try:
            low, high = (float(v) for v in noise.split(","))
        except ValueError:
            bad_argument(f"must be LOW,HIGH (two numbers), got {noise!r}", "--noise")
        if not (math.isfinite(low) and math.isfinite(high)):
            bad_argument(f"must be two finite numbers, got {noise!r}", "--noise")
        try:
            settings = parse_mpc_settings(mpc)
        except ValueError as exc:
            bad_argument(str(exc), "--mpc")
        try:
            path = check_writable(out)
        except DatasetError as exc:
            bad_argument(str(exc), "--out")
        if system in ("cartpole", "mujoco-cartpole"):
            from vcnode.mpc.cartpole.collect import CartPoleCollectConfig, collect_cartpole

            if policy != "energy_lqr" or model or settings or min_gravity_torque or params != "normal":
                bad_argument("the cart-pole collects expert data only: --policy energy_lqr, without --model, --mpc, "
                             "--min-gravity-torque or --params", "--policy")
            cp = CartPoleCollectConfig(system=system, episodes=episodes, steps=steps, seed=seed, start=start,
                                       noise_low=low, noise_high=high)
            try:
                cp.validate()
                ds = collect_cartpole(cp, out=out)
                save_dataset(ds, path)
            except DatasetError as exc:
                bad_argument(str(exc), option_in(str(exc), options))
            typer.echo(f"wrote {path}: {ds.n_episodes} episodes x {ds.n_steps} steps of {ds.system}")
            return
        cfg = CollectConfig(model=model, policy=policy, system=system, episodes=episodes, steps=steps, seed=seed,
                            start=start, noise_low=low, noise_high=high, min_gravity_torque=min_gravity_torque,
                            params=params, mpc=settings, workers=workers)
        try:
            cfg.validate()
        except (DatasetError, ValueError) as exc:
            bad_argument(str(exc), option_in(str(exc), options))
        if policy == "mpc":
            from vcnode.models.checkpoint import CheckpointError, load_checkpoint

            try:
                load_checkpoint(model)
            except CheckpointError as exc:
                bad_argument(str(exc), "--model")
        try:
            ds = collect_dataset(cfg, out=out, progress=progress)
            save_dataset(ds, path)
        except DatasetError as exc:
            failed(str(exc))
        typer.echo(f"wrote {path}: {ds.n_episodes} episodes x {ds.n_steps} steps of {ds.system}")

