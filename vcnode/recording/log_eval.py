"""Recordings of the benchmarks (``vcnode-app evaluate control|identify --rrd FILE``).

Small ``log_*`` functions, each taking an explicit :class:`rerun.RecordingStream` and plain
arrays, writing to the ``/eval`` paths of :mod:`vcnode.recording.layout`; two ``record_*``
functions write a whole evaluation into one ``.rrd`` file. Nothing here simulates or
evaluates: the evaluate modules hand over what they computed.

Shapes and units (pendulum): θ in rad (the system's continuous angle), θ̇ in rad/s, τ in
N·m, stage cost as Pendulum-v1 (θ² + 0.1 θ̇² + 0.001 τ², θ wrapped); ``T`` closed-loop steps;
identification windows ``x (W, 61, dx)`` raw observations, predictions ``(W, 30, dx)``.
The cart-pole's episodes (``evaluate control --system cartpole --rrd``): x in m, θ in rad
(continuous, 0 upright), the force in N, the task's stage cost
(``Σ wrap(θ)² + 0.1 x² + 0.01 θ̇² + 0.001 F²``).
"""

from __future__ import annotations

import json
import os
import tempfile
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from vcnode.recording import layout as L
from vcnode.recording.blueprint import build_eval_control_blueprint, build_eval_identify_blueprint
from vcnode.recording.log import log_scalars, log_timelines
from vcnode.recording.session import RecordingError, check_output_path, close_recording

APP_ID = "vcnode-evaluate"


# -- the file ------------------------------------------------------------------------------------
def check_eval_path(path: str | Path) -> Path:
    """Validate the path of a new evaluation recording before any work: a ``.rrd`` file in an
    existing folder that this process can write (probed with a temporary file, so it holds
    for root and read-only file systems too). An existing file is left untouched.
    Raises :class:`~vcnode.recording.session.RecordingError` with one readable line."""
    path = check_output_path(path)
    if path.exists() and not os.access(path, os.W_OK):
        raise RecordingError(f"cannot write {str(path)!r}: permission denied")
    try:
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".vcnode-probe-", suffix=".tmp"):
            pass
    except OSError as exc:
        raise RecordingError(f"cannot write into folder {str(path.parent)!r}: {exc.strerror or exc}") from None
    return path


