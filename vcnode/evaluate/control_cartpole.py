"""Closed-loop control of the cart-pole: the learned latent MPC against true-dynamics references.

Setup: ``N`` instances with g, m_cart, m_pole, l from :func:`vcnode.data.randomize.sample_params`
(N(nominal, 30 %) truncated to 0.4–1.6×, nominal = Gymnasium's ``CartPole-v1``), seeded by
``seed``; two start sets on the same instances (seed ``seed + 1``): ``swingup`` (hanging down)
and ``balance`` (``CartPole-v1``'s reset states). Episodes of 500 steps of 0.02 s, ±10 N. The
first 30 steps apply the same excitation for every controller
(:class:`vcnode.mpc.cartpole.excitation.CartPoleExcitation`: the family's *nominal* LQR near
upright, sign-only energy pumping elsewhere, seeded Perlin forces on top, seed ``seed + 2``),
so the comparison isolates the controllers. Controllers: ``vcnode`` (the learned latent MPC of
:class:`~vcnode.mpc.cartpole.task.CartPoleSwingUp`, re-identified every step from the last 30
steps), ``ilqr`` (true-dynamics iLQR MPC, horizon 80), ``energy_lqr`` (energy shaping + LQR
catch, true parameters) and ``energy_lqr_nominal`` (the same given only the nominal ones).

Scores (:func:`vcnode.mpc.cartpole.success.score_episodes`): ``swingup`` (pole within 0.2 rad,
|θ̇| < 1 rad/s and the cart inside the track for the last 100 states, never off the track),
``balance`` (within 12° and inside the track at every state: the pole dropped during the
excitation counts), the task's summed cost ``Σ wrap(θ)² + 0.1 x² + 0.01 θ̇² + 0.001 F²`` on the
state before each step, the share off the track and the time until held for good.

JSON keys (``evaluate_cartpole(...)`` returns this dict):

- ``model``, ``system``, ``instances``, ``seed``, ``steps`` (500), ``excitation_steps`` (30),
  ``horizon`` (the latent MPC's, in planning stages of 0.04 s), ``workers``, ``wall_time_s``
- ``params``: per parameter ``{"mean", "min", "max"}``
- ``results``: ``{start: {controller: metrics}}``, ``metrics`` = ``success_swingup``,
  ``success_balance`` (fractions), ``cost_mean``, ``cost_std``, ``left_track`` (fraction),
  ``up_median_s`` (seconds until held for good, median over the episodes held at the end),
  ``safe_action_rate``, ``model_failures``, ``budget_cuts``, ``n``
- ``latency_ms``: the learned controller's per-instance planning time and batched
  identification share, ``{"median", "p95"}`` each
- ``png``, ``outcomes`` (paths or null), ``config``, ``controller`` (the learned controller's
  settings, core and task, or null)
- ``rrd`` (str or null): the Rerun recording written (``rrd``): per start set and controller its
  metrics and the first ``rrd_episodes`` episodes' cart x, θ, force and stage cost
  (:func:`vcnode.recording.log_eval.record_cartpole_control_eval`, paths under ``/eval/control``)
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vcnode.data.excitation import perlin_actions
from vcnode.data.generate import check_writable, write_npz
from vcnode.data.randomize import sample_params
from vcnode.evaluate.pool import cached_predictor, check_selection, run_tasks, stats_ms
from vcnode.mpc.cartpole.energy_lqr import CartPoleEnergyLQR
from vcnode.mpc.cartpole.excitation import CartPoleExcitation
from vcnode.mpc.cartpole.ilqr import CartPoleILQR
from vcnode.mpc.cartpole.success import score_episodes
from vcnode.mpc.cartpole.task import swingup_cost
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.tasks import controller_settings, latent_mpc, settings_record
from vcnode.systems import get_system

CONTROLLERS = ("vcnode", "ilqr", "energy_lqr", "energy_lqr_nominal")
#: start set -> the cart-pole's start mode (:meth:`vcnode.systems.cartpole.CartPole.initial_state`)
STARTS = {"swingup": "swingup", "balance": "gym"}
#: the excitation's Perlin forces stay within ± this (N)
EXCITATION_NOISE = 2.0
TRACE_INSTANCES = 8


@dataclass(frozen=True)
class CartPoleEvalConfig:
    """Settings of one cart-pole control evaluation (saved into the JSON as given)."""

    model: str
    instances: int = 100
    seed: int = 0
    #: simulated system: "cartpole" (batched numpy) or "mujoco-cartpole" (the same equations)
    system: str = "cartpole"
    steps: int = 500
    excitation_steps: int = 30
    #: the latent MPC's horizon in planning stages, each the task's stage_steps (2) control steps:
    #: 25 stages look 1 s ahead (chosen on development instances, docs/experiments/2026-12-22-cartpole.md)
    horizon: int = 25
    controllers: tuple[str, ...] = CONTROLLERS
    starts: tuple[str, ...] = tuple(STARTS)
    workers: int = 2
    chunk: int = 250
    png: str | None = None
    outcomes: str | None = None
    #: Rerun recording of the episodes (.rrd), or None
    rrd: str | None = None
    #: episodes recorded per controller and start set (the first instances)
    rrd_episodes: int = 50
    progress: bool = True
    controller_options: dict = field(default_factory=dict)


def make_controller(name: str, params: np.ndarray, cfg: CartPoleEvalConfig):
    """Controller ``name`` for instances with ``params (E, 4)``."""
    if name == "vcnode":
        return latent_mpc(cached_predictor(cfg.model), cfg.system, settings=cfg.controller_options,
                          horizon=cfg.horizon, history=cfg.excitation_steps)
    if name == "ilqr":
        return CartPoleILQR(params)
    if name == "energy_lqr":
        return CartPoleEnergyLQR(params)
    if name == "energy_lqr_nominal":
        return CartPoleEnergyLQR(get_system(cfg.system).nominal_params(len(params)))
    raise ValueError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")


def draw_instances(system, n: int, seed: int, excitation_steps: int):
    """``params (n, 4)`` (seed ``seed``), start states ``{start: (n, 4)}`` (seed ``seed + 1``)
    and the excitation's Perlin forces ``(n, excitation_steps, 1)`` (seed ``seed + 2``)."""
    params = sample_params(system, n, np.random.default_rng(seed))
    starts = {s: system.initial_state(np.random.default_rng(seed + 1), n, mode) for s, mode in STARTS.items()}
    noise = perlin_actions(np.random.default_rng(seed + 2), n, excitation_steps, [-EXCITATION_NOISE], [EXCITATION_NOISE])
    return params, starts, noise


