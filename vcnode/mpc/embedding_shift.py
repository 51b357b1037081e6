"""Move the identified embedding on the swing towards where it sits when the pendulum is held.

The dynamics encoder reads each 30-step window into an embedding ``d``, and the heads make it
a *local* linear latent system. A model's calibration
(:mod:`vcnode.models.embedding_calibration`, measured by ``vcnode-app calibrate``) holds the
mean embedding of windows that end near upright (``held``) and of the others (``away``). With
``LatentMPCConfig.embedding_shift = s``, the controller identifies the instances whose
window's last observation has cos θ at most the calibration's ``max_cos`` (0.98) from
``d_mean + s · (held - away)`` instead of ``d_mean``; held ones are untouched.

Why: on the windows of energy-shaping episodes (300 pendulums, seed 909, hanging down; the
calibration from seed 910) the swing windows' 16-step angle error (the model identified from the
window, rolled out under the torques that followed) was 0.261 rad; with s = 0.1 it was 0.155,
and 0.139 for the heavy pendulums (m·g·l/2 ≥ 6 N·m) against 0.223. From Gymnasium's starts
it did not help (0.282 against 0.291). The shift is a constant correction of a bias that the
encoder shows on swings; it uses no true parameter of the instance and the planner still plans
with the learned model alone. See the README ("Measured") for what it does in closed loop.

The controller's default moves a fifth of the way (``s = 0.2``) and leaves windows that end
*at rest near upright* unshifted (``rest_speed``): with 0.2 and no such exemption, pendulums
came to rest 0.21-0.24 rad from upright, just outside ``max_cos``, where the shifted model
held them; the offset correction and integral action (inside ``max_cos`` only) never saw them.
Instances the model identifies as heavy (``LatentMPCConfig.embedding_shift_heavy_gravity``,
4.8 N·m by default) get a tenth (``fractions`` per instance).
"""

from __future__ import annotations

from typing import Callable

import numpy as np


def embedding_shift_for(model, fraction: float, rest_speed: float = 0.0,
                        rest_min_cos: float = 0.9) -> Callable[..., np.ndarray] | None:
    """For ``fraction`` ≠ 0: a function ``shift(x_hist, fractions=None)`` of the windows
    ``x_hist (E, N, 3)`` (raw pendulum observations ``(cos θ, sin θ, θ̇)``) that returns each
    one's ``d_shift (E, emb)`` (float32; ``fraction · (held - away)`` where the window's last
    cos θ is at most ``max_cos``, else 0; ``fractions (E,)``, when given, replaces ``fraction``
    window by window). Windows whose last observation is *at rest near upright* (cos θ at
    least ``rest_min_cos`` and |θ̇| at most ``rest_speed``, rad/s; 0: none) are not shifted
    either: a pendulum stopped just outside ``max_cos`` is held, not swinging. None for
    ``fraction`` 0. ``ValueError`` when the model has no embedding calibration."""
    if fraction == 0:
        return None
    calibration = getattr(model, "embedding_calibration", None)
    if calibration is None:
        raise ValueError(
            "embedding_shift needs the model's embedding calibration (embedding_calibration.json beside its "
            "weights: `vcnode-app calibrate --model DIR`), or set embedding_shift=0")
    direction = calibration.direction.astype(np.float32)
    max_cos = calibration.max_cos

    def shift(x_hist: np.ndarray, fractions: np.ndarray | None = None) -> np.ndarray:
        last = np.asarray(x_hist)[:, -1]
        away = last[:, 0] <= max_cos
        if rest_speed > 0:
            away &= ~((last[:, 0] >= rest_min_cos) & (np.abs(last[:, -1]) <= rest_speed))
        size = np.full(len(last), fraction) if fractions is None else np.asarray(fractions, dtype=np.float64)
        return np.where(away, size, 0.0).astype(np.float32)[:, None] * direction[None, :]

    return shift


__all__ = ["embedding_shift_for"]