def _scalar_fields(values: Mapping[str, Any]) -> dict[str, Any]:
    """Entries Rerun stores as one value each: numbers, bools and strings as they are, lists
    of those joined by commas, dicts as JSON; None left out."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        if value is None:
            continue
        if isinstance(value, (bool, int, float, str)):
            out[str(key)] = value
        elif isinstance(value, (list, tuple)) and all(isinstance(v, (bool, int, float, str)) for v in value):
            out[str(key)] = ",".join(str(v) for v in value)
        else:
            out[str(key)] = json.dumps(value, default=str, sort_keys=True)
    return out


def open_eval_recording(path: str | Path, name: str, recording_id: str | None = None,
                        blueprint=None) -> rr.RecordingStream:
    """A new recording streaming into ``path`` (checked by :func:`check_eval_path`), with no
    log_tick/log_time timelines and ``blueprint`` (a ``rerun.blueprint.Blueprint``, see
    :mod:`vcnode.recording.blueprint`) as its default layout, if given; its first entry marks
    ``step`` and ``mpc_step`` at 0 (``/run/timelines``), so the timeline the blueprint opens
    on exists from the start."""
    path = check_eval_path(path)
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id or uuid.uuid4().hex)
    rec.set_log_tick_enabled(False)
    rec.set_log_time_enabled(False)
    try:
        rec.save(path, default_blueprint=blueprint)
    except Exception as exc:  # e.g. permission denied after the check
        raise RecordingError(f"cannot write {str(path)!r}: {exc}") from exc
    log_timelines(rec)  # first: the timeline the blueprint opens on exists from the first entry
    rec.flush(timeout_sec=0.0)
    rec.send_recording_name(name)
    return rec


def log_eval_info(rec: rr.RecordingStream, info_path: str, config_path: str, title: str,
                  config: Mapping[str, Any], table: str) -> None:
    """Static run description: ``config`` field by field (AnyValues at ``config_path``) and a
    Markdown document (title, the config as JSON, the result ``table``) at ``info_path``."""
    rec.log(config_path, rr.AnyValues(**_scalar_fields(config)), static=True)
    text = "\n".join([f"# {title}", "", table, "", "## config", "", "```json",
                      json.dumps(config, indent=2, default=str), "```"])
    rec.log(info_path, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


# -- control -------------------------------------------------------------------------------------
def log_control_episode(rec: rr.RecordingStream, controller: str, start: str, instance: int, states, torques,
                        costs, outcome: Mapping[str, float | int | bool] | None = None) -> None:
    """One closed-loop episode on ``mpc_step``: states (T+1, 2) of (θ rad, θ̇ rad/s) at
    0..T, torques (T,) or (T, 1) N·m and stage costs (T,) at 0..T-1; ``outcome`` (e.g.
    instance parameters, return, success flags) as static values."""
    states, torques, costs = _episode_arrays(states, torques, costs, 2, "an episode", "torques")
    _log_episode(rec, controller, start, instance, dict(zip(L.EPISODE_QUANTITIES, (
        states[:, 0], states[:, 1], torques, costs))), outcome)


def _episode_arrays(states, actions, costs, state_dim: int, what: str, action_name: str):
    """``states (T+1, state_dim)``, ``actions (T,)`` (from (T,) or (T, 1)) and ``costs (T,)`` as
    float64, or ``ValueError`` naming ``what`` and the expected shapes."""
    states = np.asarray(states, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.float64)
    costs = np.asarray(costs, dtype=np.float64)
    if actions.ndim == 2 and actions.shape[1] == 1:
        actions = actions[:, 0]
    T = len(costs)
    if states.shape != (T + 1, state_dim) or costs.shape != (T,) or actions.shape != (T,):
        raise ValueError(f"{what} needs states (T+1, {state_dim}), {action_name} (T,) and costs (T,); got "
                         f"{states.shape}, {actions.shape}, {costs.shape}")
    return states, actions, costs


def _log_episode(rec: rr.RecordingStream, controller: str, start: str, instance: int,
                 series: Mapping[str, np.ndarray], outcome: Mapping[str, float | int | bool] | None) -> None:
    """Each of ``series`` (quantity -> values at steps 0, 1, ...) on ``mpc_step`` under the
    episode's path, and ``outcome`` as static values."""
    for quantity, values in series.items():
        log_scalars(rec, L.eval_episode(controller, start, instance, quantity), L.MPC_STEP, np.arange(len(values)),
                    values)
    if outcome:
        rec.log(L.eval_episode(controller, start, instance, "outcome"), rr.AnyValues(**dict(outcome)), static=True)


def log_control_summary(rec: rr.RecordingStream, controller: str, start: str, metrics: Mapping[str, float | int]) -> None:
    """The metrics of one controller on one start set (success rates, mean/std return, safe-action
    rate, n) as static values."""
    values = {k: (int(v) if k == "n" else float(v)) for k, v in metrics.items()}
    rec.log(L.eval_control_summary(controller, start), rr.AnyValues(**values), static=True)


def control_table(result: Mapping[str, Any]) -> str:
    """Markdown table of ``result["results"]`` (start, controller, success rates, return)."""
    return _results_table(result, [("success cadm", "success_cadm", ".3f"), ("success strict", "success_strict", ".3f"),
                                   ("return mean", "return_mean", ".2f"), ("return std", "return_std", ".2f"),
                                   ("safe", "safe_action_rate", ".3f"), ("n", "n", "")])


def _results_table(result: Mapping[str, Any], columns: Sequence[tuple[str, str, str]]) -> str:
    """Markdown table of ``result["results"]``, a row per start set and controller, then
    ``columns`` as (header, metric key, format spec)."""
    lines = ["| start | controller | " + " | ".join(header for header, _, _ in columns) + " |",
             "| --- | --- | " + " | ".join("---:" for _ in columns) + " |"]
    for start, per in result["results"].items():
        for name, m in per.items():
            lines.append(f"| {start} | {name} | " + " | ".join(format(m[key], spec) for _, key, spec in columns) + " |")
    return "\n".join(lines)