def run_task(task: dict) -> dict:
    """One controller on a chunk: ``task`` = ``cfg``, ``start``, ``controller``, ``index (E,)``,
    ``params (E, 4)``, ``state0 (E, 4)``, ``noise (E, n_exc, 1)``; per-instance scores back."""
    cfg: CartPoleEvalConfig = task["cfg"]
    controller = make_controller(task["controller"], task["params"], cfg)
    excitation = CartPoleExcitation(len(task["index"]), cfg.excitation_steps, forces=task["noise"])
    ep = run_batch(get_system(cfg.system), task["params"], task["state0"], controller, steps=cfg.steps,
                   excitation=excitation, history=cfg.excitation_steps, cost=swingup_cost)
    score = score_episodes(ep.state, ep.u)
    ctrl = slice(ep.excitation_steps, cfg.steps)
    keep = task["index"] < TRACE_INSTANCES
    rec = task["index"] < (cfg.rrd_episodes if cfg.rrd else 0)
    return {"start": task["start"], "controller": task["controller"], "index": task["index"],
            "cost": score.cost, "swingup": score.swingup, "balance": score.balance, "inside": score.inside,
            "up_s": score.up_s, "safe": ep.used_safe_action[:, ctrl].mean(axis=1),
            "model_failures": int(getattr(controller, "model_failures", 0)),
            "budget_cuts": int(getattr(controller, "budget_cuts", 0)),
            "qp_s": ep.qp_s[:, ctrl].ravel(), "identify_per_instance_s": ep.identify_s[ctrl] / len(task["index"]),
            "trace_index": task["index"][keep], "trace_state": ep.state[keep],
            "rec_index": task["index"][rec], "rec_state": ep.state[rec], "rec_force": ep.u[rec, :, 0],
            "rec_cost": ep.cost[rec]}


