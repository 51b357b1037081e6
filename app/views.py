"""Pure functions from scenario results to what the explorer draws (no viser objects here).

Plots are uPlot data tuples ``(x, y1, y2, …)`` of 1-D float arrays plus their series
configuration; the scene is described by rod angles and tip paths in metres. Keeping this
apart from :mod:`app.explorer` makes every number on screen testable without a browser.

Coordinates of the 3D scene: z up, the rod swings in the x-z plane about the +y hinge axis,
θ = 0 upright, the tip of a rod of length l at ``(l sin θ, 0, l cos θ)`` (as MuJoCo's model).
"""

from __future__ import annotations

import math

import numpy as np

from app.scenario import HORIZON, WINDOW, IdentifyResult, MPCResult

# Colours (CSS) shared by plots and scene.
WINDOW_CSS = "#5a82c8"
TRUTH_CSS = "#28a050"
MEAN_CSS = "#e6781e"
BAND_CSS = "rgba(230,120,30,0.18)"
TORQUE_CSS = "#787878"
FUTURE_CSS = "#c83ca0"
EIG_SAMPLE_CSS = "rgba(230,120,30,0.35)"
CIRCLE_CSS = "#999999"
MPC_CSS = "#3c5ad2"
PLAN_CSS = "#c83ca0"

ROD_RGB = (205, 77, 51)
GHOST_RGB = (230, 120, 30)
TRUTH_RGB = (40, 160, 80)
WINDOW_RGB = (90, 130, 200)
PLAN_RGB = (200, 60, 160)
MPC_RGB = (60, 90, 210)

#: future steps at which a translucent ghost rod shows the predicted pose
GHOST_STEPS = (5, 10, 15, 20, 25, 30)


def rod_wxyz(theta: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) turning the rod's +z by θ (rad) about +y."""
    return (math.cos(theta / 2.0), 0.0, math.sin(theta / 2.0), 0.0)


def tips(theta: np.ndarray, length: float) -> np.ndarray:
    """Tip positions (T, 3) in metres for angles θ (T,) rad of a rod of ``length`` m."""
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    return np.stack([length * np.sin(theta), np.zeros_like(theta), length * np.cos(theta)], axis=1)


def _series(label: str, stroke: str, width: float = 2.0, **extra: object) -> dict:
    return {"label": label, "stroke": stroke, "width": width, **extra}


X_SERIES = {"label": "t (s)"}
#: closed-loop plot: θ wrapped to [-π, π) and torque within ±2 N·m share one fixed y range
#: (fixed, because uPlot's auto-range does not skip the NaNs of steps not reached yet)
MPC_SCALES = {"x": {"time": False}, "y": {"range": [-3.5, 3.5]}}
#: legends name the series without the live values under the cursor
LEGEND = {"show": True, "live": False}
LINEAR_X = {"x": {"time": False}}


# -- identify -------------------------------------------------------------------------------
def window_plot(result: IdentifyResult) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...]]:
    """The inference window: θ (rad), θ̇ (rad/s) and torque u (N·m) against time (s), the
    last window step at t = -dt and the current state x0 at t = 0."""
    t = (np.arange(WINDOW + 1) - WINDOW) * result.dt
    theta = np.append(result.window_state[:, 0], result.state0[0])
    theta_dot = np.append(result.window_state[:, 1], result.state0[1])
    u = np.append(result.window_u[:, 0], np.nan)  # no torque applied yet at x0
    data = (t, theta, theta_dot, u)
    series = (X_SERIES, _series("θ (rad)", WINDOW_CSS), _series("θ̇ (rad/s)", TRUTH_CSS, 1.5),
              _series("u (N·m)", TORQUE_CSS, 1.5))
    return data, series


def prediction_plot(result: IdentifyResult, channel: int) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], tuple[dict, ...]]:
    """Prediction vs truth for θ (``channel=0``, rad, continuous with the window) or θ̇
    (``channel=1``, rad/s): x0 at t = 0, then the 30 predicted steps. Series: truth, mean,
    sample max, sample min (the band between the last two)."""
    t = np.arange(HORIZON + 1) * result.dt
    if channel == 0:
        truth = np.append(result.state0[0], result.truth_state[:, 0])
        mean = np.append(result.state0[0], result.pred_theta)
        samples = result.pred_theta_samples
        unit = "θ (rad)"
    else:
        truth = np.append(result.state0[1], result.truth_state[:, 1])
        mean = np.append(result.state0[1], result.pred_mean[:, 2])
        samples = result.pred_samples[:, :, 2] if len(result.pred_samples) else np.zeros((0, HORIZON))
        unit = "θ̇ (rad/s)"
    if len(samples):
        start = np.full((len(samples), 1), mean[0])
        full = np.concatenate([start, samples], axis=1)
        hi, lo = full.max(axis=0), full.min(axis=0)
    else:
        hi, lo = mean.copy(), mean.copy()
    data = (t, truth, mean, hi, lo)
    series = (X_SERIES, _series(f"true {unit}", TRUTH_CSS), _series(f"predicted {unit}", MEAN_CSS),
              _series("samples max", BAND_CSS, 1.0), _series("samples min", BAND_CSS, 1.0))
    bands = ({"series": [3, 4], "fill": BAND_CSS},)
    return data, series, bands