def record_control_eval(path: str | Path, result: Mapping[str, Any],
                        episodes: Mapping[tuple[str, str], Mapping[str, np.ndarray]],
                        param_names: Sequence[str] = ("g", "m", "l")) -> Path:
    """Write a control evaluation to ``path``: the config and summary table (static), each
    set's metrics, and every episode handed over. ``episodes[(start, controller)]`` holds
    ``index (E,)`` instance indices, ``state (E, T+1, 2)``, ``torque (E, T)``, ``cost (E, T)``,
    ``params (E, P)``, ``returns (E,)``, ``cadm (E,)``, ``strict (E,)`` (success flags; stored in
    each episode's ``outcome`` as ``return``, ``cadm``, ``strict``, ``instance`` and the
    parameters: Rerun keeps one type per value name, so not as ``success_*``). Returns the path."""
    def log_one(rec: rr.RecordingStream, controller: str, start: str, ep: Mapping[str, np.ndarray], j: int,
                outcome: dict[str, float | int | bool]) -> None:
        outcome.update({"return": float(ep["returns"][j]), "cadm": bool(ep["cadm"][j]),
                        "strict": bool(ep["strict"][j])})
        log_control_episode(rec, controller, start, int(outcome["instance"]), ep["state"][j], ep["torque"][j],
                            ep["cost"][j], outcome)

    return _record_control(path, result, episodes, param_names, name="evaluate control",
                           title="vcnode-app evaluate control", blueprint=build_eval_control_blueprint,
                           table=control_table, log_episode=log_one)


def _record_control(path: str | Path, result: Mapping[str, Any],
                    episodes: Mapping[tuple[str, str], Mapping[str, np.ndarray]], param_names: Sequence[str], *,
                    name: str, title: str, blueprint, table, log_episode) -> Path:
    """What both control recordings do: open ``path`` with ``blueprint(starts, controllers,
    recorded instances)``, log the config with ``table(result)`` under ``title``, each set's
    metrics (None left out), and for the j-th episode of ``episodes[(start, controller)]``
    ``log_episode(rec, controller, start, ep, j, outcome)``, ``outcome`` holding ``instance`` and
    the instance's parameters named ``param_names``. Returns the path."""
    path = check_eval_path(path)
    starts = list(result["results"])
    controllers = list(dict.fromkeys(c for per in result["results"].values() for c in per))
    recorded = sorted({int(i) for ep in episodes.values() for i in np.asarray(ep["index"])})
    rec = open_eval_recording(path, f"{name} {Path(str(result.get('model', ''))).name}",
                              blueprint=blueprint(starts, controllers, recorded))
    try:
        log_eval_info(rec, L.EVAL_CONTROL_INFO, L.EVAL_CONTROL_CONFIG, title,
                      {**result.get("config", {}), "wall_time_s": result.get("wall_time_s")}, table(result))
        for start, per in result["results"].items():
            for controller, metrics in per.items():
                log_control_summary(rec, controller, start, {k: v for k, v in metrics.items() if v is not None})
                ep = episodes.get((start, controller))
                for j, instance in enumerate(np.asarray([] if ep is None else ep["index"], dtype=np.int64)):
                    outcome: dict[str, float | int | bool] = {"instance": int(instance)}
                    outcome.update({n: float(v) for n, v in zip(param_names, ep["params"][j])})
                    log_episode(rec, controller, start, ep, j, outcome)
    finally:
        close_recording(rec)
    return path


# -- control of the cart-pole ----------------------------------------------------------------------
#: what each recorded cart-pole episode holds (under :func:`vcnode.recording.layout.eval_episode`):
#: the cart's x (m), the pole's θ (rad, continuous, 0 upright), the force (N) and the stage cost
CARTPOLE_EPISODE_QUANTITIES = ("x", "theta", "force", "cost")


def log_cartpole_control_episode(rec: rr.RecordingStream, controller: str, start: str, instance: int, states,
                                 forces, costs, outcome: Mapping[str, float | int | bool] | None = None) -> None:
    """One closed-loop cart-pole episode on ``mpc_step``: states (T+1, 4) of (x m, ẋ m/s, θ rad,
    θ̇ rad/s) at 0..T (x and θ logged), forces (T,) or (T, 1) N and stage costs (T,) at 0..T-1;
    ``outcome`` (instance parameters, total cost, success flags) as static values."""
    states, forces, costs = _episode_arrays(states, forces, costs, 4, "a cart-pole episode", "forces")
    _log_episode(rec, controller, start, instance, dict(zip(CARTPOLE_EPISODE_QUANTITIES, (
        states[:, 0], states[:, 2], forces, costs))), outcome)


def cartpole_control_table(result: Mapping[str, Any]) -> str:
    """Markdown table of a cart-pole ``result["results"]`` (start, controller, success rates, cost)."""
    return _results_table(result, [("swing-up", "success_swingup", ".3f"), ("balance", "success_balance", ".3f"),
                                   ("cost mean", "cost_mean", ".1f"), ("cost std", "cost_std", ".1f"),
                                   ("off track", "left_track", ".3f"), ("safe", "safe_action_rate", ".3f"),
                                   ("n", "n", "")])


