"""``vcnode-app evaluate control --system cartpole``: closed-loop cart-pole swing-up and balance.

Example: ``vcnode-app evaluate control --system cartpole --model assets/models/mujoco-cartpole-vcnodeti
--instances 2000 --seed 0 --json``. The learned latent MPC and the true-dynamics references run
on the same instances and start sets; JSON keys in :mod:`vcnode.evaluate.control_cartpole`.
``--rrd FILE`` records the first ``--rrd-episodes`` episodes of every controller and start set
(cart x, θ, force, stage cost) and the summary table (paths under ``/eval/control``).
Bad arguments print one ``error: --option: ...`` line and exit 2, and nothing is written.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from app.commands.mpc_settings import parse_mpc_settings


def run_cartpole(model: str, instances: int, seed: int, system: str, controllers: Optional[str],
                 starts: Optional[str], horizon: Optional[int], workers: int, chunk: int, png: Optional[str],
                 outcomes: Optional[str], as_json: bool, progress: bool, mpc: list[str], rrd: Optional[str] = None,
                 rrd_episodes: int = 50) -> None:
    """Check the arguments (already parsed as numbers by ``evaluate control``) and run."""
    from vcnode.evaluate.control_cartpole import CONTROLLERS, STARTS, CartPoleEvalConfig, evaluate_cartpole
    from vcnode.models.checkpoint import CheckpointError

    from app.commands.errors import bad_argument, option_in

    names = tuple(s.strip() for s in (controllers or ",".join(CONTROLLERS)).split(",") if s.strip())
    start_sets = tuple(s.strip() for s in (starts or ",".join(STARTS)).split(",") if s.strip())
    if not names or any(n not in CONTROLLERS for n in names):
        bad_argument(f"must be a comma-separated subset of {','.join(CONTROLLERS)}, got {controllers!r}", "--controllers")
    if not start_sets or any(s not in STARTS for s in start_sets):
        bad_argument(f"must be a comma-separated subset of {','.join(STARTS)}, got {starts!r}", "--starts")
    if rrd is not None:
        from vcnode.recording.log_eval import check_eval_path
        from vcnode.recording.session import RecordingError

        try:
            rrd = str(check_eval_path(rrd))
        except RecordingError as exc:
            bad_argument(str(exc), "--rrd")
    if "vcnode" in names and not Path(model).is_dir():
        bad_argument(f"{model}: checkpoint directory not found", "--model")
    try:
        options = parse_mpc_settings(mpc)
    except ValueError as exc:
        bad_argument(str(exc), "--mpc")
    cfg = CartPoleEvalConfig(model=model, instances=instances, seed=seed, system=system, controllers=names,
                             starts=start_sets, workers=workers, chunk=chunk, png=png, outcomes=outcomes, rrd=rrd,
                             rrd_episodes=rrd_episodes,
                             progress=progress, controller_options=options,
                             **({} if horizon is None else {"horizon": horizon}))
    try:
        result = evaluate_cartpole(cfg)
    except (CheckpointError, ValueError) as exc:
        bad_argument(str(exc), option_in(str(exc), {"mpc setting": "--mpc", "setting": "--mpc", "model": "--model",
                                                    "checkpoint": "--model", "trained on": "--model"}))
    typer.echo(json.dumps(result, indent=2) if as_json else format_table(result))


def format_table(result: dict) -> str:
    """Human-readable summary of :func:`vcnode.evaluate.control_cartpole.evaluate_cartpole`'s result."""
    lines = [f"{result['instances']} instances of {result['system']}, seed {result['seed']}, latent MPC horizon "
             f"{result['horizon']}, wall time {result['wall_time_s']:.1f} s",
             f"{'start':8} {'controller':19} {'swing-up':>8} {'balance':>8} {'cost':>16} {'off track':>9} "
             f"{'up med s':>8} {'safe':>6}"]
    for start, per in result["results"].items():
        for name, m in per.items():
            up = "-" if m["up_median_s"] is None else f"{m['up_median_s']:.2f}"
            lines.append(f"{start:8} {name:19} {m['success_swingup']:8.1%} {m['success_balance']:8.1%} "
                         f"{m['cost_mean']:7.1f} ± {m['cost_std']:6.1f} {m['left_track']:9.1%} {up:>8} "
                         f"{m['safe_action_rate']:6.1%}")
    lat = result.get("latency_ms")
    if lat:
        lines.append("latency ms (median / p95): " + ", ".join(
            f"{k} {v['median']:.2f} / {v['p95']:.2f}" for k, v in lat.items()))
    for key, label in (("png", "figure"), ("outcomes", "per-instance outcomes"), ("rrd", "recording")):
        if result.get(key):
            lines.append(f"{label}: {result[key]}")
    return "\n".join(lines)