def eigen_plot(result: IdentifyResult) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict]:
    """The complex plane near λ = 1: the unit circle (upper and lower arcs), the posterior
    eigenvalue cloud, the eigenvalues of the mean system and the true small-angle pair
    ``exp(±i ω₀ dt)``. uPlot needs one shared, sorted x (Re λ): each series is NaN where
    the x belongs to another series (NaN points are not drawn), and the scales are fixed
    (returned third) because uPlot's auto-range would include the NaNs."""
    lam = np.asarray(result.eigenvalues, dtype=np.complex128)
    cloud = np.asarray(result.eigenvalue_samples, dtype=np.complex128).reshape(-1)
    ref = np.exp(np.array([1j, -1j]) * result.true_frequency * result.dt)
    everything = np.concatenate([lam, cloud, ref])
    reach = float(np.max(np.abs(np.angle(everything)))) if everything.size else 0.3
    reach = min(math.pi, max(0.3, 1.3 * reach))
    angles = np.linspace(0.0, reach, 48)
    star = result.dominant_eigenvalue
    dominant = np.array([star, np.conj(star)]) if star is not None else np.zeros(0, dtype=np.complex128)
    groups = [
        np.cos(angles) + 1j * np.sin(angles),  # upper arc
        np.cos(angles) - 1j * np.sin(angles),  # lower arc
        cloud,
        lam,
        ref,
        dominant,
    ]
    x = np.concatenate([g.real for g in groups])
    order = np.argsort(x, kind="stable")
    columns = []
    offset = 0
    for g in groups:
        col = np.full(x.shape, np.nan)
        col[offset:offset + len(g)] = g.imag
        columns.append(col[order])
        offset += len(g)
    data = (x[order], *columns)

    def points(label: str, color: str, size: float) -> dict:
        return {"label": label, "stroke": color, "width": 0, "points": {"show": True, "size": size, "fill": color,
                                                                        "stroke": color}}

    series = (
        {"label": "Re λ"},
        _series("|λ| = 1", CIRCLE_CSS, 1.0, points={"show": False}),
        _series("|λ| = 1 (lower)", CIRCLE_CSS, 1.0, points={"show": False}),
        points("posterior samples", EIG_SAMPLE_CSS, 4),
        points("identified λ", MEAN_CSS, 7),
        points("true e^(±iω₀dt)", TRUTH_CSS, 9),
        {"label": "λ* (dominant)", "stroke": MEAN_CSS, "width": 0,
         "points": {"show": True, "size": 16, "fill": "rgba(0,0,0,0)", "stroke": MEAN_CSS, "width": 2}},
    )
    # Fixed ranges: uPlot's auto-range does not skip NaN. Square-ish window around the points.
    # Equal units on both axes (the plot is about 1.2 × wider than high), so circles look round.
    re, im = everything.real, everything.imag
    x_lo, x_hi = float(min(re.min(), np.cos(reach))), float(max(re.max(), 1.0))
    y_half = 1.1 * float(max(np.abs(im).max(), np.sin(reach), 1e-3))
    x_half = max(1.2 * y_half, 0.55 * (x_hi - x_lo))
    y_half = max(y_half, x_half / 1.2)
    x_mid = 0.5 * (x_lo + x_hi)
    scales = {"x": {"time": False, "range": [x_mid - x_half, x_mid + x_half]},
              "y": {"range": [-y_half, y_half]}}
    return data, series, scales