def build_eval_cartpole_blueprint(starts: Sequence[str], controllers: Sequence[str],
                                  instances: Sequence[int]) -> Any:
    """Layout of an ``evaluate control --system cartpole --rrd`` file, as the pendulum's
    (:func:`vcnode.recording.blueprint.build_eval_control_blueprint`): the config and result
    table on the left; on the right one tab per start set with, per controller, θ (rad) and the
    cart's x (m) of the recorded episodes over ``mpc_step``."""
    import rerun.blueprint as rrb

    from vcnode.recording.blueprint import _eval_layout

    tabs = []
    for start in starts:
        views = [
            rrb.TimeSeriesView(name=f"{controller}: {label}", origin=L.eval_control_set(controller, start),
                               contents=[L.eval_episode(controller, start, int(i), quantity) for i in instances],
                               plot_legend=rrb.PlotLegend(visible=False))
            for controller in controllers
            for quantity, label in (("theta", "θ (rad, not wrapped: upright at multiples of 2π)"),
                                    ("x", "cart x (m)"))
        ]
        tabs.append(rrb.Vertical(*views, name=f"{start} starts"))
    return _eval_layout("Evaluation", L.EVAL_CONTROL_INFO, tabs, L.MPC_STEP)


def record_cartpole_control_eval(path: str | Path, result: Mapping[str, Any],
                                 episodes: Mapping[tuple[str, str], Mapping[str, np.ndarray]],
                                 param_names: Sequence[str] = ("g", "m_cart", "m_pole", "l")) -> Path:
    """Write a cart-pole control evaluation to ``path``: the config and summary table (static),
    each set's metrics, and every episode handed over. ``episodes[(start, controller)]`` holds
    ``index (E,)`` instance indices, ``state (E, T+1, 4)``, ``force (E, T)``, ``cost (E, T)``,
    ``params (E, 4)``, ``total_cost (E,)``, ``swingup (E,)``, ``balance (E,)``, ``inside (E,)``
    (stored in each episode's ``outcome`` with ``instance`` and the parameters). Returns the path."""
    def log_one(rec: rr.RecordingStream, controller: str, start: str, ep: Mapping[str, np.ndarray], j: int,
                outcome: dict[str, float | int | bool]) -> None:
        outcome["total_cost"] = float(ep["total_cost"][j])
        outcome.update({k: bool(ep[k][j]) for k in ("swingup", "balance", "inside")})
        log_cartpole_control_episode(rec, controller, start, int(outcome["instance"]), ep["state"][j], ep["force"][j],
                                     ep["cost"][j], outcome)

    return _record_control(path, result, episodes, param_names, name="evaluate control cartpole",
                           title="vcnode-app evaluate control --system cartpole",
                           blueprint=build_eval_cartpole_blueprint, table=cartpole_control_table, log_episode=log_one)


# -- identification ----------------------------------------------------------------------------
def log_identify_window(rec: rr.RecordingStream, window: int, features: Sequence[str], truth,
                        predictions: Mapping[str, np.ndarray], params: Mapping[str, float] | None = None,
                        context: int = 30) -> None:
    """One held-out window on ``step``: the true observations ``truth (61, dx)`` at 0..60 and
    each model's prediction ``(30, dx)`` at ``context+1 ..``, one series per feature; with
    ``cos_theta``/``sin_theta`` features also ``theta`` (rad; predictions unwrapped and shifted
    by 2πk to start nearest the true θ at ``context``). ``params``: true parameters (static)."""
    truth = np.asarray(truth, dtype=np.float64)
    features = list(features)
    if truth.ndim != 2 or truth.shape[1] != len(features):
        raise ValueError(f"window truth must be (T, {len(features)}) for features {features}, got {truth.shape}")
    pendulum = "cos_theta" in features and "sin_theta" in features
    series = {f: truth[:, i] for i, f in enumerate(features)}
    if pendulum:
        c, s = features.index("cos_theta"), features.index("sin_theta")
        series["theta"] = np.unwrap(np.arctan2(truth[:, s], truth[:, c]))
    for feature, values in series.items():
        log_scalars(rec, L.eval_window_truth(window, feature), L.STEP, np.arange(len(values)), values)
    for model, pred in predictions.items():
        pred = np.asarray(pred, dtype=np.float64)
        if pred.ndim != 2 or pred.shape[1] != len(features):
            raise ValueError(f"prediction of {model} must be (H, {len(features)}), got {pred.shape}")
        steps = np.arange(context + 1, context + 1 + len(pred))
        out = {f: pred[:, i] for i, f in enumerate(features)}
        if pendulum:
            theta = np.unwrap(np.arctan2(pred[:, s], pred[:, c]))
            anchor = series["theta"][context]
            out["theta"] = theta + 2 * np.pi * np.round((anchor - theta[0]) / (2 * np.pi))
        for feature, values in out.items():
            log_scalars(rec, L.eval_window_prediction(window, feature, model), L.STEP, steps, values)
    if params:
        rec.log(L.eval_window_params(window), rr.AnyValues(**{k: float(v) for k, v in params.items()}), static=True)


