"""The identification's plots: the window and the prediction on one time axis, the torques
below it, θ̇, and the eigenvalues near λ = 1 (uPlot data, series, scales and axes; the legends
as HTML)."""

from __future__ import annotations

import math

import numpy as np

from app import plot_style as S
from app.scenario import HORIZON, WINDOW, IdentifyResult
from app.views.labels import ran_with
from app.views.lines import PIECES, TWO_PI, merge, now_line, pieces, pieces_series, wrap_hanging


def placeholder_identify() -> IdentifyResult:
    """A result with the right shapes (the rod hanging still), for the plots before the first run."""
    z3, z1 = np.zeros((30, 3)), np.zeros((30, 1))
    down = np.tile([np.pi, 0.0], (30, 1))
    return IdentifyResult(
        g=10.0, m=1.0, l=1.0, seed=0, solver="exact", samples=0, dt=0.05, start_state=np.array([np.pi, 0.0]),
        window_obs=z3, window_state=down, window_u=z1, x0=np.array([-1.0, 0.0, 0.0]), state0=np.array([np.pi, 0.0]),
        u_future=z1, pred_mean=np.tile([-1.0, 0.0, 0.0], (30, 1)), pred_samples=np.zeros((0, 30, 3)),
        truth_obs=z3, truth_state=down, eigenvalues=np.ones(1, dtype=np.complex128),
        eigenvalue_samples=np.zeros((0, 1), dtype=np.complex128), mode_amplitude=np.zeros(1),
        identified_frequency=None, dominant_eigenvalue=None, true_frequency=3.873, rmse_theta=0.0,
        in_distribution={"g": True, "m": True, "l": True},
    )


def timeline_plot(r: IdentifyResult, scale: float = 1.0, stale: bool = False) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """The window and the prediction on one time axis (s): the window's θ for t ∈ [-1.5, 0],
    then the truth, the mean prediction and the band of the posterior samples for t ∈ [0, 1.5],
    and a "now" line at t = 0 (the current state x0). θ from upright in [0, 2π) rad, each
    line in :data:`PIECES` series (cut where it wraps). The window is blue where the model read
    it (its last ``r.window_length`` pairs, up to x0) and grey before. Series: x, band high,
    band low, now, then the pieces of window (read), truth, prediction, window (not read).
    Returns ``(data, series, bands, scales, axes)``."""
    dt = r.dt
    t_win = (np.arange(WINDOW + 1) - WINDOW) * dt
    t_fut = np.arange(HORIZON + 1) * dt
    window = np.append(r.window_state[:, 0], r.state0[0])
    truth = np.append(r.state0[0], r.truth_state[:, 0])
    mean = np.append(r.state0[0], r.pred_theta)
    samples = r.pred_theta_samples
    if len(samples):
        full = np.concatenate([np.full((len(samples), 1), r.state0[0]), samples], axis=1)
        hi, lo = full.max(axis=0), full.min(axis=0)
    else:
        hi = lo = mean
    # the band is drawn continuous from x0, shifted by x0's multiple of 2π (the y range clips it)
    shift = float(np.mod(r.state0[0], TWO_PI) - r.state0[0])
    read, unread = _read_and_unread(t_win, wrap_hanging(window), r.window_length)
    lines = [pieces(*read, PIECES), pieces(t_fut, wrap_hanging(truth), PIECES),
             pieces(t_fut, wrap_hanging(mean), PIECES), pieces(*unread, PIECES)]
    groups = [(t_fut, hi + shift), (t_fut, lo + shift), now_line(0.0, 0.0, TWO_PI)] + [g for line in lines for g in line]
    data = merge(groups)
    K = len(samples)
    series = ({"label": "t (s)"},
              {**S.line(f"band (K = {K})", "prediction", scale, 1.0, stale), "stroke": S.CSS["band"]},
              S.hidden(),
              S.line("now", "now", scale, 1.5, False, dash=[4, 4]),
              *pieces_series(PIECES, S.line("window", "window", scale, 2.5, stale)),
              *pieces_series(PIECES, S.line("true", "truth", scale, 2.5, stale)),
              *pieces_series(PIECES, S.line("predicted", "prediction", scale, 2.5, stale)),
              *pieces_series(PIECES, S.line("window, not read", "muted", scale, 1.5, stale)))
    bands = ({"series": [1, 2], "fill": S.CSS["stale_band"] if stale else S.CSS["band"]},)
    scales = {"x": {"time": False, "range": [float(t_win[0]), float(t_fut[-1])]},
              "y": {"range": [-0.1, TWO_PI + 0.1]}}
    return data, series, bands, scales, S.axes("", "θ (rad)", scale, y_ticks=S.PI_TICKS_HANGING)


