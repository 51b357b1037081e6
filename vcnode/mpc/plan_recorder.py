"""A controller wrapper that records every plan it makes (for the explorer's plots and recordings)."""

from __future__ import annotations

import time

import numpy as np


class PlanRecorder:
    """Passes a controller through and keeps each step's plan: ``plans[t] = (torques (H, nu),
    predicted latents (H, nz), seconds, used the safe action)`` of instance 0, for the step
    ``t`` the caller sets before each call (``on_step`` of the closed loop)."""

    def __init__(self, controller) -> None:
        self.controller = controller
        self.name = getattr(controller, "name", "controller")
        self.needs_history = getattr(controller, "needs_history", True)
        if hasattr(controller, "min_history"):
            self.min_history = controller.min_history
        self.plans: dict[int, tuple[np.ndarray, np.ndarray, float, bool]] = {}
        self.t = 0

    def reset(self, n: int | None = None) -> None:
        self.controller.reset(n)
        self.plans.clear()

    def act_batch(self, obs_history: np.ndarray, u_history: np.ndarray, obs: np.ndarray):
        t0 = time.perf_counter()
        u, info = self.controller.act_batch(obs_history, u_history, obs)
        seconds = time.perf_counter() - t0
        self.plans[self.t] = (np.asarray(info.plan[0], dtype=np.float64), np.asarray(info.z_pred[0], dtype=np.float64),
                              seconds, bool(info.used_safe_action[0]))
        return u, info


__all__ = ["PlanRecorder"]
