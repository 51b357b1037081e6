"""The swing-up's plots: θ from upright of the closed loop with the whole plan and a "now"
line, the torques, the costs, each beside the true-dynamics reference up to the same step
(uPlot data, series, scales and axes; the legends as HTML)."""

from __future__ import annotations

import math

import numpy as np

from app import plot_style as S
from app.scenario import DEFAULT_EXCITATION_STEPS, MPC_STEPS, MPCProgress, MPCResult
from app.views.cost_plot import running_cost_plot
from app.views.labels import REFERENCE_LABEL
from app.views.lines import MPC_PIECES, PIECES, TWO_PI, merge, now_line, pieces, pieces_series, wrap_upright


def empty_progress(steps: int = MPC_STEPS, excitation_steps: int = DEFAULT_EXCITATION_STEPS) -> MPCProgress:
    """The swing-up before its first step: the rod hanging down at rest."""
    return MPCProgress(k=0, steps=steps, dt=0.05, excitation_steps=excitation_steps, states=np.array([[np.pi, 0.0]]),
                       torques=np.zeros((0, 1)), costs=np.zeros(0), plan_theta=None, plan_torque=None,
                       solve_s=float("nan"), elapsed_s=0.0)


def mpc_progress(r: MPCResult, k: int) -> MPCProgress:
    """A finished episode seen after ``k`` steps (for replaying it like a stream)."""
    T = len(r.torques)
    k = int(min(max(k, 0), T))
    plan_at = k - 1
    plan = r.plans_theta[plan_at] if 0 <= plan_at < T else None
    has_plan = plan is not None and bool(np.all(np.isfinite(plan)))
    return MPCProgress(k=k, steps=T, dt=r.dt, excitation_steps=r.excitation_steps, states=r.states[: k + 1],
                       torques=r.torques[:k], costs=r.costs[:k], plan_theta=plan if has_plan else None,
                       plan_torque=r.plans_torque[plan_at] if has_plan else None,
                       solve_s=float(r.solve_times[plan_at]) if 0 <= plan_at < T else float("nan"),
                       elapsed_s=float("nan"), reference=r.reference,
                       posterior_width=np.asarray(r.posterior_width)[:k] if len(r.posterior_width) else None,
                       posterior_window=np.asarray(r.posterior_window)[:k] if len(r.posterior_window) else None)