def _read_and_unread(t: np.ndarray, y: np.ndarray, n: int, tail: int = 1) -> tuple[tuple[np.ndarray, np.ndarray],
                                                                                  tuple[np.ndarray, np.ndarray]]:
    """Split a window's line ``t, y`` (its 30 steps and ``tail`` more: x0) into the part the
    model read (the last ``n`` steps and the tail) and the part before (meeting it at its first
    read step; empty when all 30 were read)."""
    first = len(t) - tail - int(n)
    read = (t[first:], y[first:])
    unread = (t[:first + 1], y[:first + 1]) if first > 0 else (np.zeros(0), np.zeros(0))
    return read, unread


def torque_strip(r: IdentifyResult, scale: float = 1.0) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """Torques (N·m) on the same time axis (it carries the axis title for the θ plot above):
    the window's (grey where the model did not read it), then the fresh ones applied from x0."""
    dt = r.dt
    t_win = (np.arange(WINDOW) - WINDOW) * dt
    t_fut = np.arange(HORIZON) * dt
    read, unread = _read_and_unread(t_win, r.window_u[:, 0], r.window_length, tail=0)
    data = merge([read, (t_fut, r.u_future[:, 0]), now_line(0.0, -2.0, 2.0), unread])
    series = ({"label": "t (s)"}, S.line("u in the window", "torque", scale, 1.5),
              S.line("u applied from now", "torque", scale, 1.5, dash=[5, 3]), S.line("", "now", scale, 1.5, dash=[4, 4]),
              S.line("u in the window, not read", "muted", scale, 1.5))
    scales = {"x": {"time": False, "range": [float(t_win[0]), float(HORIZON * dt)]}, "y": {"range": [-2.2, 2.2]}}
    return data, series, scales, S.axes("time t (s), 0 = now", "N·m", scale, strip=True)


def timeline_legend(r: IdentifyResult, scale: float = 1.0, caption: str | None = None) -> str:
    """The legend of :func:`timeline_plot` (HTML), after a caption: the parameters the plot
    ran with (default) or what is being computed."""
    caption = caption if caption is not None else f"ran with {ran_with(r.g, r.m, r.l, r.seed)}"
    unread = [] if r.window_length >= WINDOW else [(f"not read (the model read the last {r.window_length} of {WINDOW})",
                                                     "muted", "line")]
    return f'<div class="vc-caption">{caption}</div>' + S.legend_html(
        [("window", "window", "line"), *unread, ("true", "truth", "line"), ("predicted", "prediction", "line"),
         (f"posterior band (K = {r.samples})", "prediction", "band"), ("now", "now", "dash")], scale,
        note="θ from upright, π = hanging down")


def torque_legend(scale: float = 1.0) -> str:
    """The legend of :func:`torque_strip` (HTML)."""
    return S.legend_html([("in the window", "torque", "line"), ("applied from now", "torque", "dash")], scale,
                         note="torque u (N·m)")


def theta_dot_plot(r: IdentifyResult, scale: float = 1.0) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """θ̇ (rad/s): window, truth, mean prediction and posterior band on the same time axis."""
    dt = r.dt
    t_win = (np.arange(WINDOW + 1) - WINDOW) * dt
    t_fut = np.arange(HORIZON + 1) * dt
    window = np.append(r.window_state[:, 1], r.state0[1])
    truth = np.append(r.state0[1], r.truth_state[:, 1])
    mean = np.append(r.state0[1], r.pred_mean[:, 2])
    if len(r.pred_samples):
        full = np.concatenate([np.full((len(r.pred_samples), 1), r.state0[1]), r.pred_samples[:, :, 2]], axis=1)
        hi, lo = full.max(axis=0), full.min(axis=0)
    else:
        hi = lo = mean
    data = merge([(t_win, window), (t_fut, truth), (t_fut, mean), (t_fut, hi), (t_fut, lo)])
    series = ({"label": "t (s)"}, S.line("window", "window", scale), S.line("true", "truth", scale),
              S.line("predicted", "prediction", scale),
              {**S.line("posterior band", "prediction", scale, 1.0), "stroke": S.CSS["band"]}, S.hidden())
    bands = ({"series": [4, 5], "fill": S.CSS["band"]},)
    return data, series, bands, {"x": {"time": False}}, S.axes("time t (s)", "θ̇ (rad/s)", scale)


