"""``vcnode-app evaluate control``: closed-loop swing-up of randomised pendulums.

Example: ``vcnode-app evaluate control --model assets/models/mujoco-pendulum-vcnodeti
--instances 10000 --seed 0 --json --png runs/control.png``. The learned latent MPC and the
true-dynamics references (iLQR MPC, energy shaping + LQR) run on the same instances and
start sets; JSON keys are documented in :mod:`vcnode.evaluate.control`. ``--rrd FILE``
records the first ``--rrd-episodes`` (default 50) episodes of every controller and start set
and the summary table (entity paths in :mod:`vcnode.recording.layout`, ``/eval/control``).
Under ``torchrun --standalone --nproc-per-node N -m app.cli evaluate control ...`` the ranks share
the tasks and rank 0 prints the merged result (the same but for the timings).
Bad arguments (output paths and the model included, checked before any episode runs) print
one ``error: --option: ...`` line and exit 2, and nothing is written; no folder is created.
A run that fails exits 1.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from app.commands.mpc_settings import mpc_option, parse_mpc_settings


def control(
    model: str = typer.Option(..., help="Checkpoint folder of the learned model, or an ensemble folder (ensemble.json)."),
    instances: str = typer.Option("100", metavar="INT", help="Randomised instances (each runs from both start sets)."),
    seed: str = typer.Option("0", metavar="INT", help="Seed of parameters, start states and excitation."),
    system: str = typer.Option("pendulum", help="Simulated system: pendulum, mujoco-pendulum, cartpole or "
                                                "mujoco-cartpole (the cart-pole: vcnode.evaluate.control_cartpole)."),
    controllers: Optional[str] = typer.Option(None, help="Controllers, comma-separated (pendulum default "
                                              "vcnode,ilqr,energy_lqr; cart-pole also energy_lqr_nominal)."),
    starts: Optional[str] = typer.Option(None, help="Start sets, comma-separated: gym, down (pendulum, the "
                                         "default both); swingup, balance (cart-pole)."),
    horizon: Optional[str] = typer.Option(None, metavar="INT", help="Cart-pole only: the latent MPC's horizon "
                                          "in planning stages of 0.04 s (default 25: 1 s; the pendulum's is 24 steps)."),
    excitation: str = typer.Option("pump", help="The first 30 steps' model-free excitation: pump (energy pumping) "
                                                "or perlin (seeded open-loop Perlin torques)."),
    excitation_steps: str = typer.Option("30", metavar="INT", help="Steps of that excitation before the learned "
                                         "controller acts, 0–30; below 30 it plans from a window that grows "
                                         "(a model that reads any window length, e.g. mujoco-pendulum-vcnodeti-anyk)."),
    references_from_start: bool = typer.Option(False, "--references-from-start",
                                               help="The references act from step 0, without the excitation."),
    workers: str = typer.Option("2", metavar="INT", help="Worker processes."),
    chunk: str = typer.Option("250", metavar="INT", help="Instances per task (batched identification size)."),
    png: Optional[str] = typer.Option(None, "--png", help="Write the figure (return histograms, θ(t)) here."),
    rrd: Optional[str] = typer.Option(None, "--rrd", help="Write a Rerun recording (.rrd) of the episodes here."),
    rrd_episodes: str = typer.Option("50", metavar="INT",
                                     help="Episodes recorded per controller and start set (the first instances)."),
    outcomes: Optional[str] = typer.Option(
        None, "--outcomes", help="Write every instance's parameters, returns and success flags here (.npz)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar (stderr)."),
    mpc: list[str] = mpc_option(),
) -> None:
    """Success rates, returns and latencies of the learned latent MPC and the references."""
    import torch

    torch.set_num_threads(1)
    from vcnode.evaluate.control import CONTROLLERS, STARTS, ControlEvalConfig, evaluate_control
    from vcnode.models.checkpoint import CheckpointError

    from app.commands.errors import bad_argument, check_new_file, option_in

    def fail(message: str) -> None:
        bad_argument(message)

    def integer(name: str, value: str, minimum: int) -> int:
        # parsed here, not by click, so a typo gets the same one-line error
        try:
            number = int(value)
        except ValueError:
            bad_argument(f"--{name} must be an integer, got {value!r}")
        if number < minimum:
            bad_argument(f"--{name} must be at least {minimum}, got {number}")
        return number

    instances, seed = integer("instances", instances, 1), integer("seed", seed, 0)
    workers, chunk = integer("workers", workers, 1), integer("chunk", chunk, 1)
    if system in ("cartpole", "mujoco-cartpole"):
        from app.commands.evaluate_cartpole import run_cartpole

        if excitation != "pump":
            bad_argument("not available for the cart-pole (its excitation is fixed by its task)", "--excitation")
        if excitation_steps != "30" or references_from_start:
            bad_argument("not available for the cart-pole (its excitation is fixed by its task)",
                         "--references-from-start" if references_from_start else "--excitation-steps")
        run_cartpole(model=model, instances=instances, seed=seed, system=system, controllers=controllers,
                     starts=starts, horizon=None if horizon is None else integer("horizon", horizon, 1),
                     workers=workers, chunk=chunk, png=png, outcomes=outcomes, as_json=as_json, progress=progress,
                     mpc=mpc, rrd=rrd, rrd_episodes=integer("rrd-episodes", rrd_episodes, 0))
        return
    if horizon is not None:
        bad_argument("only for the cart-pole (the pendulum's horizon is 24)", "--horizon")
    controllers = controllers or "vcnode,ilqr,energy_lqr"
    starts = starts or "gym,down"
    names = tuple(s.strip() for s in controllers.split(",") if s.strip())
    start_sets = tuple(s.strip() for s in starts.split(",") if s.strip())
    rrd_episodes = integer("rrd-episodes", rrd_episodes, 0)
    excitation_steps = integer("excitation-steps", excitation_steps, 0)
    if excitation_steps > 30:
        bad_argument(f"--excitation-steps must be at most 30 (the identification window), got {excitation_steps}")
    if rrd is not None:
        from vcnode.recording.log_eval import check_eval_path
        from vcnode.recording.session import RecordingError

        try:
            rrd = str(check_eval_path(rrd))
        except RecordingError as exc:
            bad_argument(str(exc), "--rrd")
    if outcomes is not None:
        from vcnode.data.generate import DatasetError, check_writable

        try:
            outcomes = str(check_writable(outcomes))
        except DatasetError as exc:
            bad_argument(str(exc), "--outcomes")
    if png is not None:
        png = str(check_new_file(png, "--png", (".png",)))
    if not names or any(n not in CONTROLLERS for n in names):
        fail(f"--controllers must be a comma-separated subset of {','.join(CONTROLLERS)}, got {controllers!r}")
    if not start_sets or any(s not in STARTS for s in start_sets):
        fail(f"--starts must be a comma-separated subset of {','.join(STARTS)}, got {starts!r}")
    from vcnode.mpc.excitation import EXCITATIONS

    if excitation not in EXCITATIONS:
        fail(f"--excitation must be one of {', '.join(EXCITATIONS)}, got {excitation!r}")
    if system not in ("pendulum", "mujoco-pendulum"):
        fail(f"--system must be pendulum or mujoco-pendulum, got {system!r}")
    if "vcnode" in names:
        if not Path(model).is_dir():
            bad_argument(f"{model}: checkpoint directory not found", "--model")
        from vcnode.models.ensemble import load_predictor

        try:
            load_predictor(model)
        except CheckpointError as exc:
            bad_argument(str(exc), "--model")
    try:
        options = parse_mpc_settings(mpc)
    except ValueError as exc:
        bad_argument(str(exc), "--mpc")
    cfg = ControlEvalConfig(model=model, instances=instances, seed=seed, system=system, controllers=names,
                            starts=start_sets, excitation=excitation, excitation_steps=excitation_steps,
                            references_from_start=references_from_start, workers=workers, chunk=chunk, png=png, rrd=rrd, rrd_episodes=rrd_episodes, outcomes=outcomes,
                            progress=progress, controller_options=options)
    from vcnode.train.distributed import DistributedError, init_distributed, launched_by_torchrun, shutdown

    from app.commands.errors import failed

    # under torchrun the ranks share the tasks (vcnode.evaluate.control); rank 0 prints
    try:
        dist = init_distributed("cpu") if launched_by_torchrun() else None
    except DistributedError as exc:
        failed(str(exc))
    try:
        result = evaluate_control(cfg, dist=dist)
    except DistributedError as exc:
        failed(str(exc))
    except (CheckpointError, ValueError) as exc:
        # evaluate_control checks its configuration (the --mpc names and values) before any episode
        bad_argument(str(exc), option_in(str(exc), {"mpc setting": "--mpc", "setting": "--mpc", "model": "--model",
                                                    "checkpoint": "--model", "excitation_steps": "--excitation-steps"}))
    finally:
        if dist is not None:
            shutdown(dist)
    if result is None:  # another rank than 0: rank 0 prints the merged result
        return
    typer.echo(json.dumps(result, indent=2) if as_json else format_table(result))


def format_table(result: dict) -> str:
    """Human-readable summary of :func:`vcnode.evaluate.control.evaluate_control`'s result."""
    lines = [f"{result['instances']} instances of {result['system']}, seed {result['seed']}, "
             f"{result.get('excitation', 'perlin')} excitation, wall time {result['wall_time_s']:.1f} s"]
    lines.append(f"{'start':6} {'controller':11} {'cadm':>7} {'strict':>7} {'return':>17} {'safe':>6}")
    for start, per in result["results"].items():
        for name, m in per.items():
            lines.append(f"{start:6} {name:11} {m['success_cadm']:7.1%} {m['success_strict']:7.1%} "
                         f"{m['return_mean']:8.1f} ± {m['return_std']:6.1f} {m['safe_action_rate']:6.1%}")
    bins = result.get("by_gravity_torque")
    if bins:
        first = next(iter(next(iter(bins.values())).values()))
        heads = [f"{b['lo']:g}-{b['hi']:g}" if b["hi"] is not None else f"{b['lo']:g}+" for b in first]
        lines.append("success (CaDM) by m·g·l/2 in N·m: " + "  ".join(
            f"{h} (n {b['n']})" for h, b in zip(heads, first)))
        for start, per in bins.items():
            for name, rows in per.items():
                lines.append(f"{start:6} {name:11} " + " ".join(
                    f"{b['success_cadm']:7.1%}" if b["n"] else f"{'-':>7}" for b in rows))
    modes = result.get("failure_modes")
    if modes:
        names = list(next(iter(next(iter(modes.values())).values())))
        lines.append("how episodes ended: " + " ".join(f"{n:>12}" for n in names))
        for start, per in modes.items():
            for name, fr in per.items():
                lines.append(f"{start:6} {name:11} " + " ".join(f"{fr[n]:12.1%}" for n in names))
    lat = result.get("latency_ms")
    if lat:
        lines.append("latency ms (median / p95): " + ", ".join(
            f"{k} {v['median']:.2f} / {v['p95']:.2f}" for k, v in lat.items()))
    if result.get("png"):
        lines.append(f"figure: {result['png']}")
    if result.get("rrd"):
        lines.append(f"recording: {result['rrd']}")
    if result.get("outcomes"):
        lines.append(f"per-instance outcomes: {result['outcomes']}")
    return "\n".join(lines)


def register(cli: typer.Typer) -> None:
    """Add ``control`` to the ``evaluate`` sub-app ``cli``."""
    cli.command("control")(control)
