"""The cart-pole identification's plots: θ and x over the window and the prediction on one time
axis, the forces below, and the eigenvalues near λ = 1 (uPlot data, series, scales and axes;
the legends as HTML). Colours as the pendulum's (:mod:`app.plot_style`)."""

from __future__ import annotations

import math

import numpy as np

from app import plot_style as S
from app.scenario.cartpole_common import CARTPOLE_DT, CARTPOLE_NOMINAL, FORCE_LIMIT
from app.scenario.cartpole_identify import CartPoleIdentifyResult
from app.scenario.common import HORIZON, WINDOW
from app.views.lines import PIECES, TWO_PI, merge, now_line, pieces, pieces_series, wrap_hanging

#: the track's ends, m (CartPole-v1's x_threshold)
TRACK = 2.4
#: the x plots show ±this (m): the track and a little beyond
X_SPAN = 3.0
#: axis titles of the cart-pole's plots (short: a low plot has little room for its y title)
THETA_AXIS, X_AXIS, FORCE_AXIS = "θ (rad)", "x (m)", "F (N)"


def placeholder_cartpole_identify() -> CartPoleIdentifyResult:
    """A result with the right shapes (the pole hanging still at the centre), for the plots before the first run."""
    down = np.tile([0.0, 0.0, np.pi, 0.0], (30, 1))
    obs = np.tile([0.0, 0.0, -1.0, 0.0, 0.0], (30, 1))
    return CartPoleIdentifyResult(
        params=dict(CARTPOLE_NOMINAL), seed=0, solver="exact", samples=0, dt=CARTPOLE_DT,
        start_state=down[0].copy(), window_obs=obs, window_state=down, window_u=np.zeros((30, 1)), x0=obs[0].copy(),
        state0=down[0].copy(), u_future=np.zeros((30, 1)), pred_mean=obs.copy(), pred_samples=np.zeros((0, 30, 5)),
        truth_obs=obs.copy(), truth_state=down.copy(), eigenvalues=np.ones(1, dtype=np.complex128),
        eigenvalue_samples=np.zeros((0, 1), dtype=np.complex128), pole_frequency=3.97, rmse_x=0.0, rmse_theta=0.0,
        in_distribution={k: True for k in CARTPOLE_NOMINAL})


def _times(dt: float) -> tuple[np.ndarray, np.ndarray]:
    return (np.arange(WINDOW + 1) - WINDOW) * dt, np.arange(HORIZON + 1) * dt


