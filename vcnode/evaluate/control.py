"""Closed-loop control evaluation: the learned latent MPC against true-dynamics references.

Setup: ``N`` instances with g, m, l from :func:`vcnode.data.randomize.sample_params`
(N(nominal, 30 %) truncated to 0.4–1.6× by resampling), seeded by ``seed``; two start sets on
the same instances: ``gym`` (Pendulum-v1's reset: θ ~ U(-π, π), θ̇ ~ U(-1, 1)) and ``down``
(hanging at rest). Episodes of 200 steps; the first 30 apply the same model-free excitation
for every controller (``excitation``, :mod:`vcnode.mpc.excitation`: ``pump``, energy pumping,
by default; ``perlin``, seeded open-loop Perlin torques, the earlier protocol), so the
comparison isolates the controllers (``excitation_steps`` below 30: the learned controller
plans from that step on with the window it has, growing to 30, and with
``references_from_start`` the references act from step 0). Controllers: ``vcnode`` (the learned latent MPC,
horizon 24, re-identified every step from the last 30 steps), ``ilqr`` (true-dynamics
iLQR MPC, horizon 24, same cost), ``energy_lqr`` (energy shaping + LQR, true parameters).

Success rules, on the wrapped angle θ(t), t = 0 … 200 (the states visited):
``cadm``: |θ| < π/3 for at least 100 consecutive steps (CaDM's pendulum rule);
``strict``: |θ| < 0.1 rad and |θ̇| < 0.5 rad/s at every one of the last 50 states.

Parallelism: instances are split into chunks; each (start set, controller, chunk) is one task
run by a pool of ``workers`` processes (one torch thread each); inside a task the
identification and condensing are batched over the chunk's instances and the QPs are solved
one by one with OSQP. Under ``torchrun`` (``dist=``) the ranks share the tasks and merge the
outputs: the same JSON as one process but for the timings.

JSON keys (``evaluate_control(...)`` returns this dict; ``--json`` prints it):

- ``model`` (str), ``system`` (str), ``instances`` (int), ``seed`` (int), ``steps`` (200),
  ``excitation`` (``"pump"`` or ``"perlin"``), ``excitation_steps`` (30; fewer: the learned controller plans from a window that grows from
  that many steps), ``references_from_start`` (bool: the references skipped the excitation), ``horizon`` (24), ``workers`` (int), ``wall_time_s`` (float)
- ``params``: per parameter name ``{"mean", "min", "max"}`` of the sampled values
- ``results``: ``{start: {controller: metrics}}`` with start in ``gym``, ``down`` and
  controller in ``vcnode``, ``ilqr``, ``energy_lqr``; ``metrics`` =
  ``success_cadm`` (fraction in [0, 1]), ``success_strict`` (fraction), ``return_mean``,
  ``return_std`` (Gymnasium return: minus the summed cost over all 200 steps, ≤ 0),
  ``safe_action_rate`` (fraction of controlled steps that took the QP's safe action; 0 for
  the references), ``model_failures`` (steps whose guarded model call failed),
  ``budget_cuts`` (steps the ``time_budget_ms`` setting cut short; 0 without one), ``n`` (episodes)
- ``by_gravity_torque``: ``{start: {controller: [bin, ...]}}``, the same metrics per bin of
  the peak gravity torque m·g·l/2 (N·m; bins 0–4, 4–5, 5–6, 6–8, 8+): ``{"lo", "hi" (null for
  the last), "n", "success_cadm", "success_strict", "return_mean"}`` (null where n is 0;
  :mod:`vcnode.evaluate.breakdown`), and ``"modes"``, the fractions of the bin's episodes in
  each failure mode (as ``failure_modes``)
- ``failure_modes``: ``{start: {controller: {mode: fraction}}}``, how the episodes ended, with
  mode in ``held``, ``held_off``, ``over_the_top``, ``fell_back``, ``late``, ``never_up``
  (fractions of all episodes, summing to 1; :mod:`vcnode.evaluate.failure_modes`)
- ``latency_ms`` (learned controller, per control step and instance, milliseconds):
  ``identify_single`` (one-instance identification call), ``identify_batched_per_instance``
  (batched call time / chunk size), ``qp`` (per-instance planning: its share of the batched
  cost linearisation, Riccati terminal and condensing, plus its OSQP solves, all SQP
  iterations of the step together), ``qp_solve`` (one OSQP solve, warm-started, of those
  iterations),
  ``total_single`` (identify_single + qp of the single-instance probe); each
  ``{"median", "p95"}``
- ``png`` (str or null): the figure written (return histograms, θ(t) traces)
- ``rrd`` (str or null): the Rerun recording written (``rrd``): per start set and controller
  its metrics and the first ``rrd_episodes`` episodes' θ, θ̇, torque and stage cost
  (paths in :mod:`vcnode.recording.layout`, ``/eval/control``)
- ``outcomes`` (str or null): the per-instance table written (``outcomes``, an ``.npz``:
  parameters, start states, and per start set and controller every return, success flag and
  failure mode;
  :func:`vcnode.evaluate.breakdown.write_outcomes`)
- ``config``: the :class:`ControlEvalConfig` used, field by field
- ``controller``: the learned controller's full settings, core
  (:class:`~vcnode.mpc.core.LatentMPCConfig`) and task (:class:`~vcnode.mpc.pendulum.PendulumSwingUp`)
  in one dict (``--mpc`` options over the defaults of the code that ran), or null without ``vcnode``
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vcnode.data.generate import check_writable
from vcnode.data.randomize import sample_params
from vcnode.evaluate.breakdown import by_gravity_torque, write_outcomes
from vcnode.evaluate.failure_modes import episode_modes, mode_fractions
from vcnode.evaluate.pool import cached_predictor, check_selection, run_tasks, stats_ms
from vcnode.mpc.closed_loop import needed_prefix, run_batch
from vcnode.mpc.energy_lqr import EnergyLQRController
from vcnode.mpc.excitation import EXCITATION_STEPS, check_excitation, excitation_actions, make_excitation
from vcnode.mpc.pendulum.success import success_cadm, success_strict
from vcnode.mpc.reference_ilqr import ILQRConfig, ILQRController
from vcnode.mpc.tasks import controller_settings, latent_mpc, settings_record
from vcnode.systems import get_system

CONTROLLERS = ("vcnode", "ilqr", "energy_lqr")
STARTS = ("gym", "down")
#: instances whose θ(t) is kept for the figure
TRACE_INSTANCES = 8


@dataclass(frozen=True)
class ControlEvalConfig:
    """Settings of one control evaluation (saved into the JSON as given)."""

    #: checkpoint directory of the learned model
    model: str
    instances: int = 100
    seed: int = 0
    #: simulated system: "pendulum" (batched numpy) or "mujoco-pendulum"
    system: str = "pendulum"
    steps: int = 200
    #: the first steps' model-free excitation, one of vcnode.mpc.excitation.EXCITATIONS
    excitation: str = "pump"
    #: steps of that excitation before the learned controller acts (0–30; below 30 it plans from a
    #: window that grows, which needs a model that reads any window length)
    excitation_steps: int = 30
    #: the references act from step 0 instead of after the same excitation
    references_from_start: bool = False
    horizon: int = 24
    controllers: tuple[str, ...] = CONTROLLERS
    starts: tuple[str, ...] = STARTS
    workers: int = 2
    #: instances per task (batched identification size)
    chunk: int = 250
    #: control steps of the single-instance latency probe
    latency_steps: int = 60
    png: str | None = None
    #: Rerun recording of the episodes (.rrd), or None
    rrd: str | None = None
    #: per-instance outcomes (.npz, :func:`vcnode.evaluate.breakdown.write_outcomes`), or None
    outcomes: str | None = None
    #: episodes recorded per controller and start set (the first instances)
    rrd_episodes: int = 50
    progress: bool = True
    #: learned-controller settings, ``--mpc`` names (see :mod:`vcnode.mpc.tasks`)
    controller_options: dict = field(default_factory=dict)


def _mpc_settings(cfg: ControlEvalConfig) -> dict:
    """The learned controller's ``--mpc`` settings with the evaluation's horizon and history."""
    return dict(settings=cfg.controller_options, horizon=cfg.horizon, history=EXCITATION_STEPS)


def prefix_steps(cfg: ControlEvalConfig, controller: str) -> int:
    """Excitation steps before ``controller`` acts."""
    return 0 if cfg.references_from_start and controller != "vcnode" else cfg.excitation_steps


def check_prefix(cfg: ControlEvalConfig) -> None:
    """``ValueError`` unless ``excitation_steps`` is within 0..30 and the learned controller
    (if selected) can plan after that many steps."""
    if not 0 <= cfg.excitation_steps <= EXCITATION_STEPS:
        raise ValueError(f"excitation_steps must be within 0..{EXCITATION_STEPS}, got {cfg.excitation_steps}")
    if "vcnode" in cfg.controllers:
        need = needed_prefix(make_controller("vcnode", np.zeros((1, 3)), cfg), EXCITATION_STEPS)
        if cfg.excitation_steps < need:
            raise ValueError(f"excitation_steps {cfg.excitation_steps} is too short for {cfg.model}: its model "
                             f"identifies from at least {need} steps (models that read any window length need 1)")


def make_controller(name: str, params: np.ndarray, cfg: ControlEvalConfig):
    """Build controller ``name`` for instances with ``params (E, 3)``."""
    if name == "vcnode":
        return latent_mpc(cached_predictor(cfg.model), cfg.system, **_mpc_settings(cfg))
    if name == "ilqr":
        return ILQRController(params, ILQRConfig(horizon=cfg.horizon))
    if name == "energy_lqr":
        return EnergyLQRController(params)
    raise ValueError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")


def draw_instances(system, n: int, seed: int, excitation_steps: int) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """The evaluation's instances: ``params (n, P)`` from ``sample_params`` (seed ``seed``),
    start states ``{start: (n, ds)}`` for every start set (seed ``seed + 1``) and the Perlin
    excitation torques ``(n, excitation_steps, du)`` (seed ``seed + 2``; used by
    ``excitation="perlin"``, see :func:`episode_excitation`)."""
    params = sample_params(system, n, np.random.default_rng(seed))
    starts = {s: system.initial_state(np.random.default_rng(seed + 1), n, s) for s in STARTS}
    return params, starts, excitation_actions(seed + 2, n, excitation_steps)


def episode_excitation(cfg: ControlEvalConfig, perlin_torques: np.ndarray, steps: int | None = None):
    """The excitation of ``cfg.excitation`` over its first ``steps`` (default
    ``cfg.excitation_steps``; 0: None) for a chunk whose Perlin torques (from
    :func:`draw_instances`) are ``perlin_torques (E, excitation_steps, du)``; ``ValueError``
    for an unknown kind."""
    steps = cfg.excitation_steps if steps is None else steps
    if steps == 0:
        return None
    return make_excitation(cfg.excitation, len(perlin_torques), 0, steps, torques=perlin_torques[:, :steps])


def run_task(task: dict) -> dict:
    """One controller on a chunk of instances: ``task`` = ``cfg``, ``start``, ``controller``,
    ``index (E,)``, ``params (E, P)``, ``state0 (E, ds)``, ``excitation (E, n_exc, du)``; returns
    per-instance ``returns``, ``cadm``, ``strict``, ``mode`` (:mod:`vcnode.evaluate.failure_modes`), ``safe`` and the latency and trace arrays."""
    cfg: ControlEvalConfig = task["cfg"]
    system = get_system(cfg.system)
    params, state0, exc = task["params"], task["state0"], task["excitation"]
    controller = make_controller(task["controller"], params, cfg)
    ep = run_batch(system, params, state0, controller, steps=cfg.steps,
                   excitation=episode_excitation(cfg, exc, prefix_steps(cfg, task["controller"])),
                   history=EXCITATION_STEPS)
    theta, theta_dot = ep.theta, ep.state[..., 1]
    cadm, strict = success_cadm(theta), success_strict(theta, theta_dot)
    ctrl = slice(ep.excitation_steps, cfg.steps)
    keep = task["index"] < TRACE_INSTANCES
    rec = task["index"] < (cfg.rrd_episodes if cfg.rrd else 0)
    return {
        "start": task["start"],
        "controller": task["controller"],
        "index": task["index"],
        "returns": ep.returns,
        "cadm": cadm,
        "strict": strict,
        "mode": episode_modes(theta, cadm, strict, ep.excitation_steps),
        "safe": ep.used_safe_action[:, ctrl].mean(axis=1),
        "model_failures": np.array([getattr(controller, "model_failures", 0)]),
        "budget_cuts": np.array([getattr(controller, "budget_cuts", 0)]),
        "qp_s": ep.qp_s[:, ctrl].ravel(),
        "solve_s": ep.solve_s[:, ctrl].ravel(),
        "identify_per_instance_s": ep.identify_s[ctrl] / len(params),
        "trace_index": task["index"][keep],
        "trace_theta": theta[keep],
        "rec_index": task["index"][rec],
        "rec_state": ep.state[rec],
        "rec_torque": ep.u[rec, :, 0],
        "rec_cost": ep.cost[rec],
    }


def latency_probe(cfg: ControlEvalConfig, params: np.ndarray, state0: np.ndarray, excitation: np.ndarray) -> dict:
    """Single-instance latencies of the learned controller (one episode, ``latency_steps``
    controlled steps, this process). Returns ``{"identify_s", "qp_s"}`` arrays."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in the workers
    controller = make_controller("vcnode", params[:1], cfg)
    steps = cfg.excitation_steps + cfg.latency_steps
    ep = run_batch(get_system(cfg.system), params[:1], state0[:1], controller, steps=steps,
                   excitation=episode_excitation(cfg, excitation[:1]), history=EXCITATION_STEPS)
    torch.set_num_threads(threads)
    ctrl = slice(cfg.excitation_steps, steps)
    return {"identify_s": ep.identify_s[ctrl], "qp_s": ep.qp_s[0, ctrl]}


