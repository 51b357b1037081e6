"""The posterior's width over a swing-up (uPlot data, series, scales, axes; the legend as HTML):
at each step the mean posterior std of d of the identification behind that step's torque (left
axis) and how many observed pairs it read (right axis, dashed), on the swing-up's time axis."""

from __future__ import annotations

from typing import Any

import numpy as np

from app import plot_style as S


def posterior_width_plot(p: Any, x_range: list[float], scale: float = 1.0,
                         stale: bool = False) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """``p``: a swing-up's progress (``k`` steps of ``dt`` s; ``posterior_width (k,)`` and
    ``posterior_window (k,)`` or None); ``x_range`` [t0, t1] s. Step t is drawn at t·dt; steps
    without a width (step 0: nothing observed yet) are left out, since uPlot's ranges and lines
    take no NaN. The width's axis runs from 0 to just above its largest value so far."""
    width = np.zeros(0) if p.posterior_width is None else np.asarray(p.posterior_width, dtype=np.float64)[: p.k]
    window = np.full(len(width), np.nan) if p.posterior_window is None or len(p.posterior_window) < len(width) \
        else np.asarray(p.posterior_window, dtype=np.float64)[: len(width)]
    shown = np.flatnonzero(np.isfinite(width))
    if len(shown):
        data = (shown * p.dt, width[shown], window[shown])
        top = 1.15 * float(np.max(width[shown]))
    else:
        data = (np.zeros(1), np.zeros(1), np.zeros(1))
        top = 1.0
    series = ({"label": "t (s)"}, S.line("posterior width σ(d)", "prediction", scale, 2.0, stale),
              {**S.line("window length (right axis)", "window", scale, 1.5, stale, dash=[5, 3]), "scale": "pairs"})
    scales = {"x": {"time": False, "range": x_range}, "y": {"range": [0.0, max(top, 1e-3)]}, "pairs": {"range": [0, 31]}}
    return data, series, scales, S.axes("time t (s)", "σ(d)", scale, right=("N", "pairs"))


def posterior_width_legend(scale: float = 1.0) -> str:
    """The legend of :func:`posterior_width_plot` (HTML)."""
    return S.legend_html([("posterior width σ(d): its mean std", "prediction", "line"),
                          ("N: observed steps it read (right axis)", "window", "dash")], scale,
                         note="the identification behind each step")
