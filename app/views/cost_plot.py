"""The swing-up's cost plot, the same for every system: the stage cost (left axis) and the
running cost (right axis, its own scale) so far, and the reference's running cost up to the
same step."""

from __future__ import annotations

from typing import Any

import numpy as np

from app import plot_style as S


def running_cost_plot(p: Any, x_range: list[float], reference_label: str, y_label: str,
                      scale: float = 1.0) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """uPlot data, series, scales and axes of the costs of ``p`` (a swing-up's progress: ``k``
    steps of ``dt`` s, ``costs (k,)``, ``reference`` with ``costs (T,)`` or None); ``x_range``
    [t0, t1] s; ``reference_label`` names the reference, ``y_label`` the left axis."""
    t = np.arange(p.k) * p.dt
    costs = np.asarray(p.costs, dtype=np.float64)
    ref = p.reference
    if p.k:
        ref_run = np.full(p.k, np.nan)
        if ref is not None and len(ref.costs):
            n = min(p.k, len(ref.costs))
            ref_run[:n] = np.cumsum(np.asarray(ref.costs, dtype=np.float64))[:n]
        data = (t, costs, np.cumsum(costs), ref_run)
    else:
        data = (np.zeros(1), np.full(1, np.nan), np.full(1, np.nan), np.full(1, np.nan))
    series = ({"label": "t (s)"}, S.line("stage cost", "torque", scale, 1.5),
              {**S.line("running cost (right axis)", "truth", scale, 2.0), "scale": "run"},
              {**S.line(f"running cost, {reference_label}", "reference", scale, 1.5, dash=[6, 3]), "scale": "run"})
    scales = {"x": {"time": False, "range": x_range}, "y": {"auto": True}, "run": {"auto": True}}
    return data, series, scales, S.axes("time t (s)", y_label, scale, right=("running cost", "run"))