def _check(cfg: CartPoleEvalConfig) -> None:
    check_selection(cfg.instances, cfg.controllers, CONTROLLERS, cfg.starts, STARTS)
    if cfg.outcomes:
        check_writable(cfg.outcomes)
    if cfg.rrd:
        from vcnode.recording.log_eval import check_eval_path

        check_eval_path(cfg.rrd)  # RecordingError (a ValueError) before any work
        if cfg.rrd_episodes < 0:
            raise ValueError(f"rrd_episodes must be at least 0, got {cfg.rrd_episodes}")
    if "vcnode" in cfg.controllers:
        controller_settings(cfg.controller_options, cfg.system)
        trained_on = str(getattr(getattr(cached_predictor(cfg.model), "loaded", None), "system", "cartpole"))
        if trained_on.replace("mujoco-", "") != "cartpole":
            raise ValueError(f"model {cfg.model} was trained on {trained_on}, not on the cart-pole")


def evaluate_cartpole(cfg: CartPoleEvalConfig) -> dict[str, Any]:
    """Run the evaluation of the module docstring; returns the JSON-safe dict."""
    _check(cfg)
    t_start = time.perf_counter()
    system = get_system(cfg.system)
    N = cfg.instances
    params, starts, noise = draw_instances(system, N, cfg.seed, cfg.excitation_steps)
    tasks = [dict(cfg=cfg, start=s, controller=c, index=np.arange(lo, min(N, lo + cfg.chunk)))
             for s in cfg.starts for c in cfg.controllers for lo in range(0, N, cfg.chunk)]
    for t in tasks:
        t.update(params=params[t["index"]], state0=starts[t["start"]][t["index"]], noise=noise[t["index"]])
    tasks.sort(key=lambda t: t["controller"] != "vcnode")  # the slowest first
    outputs = run_tasks(run_task, tasks, cfg.workers, cfg.progress, "evaluate cartpole")
    wall = time.perf_counter() - t_start

    merged: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    results: dict[str, dict[str, Any]] = {}
    for s in cfg.starts:
        results[s] = {}
        for c in cfg.controllers:
            outs = sorted((o for o in outputs if o["start"] == s and o["controller"] == c), key=lambda o: o["index"][0])
            m = {k: np.concatenate([o[k] for o in outs]) for k in
                 ("cost", "swingup", "balance", "inside", "up_s", "safe", "qp_s", "identify_per_instance_s",
                  "trace_index", "trace_state", "rec_index", "rec_state", "rec_force", "rec_cost")}
            merged[(s, c)] = m
            up = m["up_s"][np.isfinite(m["up_s"])]
            results[s][c] = {
                "success_swingup": float(m["swingup"].mean()), "success_balance": float(m["balance"].mean()),
                "cost_mean": float(m["cost"].mean()), "cost_std": float(m["cost"].std()),
                "left_track": float(1.0 - m["inside"].mean()),
                "up_median_s": float(np.median(up)) if up.size else None,
                "safe_action_rate": float(m["safe"].mean()),
                "model_failures": sum(o["model_failures"] for o in outs),
                "budget_cuts": sum(o["budget_cuts"] for o in outs), "n": int(len(m["cost"])),
            }
    latency = None
    if "vcnode" in cfg.controllers:
        latency = {"qp": stats_ms(np.concatenate([merged[(s, "vcnode")]["qp_s"] for s in cfg.starts])),
                   "identify_batched_per_instance": stats_ms(np.concatenate(
                       [merged[(s, "vcnode")]["identify_per_instance_s"] for s in cfg.starts]))}
    if cfg.outcomes:
        arrays = {"params": params, "param_names": np.array(system.param_names)}
        arrays.update({f"start_state__{s}": starts[s] for s in cfg.starts})
        for (s, c), m in merged.items():
            for k in ("cost", "swingup", "balance", "inside", "up_s"):
                arrays[f"{s}__{c}__{k}"] = m[k]
        write_npz(cfg.outcomes, arrays)
    result = {
        "model": cfg.model, "system": cfg.system, "instances": N, "seed": cfg.seed, "steps": cfg.steps,
        "excitation_steps": cfg.excitation_steps, "horizon": cfg.horizon, "workers": cfg.workers,
        "wall_time_s": float(wall),
        "params": {n: {"mean": float(params[:, i].mean()), "min": float(params[:, i].min()),
                       "max": float(params[:, i].max())} for i, n in enumerate(system.param_names)},
        "results": results, "latency_ms": latency,
        "png": str(write_figure(cfg.png, merged, cfg)) if cfg.png else None,
        "outcomes": cfg.outcomes or None, "rrd": cfg.rrd or None,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        "controller": settings_record(make_controller("vcnode", params[:1], cfg)) if "vcnode" in cfg.controllers else None,
    }
    if cfg.rrd:
        from vcnode.recording.log_eval import record_cartpole_control_eval

        episodes = {}
        for key, m in merged.items():
            idx = m["rec_index"]  # per-instance arrays are in instance order (chunks sorted above)
            episodes[key] = {"index": idx, "state": m["rec_state"], "force": m["rec_force"], "cost": m["rec_cost"],
                             "params": params[idx], "total_cost": m["cost"][idx], "swingup": m["swingup"][idx],
                             "balance": m["balance"][idx], "inside": m["inside"][idx]}
        record_cartpole_control_eval(cfg.rrd, result, episodes, system.param_names)
    return result