def reference_upto(p: MPCProgress) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The reference's (t (n+1,) s, θ (n+1,) rad, torques (n,) N·m) from the end of the
    excitation up to step ``p.k`` (the two swing-ups advance together); None without one."""
    ref = p.reference
    if ref is None or len(ref.torques) == 0:
        return None
    n_exc = p.excitation_steps
    k = min(p.k, len(ref.torques))
    if k <= n_exc:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    t = np.arange(n_exc, k + 1) * p.dt
    return t, np.asarray(ref.states[n_exc:k + 1, 0], dtype=np.float64), \
        np.asarray(ref.torques[n_exc:k], dtype=np.float64).reshape(-1)


def _mpc_x_range(p: MPCProgress, horizon: int) -> list[float]:
    return [0.0, float((p.steps + horizon) * p.dt)]


def mpc_plot(p: MPCProgress, horizon: int, scale: float = 1.0, stale: bool = False) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """The closed loop so far: θ from upright in [-π, π) rad (0 = the goal), the excitation
    steps in the window's colour, then the controlled steps (each cut where it wraps into
    :data:`PIECES` / :data:`MPC_PIECES` series); the same pendulum swung up with the true
    dynamics (:data:`REFERENCE_LABEL`, dashed black, up to the same step) when ``p`` carries
    it; the whole 24-step plan made at the last step (dashed) and a "now" line.
    Series: x, plan, now, excitation pieces, reference pieces, closed-loop pieces.
    Returns ``(data, series, scales, axes)``."""
    k, n_exc = p.k, p.excitation_steps
    t = np.arange(k + 1) * p.dt
    theta = np.asarray(p.states[:, 0], dtype=np.float64)
    cut = min(n_exc, k) + 1
    exc = pieces(t[:cut], wrap_upright(theta[:cut]), PIECES)
    if k >= n_exc:
        ctrl = pieces(t[cut - 1:], wrap_upright(theta[cut - 1:]), MPC_PIECES)
    else:
        ctrl = pieces(np.zeros(0), np.zeros(0), MPC_PIECES)
    if p.plan_theta is not None:
        plan_t = (k - 1 + np.arange(len(p.plan_theta))) * p.dt
        start = float(np.mod(p.plan_theta[0] + math.pi, TWO_PI) - math.pi)
        plan = (plan_t, start + (np.asarray(p.plan_theta) - p.plan_theta[0]))
    else:
        plan = (np.zeros(0), np.zeros(0))
    ref = reference_upto(p)
    if ref is not None and len(ref[0]):
        reference = pieces(ref[0], wrap_upright(ref[1]), MPC_PIECES)
    else:
        reference = pieces(np.zeros(0), np.zeros(0), MPC_PIECES)
    data = merge([plan, now_line(k * p.dt, -math.pi, math.pi), *exc, *reference, *ctrl])
    series = ({"label": "t (s)"},
              S.line("plan, 24 steps", "plan", scale, 2.5, stale, dash=[7, 4]),
              S.line("now", "now", scale, 1.5, False, dash=[4, 4]),
              *pieces_series(PIECES, S.line("excitation", "window", scale, 2.5, stale)),
              # every piece labelled: a reader of the chart finds the whole curve by its label
              *[S.line(REFERENCE_LABEL, "reference", scale, 1.5, stale, dash=[9, 4]) for _ in range(MPC_PIECES)],
              *pieces_series(MPC_PIECES, S.line("closed loop (true)", "truth", scale, 2.5, stale)))
    scales = {"x": {"time": False, "range": _mpc_x_range(p, horizon)}, "y": {"range": [-3.3, 3.3]}}
    return data, series, scales, S.axes("time t (s)", "θ (rad)", scale, y_ticks=S.PI_TICKS_UPRIGHT)


def mpc_legend(scale: float = 1.0) -> str:
    """The legend of :func:`mpc_plot` (HTML)."""
    return S.legend_html([("excitation", "window", "line"), ("learned MPC (true pendulum)", "truth", "line"),
                          (REFERENCE_LABEL, "reference", "dash"), ("plan, 24 steps", "plan", "dash"),
                          ("now", "now", "dash")], scale, note="θ from upright, 0 = up (the goal)")


def mpc_torque_legend(scale: float = 1.0) -> str:
    """The legend of :func:`mpc_torque_plot` (HTML)."""
    return S.legend_html([("applied", "torque", "line"), ("planned", "plan", "dash"),
                          (REFERENCE_LABEL, "reference", "dash")], scale, note="torque u (N·m)")


def cost_legend(scale: float = 1.0) -> str:
    """The legend of :func:`cost_plot` (HTML)."""
    return S.legend_html([("stage cost (left)", "torque", "line"), ("running cost (right)", "truth", "line"),
                          (f"running cost, {REFERENCE_LABEL}", "reference", "dash")], scale)


def mpc_torque_plot(p: MPCProgress, horizon: int, scale: float = 1.0, stale: bool = False) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """Torques (N·m) applied so far, the planned ones (dashed) and the reference's, on the MPC's time axis."""
    k = p.k
    applied = (np.arange(k) * p.dt, np.asarray(p.torques).reshape(-1))
    if p.plan_torque is not None:
        planned = ((k - 1 + np.arange(len(p.plan_torque))) * p.dt, np.asarray(p.plan_torque).reshape(-1))
    else:
        planned = (np.zeros(0), np.zeros(0))
    ref = reference_upto(p)
    reference = (ref[0][:-1], ref[2]) if ref is not None and len(ref[0]) else (np.zeros(0), np.zeros(0))
    data = merge([applied, planned, now_line(k * p.dt, -2.0, 2.0), reference])
    series = ({"label": "t (s)"}, S.line("u applied", "torque", scale, 1.5, stale),
              S.line("u planned", "plan", scale, 1.5, stale, dash=[5, 3]), S.line("", "now", scale, 1.5, dash=[4, 4]),
              S.line(f"u, {REFERENCE_LABEL}", "reference", scale, 1.0, stale, dash=[6, 3]))
    scales = {"x": {"time": False, "range": _mpc_x_range(p, horizon)}, "y": {"range": [-2.2, 2.2]}}
    return data, series, scales, S.axes("time t (s)", "N·m", scale, strip=True)


def cost_plot(p: MPCProgress, horizon: int, scale: float = 1.0) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """Stage cost (left axis) and running cost (right axis, its own scale) so far, and the
    reference's running cost up to the same step."""
    return running_cost_plot(p, _mpc_x_range(p, horizon), REFERENCE_LABEL, "stage cost", scale)