def frequency_markdown(result: IdentifyResult) -> str:
    """Identified vs true frequency, as Markdown."""
    true = result.true_frequency
    if result.identified_frequency is None:
        ident = "no oscillatory mode (all eigenvalues real)"
        diff = ""
    else:
        w = result.identified_frequency
        ident = f"**{w:.2f} rad/s** ({w / (2 * math.pi):.2f} Hz)"
        diff = f" · {100.0 * (w - true) / true:+.0f} %"
    lam = result.dominant_eigenvalue
    lam_txt = "" if lam is None else f"  \nλ* = {lam.real:.3f} {'+' if lam.imag >= 0 else '−'} {abs(lam.imag):.3f}i, |λ*| = {abs(lam):.3f}"
    return (f"identified ω: {ident}{diff}  \ntrue small-angle √(3g/2l): **{true:.2f} rad/s** "
            f"({true / (2 * math.pi):.2f} Hz){lam_txt}")


def timing_markdown(result: IdentifyResult) -> str:
    """Stage timings (ms) and the prediction error."""
    t = result.timings
    return (f"RMSE θ over 30 steps: **{result.rmse_theta:.3f} rad** · "
            f"simulate {t.get('simulate', 0):.1f} ms · identify {t.get('identify', 0):.1f} ms · "
            f"predict ({result.solver}, K={result.samples}) {t.get('predict', 0):.1f} ms · "
            f"eigen {t.get('eigenvalues', 0):.1f} ms")


def ood_markdown(in_distribution: dict[str, bool], training: dict[str, tuple[float, float]]) -> str:
    """A warning naming the parameters outside the training range, or a note that all are in."""
    out = [name for name, ok in in_distribution.items() if not ok]
    if not out:
        return "in distribution: all parameters inside the training range (0.4–1.6 × nominal)"
    names = ", ".join(f"{n} (trained on {training[n][0]:g}–{training[n][1]:g})" for n in out)
    return f"**⚠ out of distribution**: {names}. The model never saw such a pendulum: expect worse predictions."


# -- MPC -------------------------------------------------------------------------------------
def mpc_plot(result: MPCResult, upto: int | None = None) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...]]:
    """Closed loop up to step ``upto`` (all if None): θ (rad, wrapped to [-π, π) so 0 is
    upright), torque (N·m), and the plan made at ``upto`` (θ over its 24-step horizon)."""
    T = len(result.torques)
    k = T if upto is None else int(min(max(upto, 0), T))
    steps = np.arange(T + result.horizon + 1)
    t = steps * result.dt
    wrap = lambda a: (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    theta = np.full(t.shape, np.nan)
    theta[: k + 1] = wrap(result.states[: k + 1, 0])
    jumps = np.flatnonzero(np.abs(np.diff(theta[: k + 1])) > np.pi) + 1
    theta[jumps] = np.nan  # no vertical line where the wrapped angle jumps by 2π
    torque = np.full(t.shape, np.nan)
    torque[:k] = result.torques[:k, 0]
    plan = np.full(t.shape, np.nan)
    plan_at = min(k, T - 1)
    if T:
        p = result.plans_theta[plan_at]
        start = wrap(p[0])
        p = start + (np.asarray(p) - p[0])  # keep the plan continuous from the wrapped start
        plan[plan_at: plan_at + len(p)] = p
    data = (t, theta, plan, torque)
    series = (X_SERIES, _series("closed-loop θ (rad)", MPC_CSS), _series("plan θ, 24 steps", PLAN_CSS, 2.0, dash=[6, 4]),
              _series("u (N·m)", TORQUE_CSS, 1.0))
    return data, series


def cost_plot(result: MPCResult, upto: int | None = None) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...]]:
    """Stage cost and running (cumulative) cost of the closed loop up to step ``upto``."""
    T = len(result.costs)
    k = T if upto is None else int(min(max(upto, 0), T))
    t = np.arange(T) * result.dt
    stage = np.full(T, np.nan)
    running = np.full(T, np.nan)
    stage[:k] = result.costs[:k]
    running[:k] = np.cumsum(result.costs[:k])
    return (t, stage, running), (X_SERIES, _series("stage cost", TORQUE_CSS, 1.0), _series("running cost", MPC_CSS))


def mpc_markdown(result: MPCResult, upto: int | None = None) -> str:
    """Outcome of the swing-up (shown once the playback reaches the end)."""
    T = len(result.costs)
    k = T if upto is None else min(upto, T)
    running = float(np.sum(result.costs[:k]))
    verdict = ("**success**" if result.success else "**no success**") if k >= T else "playing…"
    return (f"{verdict} ({result.success_rule})  \nstep {k}/{T} · running cost **{running:.1f}** "
            f"(total {result.total_cost:.1f}) · identify + QP {1000 * float(np.nanmedian(result.solve_times)) if np.any(np.isfinite(result.solve_times)) else float('nan'):.1f} ms median per step"
            f" · safe actions {int(np.sum(result.used_safe_action))}")