# ----------------------------------------------------------------------------- main entry
def evaluate_control(cfg: ControlEvalConfig, dist: Any = None) -> dict[str, Any] | None:
    """Run the evaluation described in the module docstring; returns the JSON-safe dict.

    ``dist``: this process's rank in a ``torchrun`` job (``vcnode.train.distributed.Dist``): the
    ranks run every ``world_size``-th task (each with its own ``workers`` pool) and merge the
    outputs; rank 0 alone probes the latency, writes ``png``/``rrd``/``outcomes`` and returns the
    result (the one-process result but for the timings); the other ranks return None."""
    main_rank = dist is None or dist.is_main

    check_selection(cfg.instances, cfg.controllers, CONTROLLERS, cfg.starts, STARTS)
    check_excitation(cfg.excitation)
    if cfg.rrd:
        from vcnode.recording.log_eval import check_eval_path

        check_eval_path(cfg.rrd)  # RecordingError (a ValueError) before any work
    if cfg.outcomes:
        check_writable(cfg.outcomes)  # DatasetError (a ValueError) before any work
    if "vcnode" in cfg.controllers:
        # fail early on a bad option, with the checkpoint's own message, and on a missing calibration
        controller_settings(cfg.controller_options, cfg.system)
    check_prefix(cfg)
    t_start = time.perf_counter()
    system = get_system(cfg.system)
    N = cfg.instances
    params, starts, excitation = draw_instances(system, N, cfg.seed, EXCITATION_STEPS)  # a shorter prefix: their first steps

    tasks = []
    for start in cfg.starts:
        for controller in cfg.controllers:
            for lo in range(0, N, cfg.chunk):
                idx = np.arange(lo, min(N, lo + cfg.chunk))
                tasks.append(dict(cfg=cfg, start=start, controller=controller, index=idx, params=params[idx],
                                  state0=starts[start][idx], excitation=excitation[idx]))
    # the learned controller's tasks are the slowest: hand them out first
    tasks.sort(key=lambda t: t["controller"] != "vcnode")
    if dist is not None and dist.distributed:
        tasks = tasks[dist.rank::dist.world_size]  # this rank's share; merged below
    outputs = run_tasks(run_task, tasks, cfg.workers, cfg.progress and main_rank, "evaluate control")
    if dist is not None and dist.distributed:
        from vcnode.train.distributed import all_gather_objects

        outputs = [o for part in all_gather_objects(dist, outputs, "merging episodes") for o in part]
        if not main_rank:
            return None

    probe = None
    if "vcnode" in cfg.controllers and cfg.latency_steps > 0:
        probe = latency_probe(cfg, params, starts[cfg.starts[0]], excitation)
    wall = time.perf_counter() - t_start

    results: dict[str, dict[str, Any]] = {}
    merged: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for start in cfg.starts:
        results[start] = {}
        for controller in cfg.controllers:
            outs = sorted((o for o in outputs if o["start"] == start and o["controller"] == controller),
                          key=lambda o: o["index"][0])
            m = {k: np.concatenate([o[k] for o in outs]) for k in
                 ("returns", "cadm", "strict", "mode", "safe", "qp_s", "solve_s", "identify_per_instance_s", "trace_index")}
            m["trace_theta"] = np.concatenate([o["trace_theta"] for o in outs]) if outs else np.zeros((0, cfg.steps + 1))
            for k in ("rec_index", "rec_state", "rec_torque", "rec_cost"):
                m[k] = np.concatenate([o[k] for o in outs])
            merged[(start, controller)] = m
            results[start][controller] = {
                "success_cadm": float(m["cadm"].mean()),
                "success_strict": float(m["strict"].mean()),
                "return_mean": float(m["returns"].mean()),
                "return_std": float(m["returns"].std()),
                "safe_action_rate": float(m["safe"].mean()),
                "model_failures": int(sum(int(o["model_failures"].sum()) for o in outs)),
                "budget_cuts": int(sum(int(o["budget_cuts"].sum()) for o in outs)),
                "n": int(len(m["returns"])),
            }
    latency = None
    if "vcnode" in cfg.controllers:
        qp_all = np.concatenate([merged[(s, "vcnode")]["qp_s"] for s in cfg.starts])
        solve_all = np.concatenate([merged[(s, "vcnode")]["solve_s"] for s in cfg.starts])
        idb = np.concatenate([merged[(s, "vcnode")]["identify_per_instance_s"] for s in cfg.starts])
        latency = {
            "identify_single": stats_ms(probe["identify_s"]) if probe else stats_ms(np.array([])),
            "identify_batched_per_instance": stats_ms(idb),
            "qp": stats_ms(qp_all),
            "qp_solve": stats_ms(solve_all),
            "total_single": stats_ms(probe["identify_s"] + probe["qp_s"]) if probe else stats_ms(np.array([])),
        }
    png = None
    if cfg.png:
        png = str(write_figure(cfg.png, merged, cfg))
    per_instance = {key: {k: m[k] for k in ("returns", "cadm", "strict", "mode")} for key, m in merged.items()}
    if cfg.outcomes:
        write_outcomes(cfg.outcomes, params, tuple(system.param_names),
                       {s: starts[s] for s in cfg.starts}, per_instance)
    result = {
        "model": cfg.model,
        "system": cfg.system,
        "instances": N,
        "seed": cfg.seed,
        "steps": cfg.steps,
        "excitation": cfg.excitation,
        "excitation_steps": cfg.excitation_steps,
        "references_from_start": cfg.references_from_start,
        "horizon": cfg.horizon,
        "workers": cfg.workers,
        "wall_time_s": float(wall),
        "params": {
            name: {"mean": float(params[:, i].mean()), "min": float(params[:, i].min()), "max": float(params[:, i].max())}
            for i, name in enumerate(system.param_names)
        },
        "results": results,
        "by_gravity_torque": by_gravity_torque(params, per_instance),
        "failure_modes": {s: {c: mode_fractions(merged[(s, c)]["mode"]) for c in cfg.controllers} for s in cfg.starts},
        "latency_ms": latency,
        "png": png,
        "rrd": cfg.rrd or None,
        "outcomes": cfg.outcomes or None,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        "controller": settings_record(make_controller("vcnode", params[:1], cfg)) if "vcnode" in cfg.controllers else None,
    }
    if cfg.rrd:
        from vcnode.recording.log_eval import record_control_eval

        episodes = {}
        for key, m in merged.items():
            idx = m["rec_index"]  # per-instance arrays are in instance order (chunks sorted above)
            episodes[key] = {"index": idx, "state": m["rec_state"], "torque": m["rec_torque"], "cost": m["rec_cost"],
                             "params": params[idx], "returns": m["returns"][idx], "cadm": m["cadm"][idx],
                             "strict": m["strict"][idx]}
        record_control_eval(cfg.rrd, result, episodes, system.param_names)
    return result


