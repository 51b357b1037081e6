"""The cart-pole swing-up's plots: θ from upright and the cart's x of the closed loop with the
whole plan and a "now" line, the forces, the costs, each beside the true-dynamics reference up to
the same step (uPlot data, series, scales and axes; the legends as HTML)."""

from __future__ import annotations

import math

import numpy as np

from app import plot_style as S
from app.scenario.cartpole_closed_loop import CARTPOLE_EXCITATION_STEPS, CARTPOLE_MPC_STEPS
from app.scenario.cartpole_common import CARTPOLE_DT, FORCE_LIMIT
from app.scenario.cartpole_swing_up import CartPoleMPCProgress, CartPoleMPCResult
from app.views.cartpole_identify import TRACK
from app.views.cartpole_text import REFERENCE_LABEL
from app.views.cost_plot import running_cost_plot
from app.views.lines import MPC_PIECES, PIECES, TWO_PI, merge, now_line, pieces, pieces_series, wrap_upright

#: axis titles (short: a low plot has little room for its y title)
MPC_THETA_AXIS, MPC_X_AXIS, MPC_FORCE_AXIS = "θ (rad)", "x (m)", "F (N)"
#: the swing-up's closed loop is cut into this many pieces where θ wraps (500 steps)
CARTPOLE_PIECES = MPC_PIECES + 4


def empty_cartpole_progress(steps: int = CARTPOLE_MPC_STEPS, plan_dt: float = 2 * CARTPOLE_DT) -> CartPoleMPCProgress:
    """The swing-up before its first step: the pole hanging down at rest at the centre."""
    return CartPoleMPCProgress(k=0, steps=steps, dt=CARTPOLE_DT, plan_dt=plan_dt,
                               excitation_steps=CARTPOLE_EXCITATION_STEPS, states=np.array([[0.0, 0.0, np.pi, 0.0]]),
                               forces=np.zeros((0, 1)), costs=np.zeros(0), plan_x=None, plan_theta=None,
                               plan_force=None, solve_s=float("nan"), elapsed_s=0.0)


def cartpole_progress(r: CartPoleMPCResult, k: int) -> CartPoleMPCProgress:
    """A finished episode seen after ``k`` steps (to replay it like a stream)."""
    T = len(r.forces)
    k = int(min(max(k, 0), T))
    at = k - 1
    has = 0 <= at < T and bool(np.all(np.isfinite(r.plans_theta[at])))
    return CartPoleMPCProgress(k=k, steps=T, dt=r.dt, plan_dt=r.plan_dt, excitation_steps=r.excitation_steps,
                               states=r.states[: k + 1], forces=r.forces[:k], costs=r.costs[:k],
                               plan_x=r.plans_x[at] if has else None, plan_theta=r.plans_theta[at] if has else None,
                               plan_force=r.plans_force[at] if has else None,
                               solve_s=float(r.solve_times[at]) if 0 <= at < T else float("nan"), elapsed_s=float("nan"),
                               reference=r.reference)


def _x_range(p: CartPoleMPCProgress, horizon: int) -> list[float]:
    return [0.0, float(p.steps * p.dt + horizon * p.plan_dt)]


def _reference(p: CartPoleMPCProgress) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The reference's (t (n+1,) s, states (n+1, 4), forces (n,) N) up to step ``p.k``; None without one."""
    ref = p.reference
    if ref is None or len(ref.forces) == 0:
        return None
    k = min(p.k, len(ref.forces))
    return np.arange(k + 1) * p.dt, np.asarray(ref.states[:k + 1], dtype=np.float64), \
        np.asarray(ref.forces[:k], dtype=np.float64).reshape(-1)


def _plan_times(p: CartPoleMPCProgress, n: int) -> np.ndarray:
    return (p.k - 1) * p.dt + np.arange(n) * p.plan_dt


def cartpole_theta_plot(p: CartPoleMPCProgress, horizon: int, scale: float = 1.0, stale: bool = False) -> tuple:
    """θ from upright in [-π, π) rad (0 = the goal): the excitation, the reference (dashed
    black) up to the same step, the controlled steps, the plan made at the last step (dashed)
    and a "now" line. Series: x, plan, now, excitation pieces, reference pieces, closed-loop
    pieces. Returns ``(data, series, scales, axes)``."""
    k, n_exc = p.k, p.excitation_steps
    t = np.arange(k + 1) * p.dt
    theta = np.asarray(p.states[:, 2], dtype=np.float64)
    cut = min(n_exc, k) + 1
    exc = pieces(t[:cut], wrap_upright(theta[:cut]), PIECES)
    ctrl = pieces(t[cut - 1:], wrap_upright(theta[cut - 1:]), CARTPOLE_PIECES) if k >= n_exc else \
        pieces(np.zeros(0), np.zeros(0), CARTPOLE_PIECES)
    if p.plan_theta is not None:
        start = float(np.mod(p.plan_theta[0] + math.pi, TWO_PI) - math.pi)
        plan = (_plan_times(p, len(p.plan_theta)), start + (np.asarray(p.plan_theta) - p.plan_theta[0]))
    else:
        plan = (np.zeros(0), np.zeros(0))
    ref = _reference(p)
    reference = pieces(ref[0], wrap_upright(ref[1][:, 2]), CARTPOLE_PIECES) if ref is not None else \
        pieces(np.zeros(0), np.zeros(0), CARTPOLE_PIECES)
    data = merge([plan, now_line(k * p.dt, -math.pi, math.pi), *exc, *reference, *ctrl])
    series = ({"label": "t (s)"}, S.line(f"plan, {horizon} stages", "plan", scale, 2.5, stale, dash=[7, 4]),
              S.line("now", "now", scale, 1.5, False, dash=[4, 4]),
              *pieces_series(PIECES, S.line("excitation", "window", scale, 2.5, stale)),
              *[S.line(REFERENCE_LABEL, "reference", scale, 1.5, stale, dash=[9, 4]) for _ in range(CARTPOLE_PIECES)],
              *pieces_series(CARTPOLE_PIECES, S.line("closed loop (true)", "truth", scale, 2.5, stale)))
    scales = {"x": {"time": False, "range": _x_range(p, horizon)}, "y": {"range": [-3.3, 3.3]}}
    return data, series, scales, S.axes("", MPC_THETA_AXIS, scale, y_ticks=S.PI_TICKS_UPRIGHT)