def theta_dot_legend(r: IdentifyResult, scale: float = 1.0) -> str:
    """The legend of :func:`theta_dot_plot` (HTML)."""
    return S.legend_html([("window", "window", "line"), ("true", "truth", "line"), ("predicted", "prediction", "line"),
                          (f"posterior band (K = {r.samples})", "prediction", "band")], scale)


def window_oscillates(r: IdentifyResult) -> bool:
    """Is the window a swing about hanging down? The rod never passes over the top (θ stays
    within one turn between two upright positions) and turns back at least once."""
    theta = np.append(r.window_state[:, 0], r.state0[0])
    turns = np.floor(np.asarray(theta) / TWO_PI)
    speed = np.append(r.window_state[:, 1], r.state0[1])
    reverses = bool(np.any(np.sign(speed[1:]) * np.sign(speed[:-1]) < 0))
    return bool(np.all(turns == turns[0])) and reverses


def eigen_plot(r: IdentifyResult, scale: float = 1.0) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """The complex plane zoomed near λ = 1 (where a pendulum's slow modes live): the unit
    circle, the posterior cloud, the dominant pair λ* (ringed), the true small-angle pair
    ``exp(±i ω₀ dt)`` and the other, decaying modes muted. Fixed, equal-unit ranges
    (the plot is drawn square). Returns ``(data, series, scales, axes)``."""
    lam = np.asarray(r.eigenvalues, dtype=np.complex128)
    cloud = np.asarray(r.eigenvalue_samples, dtype=np.complex128).reshape(-1)
    ref = np.exp(np.array([1j, -1j]) * r.true_frequency * r.dt)
    star = r.dominant_eigenvalue
    dominant = np.array([star, np.conj(star)]) if star is not None else np.zeros(0, dtype=np.complex128)
    others = np.array([z for z in lam if star is None or min(abs(z - star), abs(z - np.conj(star))) > 1e-9])
    focus = np.concatenate([ref, dominant, [1.0 + 0j]])
    half = max(0.15, 1.25 * float(np.max(np.abs(focus - (1.0 + 0j)))))
    center = 1.0 - 0.6 * half
    # the arc of the unit circle inside the view, upper and lower half (each monotonic in Re λ)
    angles = np.linspace(0.0, min(math.pi, 2.2 * half), 61)
    upper, lower = np.exp(1j * angles), np.exp(-1j * angles)
    groups = [(upper.real, upper.imag), (lower.real, lower.imag), (cloud.real, cloud.imag),
              (others.real, others.imag), (dominant.real, dominant.imag), (ref.real, ref.imag)]
    data = merge(groups)
    if star is None:
        dom_label = "λ* dominant: none (all real)"
    else:
        dom_label = f"λ* identified: ω = {abs(np.angle(star)) / r.dt:.2f} rad/s"
    series = ({"label": "Re λ"},
              S.line("|λ| = 1", "circle", scale, 1.5),
              S.line("", "circle", scale, 1.5),
              S.dots(f"samples (K = {r.samples})", "samples", 4, scale),
              S.dots("other modes (decaying)", "muted", 6, scale),
              S.dots(dom_label, "prediction", 12, scale, ring=True),
              S.dots(f"true pair: ω₀ = {r.true_frequency:.2f} rad/s", "truth", 10, scale))
    scales = {"x": {"time": False, "range": [center - half, center + half]}, "y": {"range": [-half, half]}}
    return data, series, scales, S.axes("Re λ", "Im λ", scale)


def eigen_legend(r: IdentifyResult, scale: float = 1.0) -> str:
    """The legend of :func:`eigen_plot` (HTML): λ* and the true pair with their ω."""
    star = r.dominant_eigenvalue
    dom = "λ* identified: none (all real)" if star is None else \
        f"λ* identified: ω = {abs(np.angle(star)) / r.dt:.2f} rad/s"
    return S.legend_html([(dom, "prediction", "ring"), (f"true pair: ω₀ = {r.true_frequency:.2f} rad/s", "truth", "dot"),
                          (f"posterior samples (K = {r.samples})", "samples", "dot"),
                          ("other modes (decaying)", "muted", "dot"), ("|λ| = 1", "circle", "line")], scale)