def write_figure(path: str | Path, merged: dict, cfg: ControlEvalConfig) -> Path:
    """Return histograms (one panel per start set, all controllers) and θ(t) traces of the
    first instances (one panel per start set and controller). Writes a PNG; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    nS, nC = len(cfg.starts), len(cfg.controllers)
    fig, axes = plt.subplots(nS, 1 + nC, figsize=(4 * (1 + nC), 3.2 * nS), squeeze=False)
    t = np.arange(cfg.steps + 1) * 0.05
    for r, start in enumerate(cfg.starts):
        ax = axes[r, 0]
        lows = min(float(merged[(start, c)]["returns"].min()) for c in cfg.controllers)
        bins = np.linspace(lows, 0.0, 40)
        for c in cfg.controllers:
            ax.hist(merged[(start, c)]["returns"], bins=bins, alpha=0.5, label=c)
        ax.set_title(f"returns, start '{start}'")
        ax.set_xlabel("return")
        ax.legend(fontsize=7)
        for k, c in enumerate(cfg.controllers):
            ax = axes[r, 1 + k]
            for th in merged[(start, c)]["trace_theta"]:
                th = th.astype(np.float64).copy()
                th[1:][np.abs(np.diff(th)) > np.pi] = np.nan  # no vertical lines at the ±π wrap
                ax.plot(t, th, lw=0.8)
            ax.axvspan(0, cfg.excitation_steps * 0.05, color="0.9")
            ax.set_ylim(-np.pi, np.pi)
            ax.set_title(f"θ(t) {c}, start '{start}'")
            ax.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


__all__ = ["CONTROLLERS", "STARTS", "ControlEvalConfig", "draw_instances", "evaluate_control", "run_task",
           "write_figure"]
