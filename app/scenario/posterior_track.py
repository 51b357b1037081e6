"""The posterior width along a swing-up (:class:`PosteriorTrack`): at every closed-loop step, how
wide the posterior of the identification behind that step's torque was, and from how many
observed pairs it came.

A controller wrapper, like :class:`vcnode.mpc.plan_recorder.PlanRecorder`: it passes every call
through and identifies the window the controller was handed once more (the predictor's numpy
path keeps the last window's posterior, so this costs a cache look-up) to read its width
(:func:`vcnode.models.posterior_width.posterior_width`). A step on which the controller kept its
earlier model (the persistent-excitation gate: ``StepInfo.reused_model``) keeps that model's
width and window. A step the controller did not act on (the model-free excitation) gets, for
display, the width of the identification the steps so far allow (:meth:`fill`): the window grows
from the first step, K = min(t, 30), and at t = 0 there is none (NaN, window 0).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vcnode.models.posterior_width import FULL_WINDOW, window_width
from vcnode.models.predictor import Predictor


class PosteriorTrack:
    """Wraps ``controller`` (anything with ``act_batch``, ``reset``; instance 0 is tracked) and
    keeps ``width[t]`` (mean posterior std of d) and ``window[t]`` (observed pairs) per step ``t``,
    the step the caller sets in :attr:`t` before each call."""

    def __init__(self, controller: Any, predictor: Predictor, history: int = FULL_WINDOW) -> None:
        self.controller = controller
        self.predictor = predictor
        self.history = int(history)
        self.name = getattr(controller, "name", "controller")
        self.needs_history = getattr(controller, "needs_history", True)
        if hasattr(controller, "min_history"):  # a controller that plans from a growing window
            self.min_history = controller.min_history
        self.width: dict[int, float] = {}
        self.window: dict[int, int] = {}
        self._kept: tuple[float, int] = (float("nan"), 0)
        self.t = 0

    def reset(self, n: int | None = None) -> None:
        self.controller.reset(n)
        self.width.clear()
        self.window.clear()
        self._kept = (float("nan"), 0)

    def act_batch(self, obs_history: np.ndarray, u_history: np.ndarray, obs: np.ndarray):
        u, info = self.controller.act_batch(obs_history, u_history, obs)
        reused = getattr(info, "reused_model", None)
        if reused is None or not bool(np.asarray(reused)[0]) or not np.isfinite(self._kept[0]):
            self._kept = (window_width(self.predictor, obs_history[0], u_history[0]), int(obs_history.shape[1]))
        self.width[self.t], self.window[self.t] = self._kept
        return u, info

    def fill(self, t: int, obs: np.ndarray, u: np.ndarray) -> None:
        """Step ``t`` without a controller call: the width of the pairs before it,
        ``obs[max(0, t - history):t]``, ``u[same]`` (``obs (≥ t, dx)``, ``u (≥ t, du)`` raw)."""
        if t in self.width:
            return
        lo = max(0, t - self.history)
        self.width[t] = window_width(self.predictor, obs[lo:t], u[lo:t])
        self.window[t] = t - lo

    def arrays(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``(width (steps,) float64, window (steps,) int)`` of steps ``0 .. steps-1`` (NaN, 0 where none)."""
        width = np.array([self.width.get(t, np.nan) for t in range(steps)], dtype=np.float64)
        window = np.array([self.window.get(t, 0) for t in range(steps)], dtype=np.int64)
        return width, window


__all__ = ["PosteriorTrack"]