def log_identify_rmse(rec: rr.RecordingStream, result: Mapping[str, Any]) -> None:
    """The RMSE table (static): ``/eval/identify/rmse`` model -> RMSE (and ``hold``), and per
    model its kind, path, overall RMSE, RMSE per feature and per predicted step, and the same
    one step ahead (``one_step_*``, where the model has it)."""
    rec.log(L.EVAL_IDENTIFY_RMSE, rr.AnyValues(**{name: float(v) for name, v in result["rmse"].items()}), static=True)
    for name, m in result["models"].items():
        values: dict[str, Any] = {"kind": str(m["kind"]), "path": str(m["path"]), "rmse": float(m["rmse"]),
                                  "rmse_per_step": np.asarray(m["rmse_per_step"], dtype=np.float64)}
        values.update({f"rmse_{f}": float(v) for f, v in m["rmse_per_feature"].items()})
        one = m.get("one_step")
        if one:
            values.update({"one_step_rmse": float(one["rmse"]),
                           "one_step_rmse_per_step": np.asarray(one["rmse_per_step"], dtype=np.float64)})
        rec.log(L.eval_identify_model(name), rr.AnyValues(**values), static=True)


def identify_table(result: Mapping[str, Any]) -> str:
    """Markdown table of the RMSE per model (and the hold prediction)."""
    def cell(v):
        return "-" if v is None else f"{v:.5f}"

    lines = ["| model | kind | RMSE, 30 steps | RMSE, one step |", "| --- | --- | ---: | ---: |"]
    for name, m in {**result["models"], **result.get("physics", {})}.items():
        one = m.get("one_step")
        lines.append(f"| {name} | {m.get('kind', 'physics')} | {cell(m['rmse'])} | {cell(one and one['rmse'])} |")
    lines.append(f"| hold | - | {cell(result['hold_rmse'])} | {cell(result.get('rmse_one_step', {}).get('hold'))} |")
    return "\n".join(lines)


def record_identify_eval(path: str | Path, result: Mapping[str, Any], windows_x, predictions: Mapping[str, Any],
                         params=None, param_names: Sequence[str] = ()) -> Path:
    """Write an identification benchmark to ``path``: config and RMSE tables (static) and the
    windows handed over, ``windows_x (W, 61, dx)`` raw observations with each model's raw
    predictions ``predictions[name] (W, 30, dx)`` of ``x[31:61]``; ``params (W, P)`` the true
    parameters named ``param_names``. Returns the path."""
    path = check_eval_path(path)
    rec = open_eval_recording(path, f"evaluate identify {Path(str(result.get('model', ''))).name}",
                              blueprint=build_eval_identify_blueprint(len(windows_x), result["features"]))
    try:
        config = {k: v for k, v in result.items() if k not in ("models", "rmse", "rmse_one_step", "physics", "data")}
        config["data"] = result.get("data")
        log_eval_info(rec, L.EVAL_IDENTIFY_INFO, L.EVAL_IDENTIFY_CONFIG, "vcnode-app evaluate identify", config,
                      identify_table(result))
        log_identify_rmse(rec, result)
        windows_x = np.asarray(windows_x, dtype=np.float64)
        context = int(result.get("context", 30))
        for w in range(len(windows_x)):
            named = None
            if params is not None and len(param_names):
                named = {n: float(v) for n, v in zip(param_names, np.asarray(params)[w])}
            log_identify_window(rec, w, result["features"], windows_x[w],
                                {name: np.asarray(p)[w] for name, p in predictions.items()}, named, context)
    finally:
        close_recording(rec)
    return path


__all__ = ["APP_ID", "CARTPOLE_EPISODE_QUANTITIES", "build_eval_cartpole_blueprint", "cartpole_control_table",
           "check_eval_path", "control_table", "identify_table", "log_cartpole_control_episode", "log_control_episode",
           "log_control_summary", "log_eval_info", "log_identify_rmse", "log_identify_window", "open_eval_recording",
           "record_cartpole_control_eval", "record_control_eval", "record_identify_eval"]
