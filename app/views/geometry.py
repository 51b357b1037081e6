"""The 3-D scene described by numbers: rod orientations and tip positions.

Coordinates: z up, the rod swings in the x-z plane about the +y hinge axis, θ = 0 upright,
the tip of a rod of length l at ``(l sin θ, 0, l cos θ)`` (as MuJoCo's model), in metres.
"""

from __future__ import annotations

import math

import numpy as np

#: future steps at which a translucent ghost rod shows the predicted pose
GHOST_STEPS = (5, 10, 15, 20, 25, 30)


def rod_wxyz(theta: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) turning the rod's +z by θ (rad) about +y."""
    return (math.cos(theta / 2.0), 0.0, math.sin(theta / 2.0), 0.0)


def tips(theta: np.ndarray, length: float) -> np.ndarray:
    """Tip positions (T, 3) in metres for angles θ (T,) rad of a rod of ``length`` m."""
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    return np.stack([length * np.sin(theta), np.zeros_like(theta), length * np.cos(theta)], axis=1)
