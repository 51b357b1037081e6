"""The pendulum swing-up's success rules, on wrapped angles θ (0 upright) of whole episodes.

- **CaDM's rule** (:func:`success_cadm`): |θ| < π/3 for 100 consecutive steps somewhere in the
  episode (the rule of the CaDM paper's pendulum, which the VCNODE paper follows);
- **the strict rule** (:func:`success_strict`): |θ| < 0.1 rad and |θ̇| < 0.5 rad/s at each of
  the last 50 states: held upright and still at the end.
"""

from __future__ import annotations

import numpy as np

#: CaDM's region: within π/3 of upright
CADM_LIMIT = np.pi / 3


def success_cadm(theta: np.ndarray, window: int = 100, limit: float = CADM_LIMIT) -> np.ndarray:
    """CaDM's rule: |θ| < ``limit`` for ``window`` consecutive steps. ``theta (E, T)`` -> bool (E,)."""
    inside = np.abs(theta) < limit
    run = np.zeros(len(theta), dtype=int)
    best = np.zeros(len(theta), dtype=int)
    for t in range(theta.shape[1]):
        run = np.where(inside[:, t], run + 1, 0)
        best = np.maximum(best, run)
    return best >= window


def success_strict(theta: np.ndarray, theta_dot: np.ndarray, last: int = 50) -> np.ndarray:
    """|θ| < 0.1 and |θ̇| < 0.5 at each of the last ``last`` states. ``(E, T)`` -> bool (E,)."""
    return np.all(np.abs(theta[:, -last:]) < 0.1, axis=1) & np.all(np.abs(theta_dot[:, -last:]) < 0.5, axis=1)


__all__ = ["CADM_LIMIT", "success_cadm", "success_strict"]
