"""Move the identified embedding on the swing towards where it sits when the pendulum is held.

The dynamics encoder reads each window into an embedding ``d`` that the heads make a *local*
linear latent system. A model's calibration (:mod:`vcnode.models.embedding_calibration`,
written by ``vcnode-app calibrate``) holds the mean embedding of windows that end near upright
(``held``) and of the others (``away``). With a fraction ``s``, windows whose last observation
is away from upright are identified from ``d_mean + s · (held - away)`` instead of ``d_mean``:
a constant correction of a bias the encoder shows on swings, which uses no true parameter.
Windows that end *at rest* near upright are left alone: a pendulum stopped just outside the
upright region is held, not swinging. Measurements: ``docs/experiments/``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np


def embedding_shift_for(model, fraction: float, rest_speed: float = 0.0, rest_min_cos: float = 0.9,
                        max_cos: float | None = None) -> Callable[..., np.ndarray] | None:
    """For ``fraction`` ≠ 0: a function ``shift(x_hist, fractions=None)`` of the windows
    ``x_hist (E, N, 3)`` (raw pendulum observations ``(cos θ, sin θ, θ̇)``) that returns each
    one's ``d_shift (E, emb)`` (float32; ``fraction · (held - away)`` where the window's last
    cos θ is at most ``max_cos``, else 0; ``fractions (E,)``, when given, replaces ``fraction``
    window by window). Windows whose last observation is *at rest near upright* (cos θ at
    least ``rest_min_cos`` and |θ̇| at most ``rest_speed``, rad/s; 0: none) are not shifted
    either: a pendulum stopped just outside ``max_cos`` is held, not swinging. None for
    ``fraction`` 0. ``max_cos``: the away region's bound (default: the calibration's own).
    ``ValueError`` when the model has no embedding calibration."""
    if fraction == 0:
        return None
    calibration = getattr(model, "embedding_calibration", None)
    if calibration is None:
        raise ValueError(
            "embedding_shift needs the model's embedding calibration (embedding_calibration.json beside its "
            "weights: `vcnode-app calibrate --model DIR`), or set embedding_shift=0")
    direction = calibration.direction.astype(np.float32)
    max_cos = calibration.max_cos if max_cos is None else max_cos

    def shift(x_hist: np.ndarray, fractions: np.ndarray | None = None) -> np.ndarray:
        last = np.asarray(x_hist)[:, -1]
        away = last[:, 0] <= max_cos
        if rest_speed > 0:
            away &= ~((last[:, 0] >= rest_min_cos) & (np.abs(last[:, -1]) <= rest_speed))
        size = np.full(len(last), fraction) if fractions is None else np.asarray(fractions, dtype=np.float64)
        return np.where(away, size, 0.0).astype(np.float32)[:, None] * direction[None, :]

    return shift


__all__ = ["embedding_shift_for"]