def write_figure(path: str | Path, merged: dict, cfg: CartPoleEvalConfig) -> Path:
    """θ(t) (wrapped, 0 upright) and x(t) of the first instances, one column per controller and
    a row pair per start set; the excitation shaded. Writes a PNG; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    nS, nC = len(cfg.starts), len(cfg.controllers)
    fig, axes = plt.subplots(2 * nS, nC, figsize=(3.6 * nC, 2.6 * 2 * nS), squeeze=False, sharex=True)
    t = np.arange(cfg.steps + 1) * 0.02
    for r, s in enumerate(cfg.starts):
        for k, c in enumerate(cfg.controllers):
            ax_th, ax_x = axes[2 * r, k], axes[2 * r + 1, k]
            for st in merged[(s, c)]["trace_state"]:
                th = np.angle(np.exp(1j * st[:, 2]))
                th[1:][np.abs(np.diff(th)) > np.pi] = np.nan
                ax_th.plot(t, th, lw=0.8)
                ax_x.plot(t, st[:, 0], lw=0.8)
            for ax in (ax_th, ax_x):
                ax.axvspan(0, cfg.excitation_steps * 0.02, color="0.9")
            ax_th.set_ylim(-np.pi, np.pi)
            ax_th.set_title(f"{c}, {s}: θ [rad]", fontsize=9)
            ax_x.axhline(2.4, color="0.5", lw=0.5)
            ax_x.axhline(-2.4, color="0.5", lw=0.5)
            ax_x.set_title(f"{c}, {s}: x [m]", fontsize=9)
            ax_x.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


__all__ = ["CONTROLLERS", "STARTS", "CartPoleEvalConfig", "draw_instances", "evaluate_cartpole", "run_task",
           "write_figure"]