def cartpole_x_plot(p: CartPoleMPCProgress, horizon: int, scale: float = 1.0, stale: bool = False) -> tuple:
    """The cart's x (m) so far, its plan (dashed), the reference's and the track's ends (±2.4 m).
    Series: x, track +, track −, plan, now, reference, closed loop. Returns ``(data, series, scales, axes)``."""
    k = p.k
    t = np.arange(k + 1) * p.dt
    lo_t, hi_t = _x_range(p, horizon)
    plan = (_plan_times(p, len(p.plan_x)), np.asarray(p.plan_x)) if p.plan_x is not None else (np.zeros(0), np.zeros(0))
    ref = _reference(p)
    reference = (ref[0], ref[1][:, 0]) if ref is not None else (np.zeros(0), np.zeros(0))
    track = np.array([lo_t, hi_t])
    data = merge([(track, np.full(2, TRACK)), (track, np.full(2, -TRACK)), plan, now_line(k * p.dt, -3.0, 3.0),
                  reference, (t, np.asarray(p.states[:, 0], dtype=np.float64))])
    series = ({"label": "t (s)"}, S.line("track end", "circle", scale, 1.0, dash=[2, 3]),
              S.line("", "circle", scale, 1.0, dash=[2, 3]),
              S.line(f"x plan, {horizon} stages", "plan", scale, 2.0, stale, dash=[7, 4]),
              S.line("", "now", scale, 1.5, False, dash=[4, 4]),
              S.line(f"x, {REFERENCE_LABEL}", "reference", scale, 1.5, stale, dash=[9, 4]),
              S.line("x closed loop (true)", "truth", scale, 2.0, stale))
    scales = {"x": {"time": False, "range": [lo_t, hi_t]}, "y": {"range": [-3.0, 3.0]}}
    return data, series, scales, S.axes("", MPC_X_AXIS, scale)


def cartpole_force_plot(p: CartPoleMPCProgress, horizon: int, scale: float = 1.0, stale: bool = False) -> tuple:
    """Forces (N) applied so far, the planned ones (dashed, each held for a stage) and the reference's."""
    k = p.k
    applied = (np.arange(k) * p.dt, np.asarray(p.forces).reshape(-1))
    if p.plan_force is not None:
        planned = (_plan_times(p, len(p.plan_force)), np.asarray(p.plan_force).reshape(-1))
    else:
        planned = (np.zeros(0), np.zeros(0))
    ref = _reference(p)
    reference = (ref[0][:-1], ref[2]) if ref is not None else (np.zeros(0), np.zeros(0))
    data = merge([applied, planned, now_line(k * p.dt, -FORCE_LIMIT, FORCE_LIMIT), reference])
    series = ({"label": "t (s)"}, S.line("F applied", "torque", scale, 1.5, stale),
              S.line("F planned", "plan", scale, 1.5, stale, dash=[5, 3]), S.line("", "now", scale, 1.5, dash=[4, 4]),
              S.line(f"F, {REFERENCE_LABEL}", "reference", scale, 1.0, stale, dash=[6, 3]))
    scales = {"x": {"time": False, "range": _x_range(p, horizon)},
              "y": {"range": [-1.1 * FORCE_LIMIT, 1.1 * FORCE_LIMIT]}}
    return data, series, scales, S.axes("time t (s)", MPC_FORCE_AXIS, scale, strip=True)


def cartpole_cost_plot(p: CartPoleMPCProgress, horizon: int, scale: float = 1.0) -> tuple:
    """Stage cost (left) and running cost (right axis), and the reference's running cost."""
    return running_cost_plot(p, _x_range(p, horizon), REFERENCE_LABEL, "task cost", scale)


def cartpole_mpc_legend(scale: float = 1.0) -> str:
    """The legend of the θ and x plots (HTML)."""
    return S.legend_html([("excitation", "window", "line"), ("learned MPC (true cart-pole)", "truth", "line"),
                          (REFERENCE_LABEL, "reference", "dash"), ("plan (decoded)", "plan", "dash"),
                          ("now", "now", "dash")], scale, note="θ from upright, 0 = up (the goal); x: ±2.4 m track")


def cartpole_force_legend(scale: float = 1.0) -> str:
    return S.legend_html([("applied", "torque", "line"), ("planned", "plan", "dash"),
                          (REFERENCE_LABEL, "reference", "dash")], scale, note="force F (N)")


def cartpole_cost_legend(scale: float = 1.0) -> str:
    return S.legend_html([("stage cost (left)", "torque", "line"), ("running cost (right)", "truth", "line"),
                          (f"running cost, {REFERENCE_LABEL}", "reference", "dash")], scale,
                         note="wrap(θ)² + 0.1 x² + 0.01 θ̇² + 0.001 F²")