def _band(now: float, samples: np.ndarray, mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(high, low) over the posterior samples (K, H), each from ``now``; the mean if K = 0."""
    if len(samples):
        full = np.concatenate([np.full((len(samples), 1), now), samples], axis=1)
        return full.max(axis=0), full.min(axis=0)
    return mean, mean


def theta_plot(r: CartPoleIdentifyResult, scale: float = 1.0) -> tuple:
    """θ from upright in [0, 2π) rad (π = hanging down): the window, then the truth, the mean
    prediction and the posterior band, a "now" line at t = 0. Series: x, band high, band low,
    now, the pieces of window, truth, prediction. Returns ``(data, series, bands, scales, axes)``."""
    t_win, t_fut = _times(r.dt)
    th0 = r.state0[2]
    window = np.append(r.window_state[:, 2], th0)
    truth = np.append(th0, r.truth_state[:, 2])
    mean = np.append(th0, r.pred_theta)
    hi, lo = _band(th0, r.pred_theta_samples, mean)
    shift = float(np.mod(th0, TWO_PI) - th0)
    lines = [pieces(t_win, wrap_hanging(window), PIECES), pieces(t_fut, wrap_hanging(truth), PIECES),
             pieces(t_fut, wrap_hanging(mean), PIECES)]
    data = merge([(t_fut, hi + shift), (t_fut, lo + shift), now_line(0.0, 0.0, TWO_PI)] + [g for ln in lines for g in ln])
    series = ({"label": "t (s)"},
              {**S.line(f"band (K = {r.samples})", "prediction", scale, 1.0), "stroke": S.CSS["band"]}, S.hidden(),
              S.line("now", "now", scale, 1.5, dash=[4, 4]),
              *pieces_series(PIECES, S.line("window", "window", scale, 2.5)),
              *pieces_series(PIECES, S.line("true", "truth", scale, 2.5)),
              *pieces_series(PIECES, S.line("predicted", "prediction", scale, 2.5)))
    bands = ({"series": [1, 2], "fill": S.CSS["band"]},)
    scales = {"x": {"time": False, "range": [float(t_win[0]), float(t_fut[-1])]}, "y": {"range": [-0.1, TWO_PI + 0.1]}}
    return data, series, bands, scales, S.axes("", THETA_AXIS, scale, y_ticks=S.PI_TICKS_HANGING)


def x_plot(r: CartPoleIdentifyResult, scale: float = 1.0) -> tuple:
    """The cart's position x (m): window, truth, mean prediction and band, "now" at t = 0.
    Series: x, window, truth, prediction, band high, band low, now.
    Returns ``(data, series, bands, scales, axes)``."""
    t_win, t_fut = _times(r.dt)
    x0 = r.state0[0]
    window = np.append(r.window_state[:, 0], x0)
    truth = np.append(x0, r.truth_state[:, 0])
    mean = np.append(x0, r.pred_mean[:, 0])
    samples = r.pred_samples[:, :, 0] if len(r.pred_samples) else np.zeros((0, HORIZON))
    hi, lo = _band(x0, samples, mean)
    span = X_SPAN  # fixed (a new range would rebuild the chart in the browser at every identification)
    data = merge([(t_win, window), (t_fut, truth), (t_fut, mean), (t_fut, hi), (t_fut, lo), now_line(0.0, -span, span)])
    series = ({"label": "t (s)"}, S.line("window", "window", scale, 2.5), S.line("true", "truth", scale, 2.5),
              S.line("predicted", "prediction", scale, 2.5),
              {**S.line("posterior band", "prediction", scale, 1.0), "stroke": S.CSS["band"]}, S.hidden(),
              S.line("now", "now", scale, 1.5, dash=[4, 4]))
    bands = ({"series": [4, 5], "fill": S.CSS["band"]},)
    scales = {"x": {"time": False, "range": [float(t_win[0]), float(t_fut[-1])]}, "y": {"range": [-span, span]}}
    return data, series, bands, scales, S.axes("", X_AXIS, scale)


def force_strip(r: CartPoleIdentifyResult, scale: float = 1.0) -> tuple:
    """Forces (N) on the same time axis: the window's, then those applied from x0.
    Returns ``(data, series, scales, axes)``."""
    dt = r.dt
    t_win, t_fut = (np.arange(WINDOW) - WINDOW) * dt, np.arange(HORIZON) * dt
    data = merge([(t_win, r.window_u[:, 0]), (t_fut, r.u_future[:, 0]), now_line(0.0, -FORCE_LIMIT, FORCE_LIMIT)])
    series = ({"label": "t (s)"}, S.line("F in the window", "torque", scale, 1.5),
              S.line("F applied from now", "torque", scale, 1.5, dash=[5, 3]), S.line("", "now", scale, 1.5, dash=[4, 4]))
    scales = {"x": {"time": False, "range": [float(t_win[0]), float(HORIZON * dt)]},
              "y": {"range": [-1.1 * FORCE_LIMIT, 1.1 * FORCE_LIMIT]}}
    return data, series, scales, S.axes("time t (s), 0 = now", FORCE_AXIS, scale, strip=True)


def prediction_legend(r: CartPoleIdentifyResult, scale: float = 1.0, caption: str | None = None) -> str:
    """The legend of :func:`theta_plot` and :func:`x_plot` (HTML) after a caption: the
    parameters the plots ran with (default) or what is being computed."""
    from app.views.cartpole_text import cartpole_ran_with

    caption = caption if caption is not None else f"ran with {cartpole_ran_with(r.params, r.seed)}"
    return f'<div class="vc-caption">{caption}</div>' + S.legend_html(
        [("window", "window", "line"), ("true", "truth", "line"), ("predicted", "prediction", "line"),
         (f"posterior band (K = {r.samples})", "prediction", "band"), ("now", "now", "dash")], scale,
        note="θ from upright, π = hanging down")


def force_legend(scale: float = 1.0) -> str:
    """The legend of :func:`force_strip` (HTML)."""
    return S.legend_html([("in the window", "torque", "line"), ("applied from now", "torque", "dash")], scale,
                         note="force F on the cart (N, ±10)")


def true_pairs(r: CartPoleIdentifyResult) -> tuple[np.ndarray, np.ndarray]:
    """The true pole's discrete pairs at ``dt``: about hanging down ``exp(±i ω₀ dt)`` (it
    swings) and about upright ``exp(±ω₀ dt)`` (it falls away or settles), complex (2,) each."""
    w = r.pole_frequency * r.dt
    return np.exp(np.array([1j, -1j]) * w), np.exp(np.array([w, -w]) + 0j)


def cartpole_eigen_plot(r: CartPoleIdentifyResult, scale: float = 1.0) -> tuple:
    """The complex plane zoomed near λ = 1, where the cart-pole's modes live at dt = 0.02 s:
    the unit circle, the posterior cloud, the identified eigenvalues, the true pole's pairs
    (hanging down and upright) and λ = 1 (the free cart: position and speed). Equal-unit ranges.
    Returns ``(data, series, scales, axes)``."""
    lam = np.asarray(r.eigenvalues, dtype=np.complex128)
    cloud = np.asarray(r.eigenvalue_samples, dtype=np.complex128).reshape(-1)
    hanging, upright = true_pairs(r)
    focus = np.concatenate([hanging, upright, [1.0 + 0j]])
    half = max(0.15, 1.25 * float(np.max(np.abs(focus - 1.0))))
    center = 1.0
    angles = np.linspace(0.0, min(math.pi, 2.2 * half), 61)
    upper, lower = np.exp(1j * angles), np.exp(-1j * angles)
    groups = [(upper.real, upper.imag), (lower.real, lower.imag), (cloud.real, cloud.imag), (lam.real, lam.imag),
              (hanging.real, hanging.imag), (upright.real, upright.imag), (np.array([1.0]), np.array([0.0]))]
    data = merge(groups)
    series = ({"label": "Re λ"}, S.line("|λ| = 1", "circle", scale, 1.5), S.line("", "circle", scale, 1.5),
              S.dots(f"samples (K = {r.samples})", "samples", 4, scale),
              S.dots("identified λ", "prediction", 9, scale, ring=True),
              S.dots(f"true pole, hanging: exp(±iω₀dt), ω₀ = {r.pole_frequency:.2f} rad/s", "truth", 10, scale),
              S.dots("true pole, upright: exp(±ω₀dt)", "reference", 8, scale),
              S.dots("λ = 1 (the free cart)", "muted", 8, scale))
    scales = {"x": {"time": False, "range": [center - half, center + half]}, "y": {"range": [-half, half]}}
    return data, series, scales, S.axes("Re λ", "Im λ", scale)


def cartpole_eigen_legend(r: CartPoleIdentifyResult, scale: float = 1.0) -> str:
    """The legend of :func:`cartpole_eigen_plot` (HTML)."""
    return S.legend_html([("identified λ (mean)", "prediction", "ring"),
                          (f"true pole, hanging (ω₀ = {r.pole_frequency:.2f} rad/s)", "truth", "dot"),
                          ("true pole, upright", "reference", "dot"),
                          (f"posterior samples (K = {r.samples})", "samples", "dot"),
                          ("λ = 1 (the free cart)", "muted", "dot"), ("|λ| = 1", "circle", "line")], scale)
