"""Energy cap on the applied torque: no pumping past the energy of upright at rest.

The pendulum's energy relative to upright at rest, in units of ``a`` (the gravity
acceleration ``3g/(2l)``, rad/s²), is ``h = θ̇²/(2a) + cos θ - 1``: -2 hanging still, 0 when
the swing would just reach upright. A torque adds energy when it turns the same way as the
pendulum (``u · θ̇ > 0``). The cap sets such a torque to zero once ``h`` (with the ``a`` the
model identified, :func:`vcnode.mpc.heaviness.identified_gravity_acceleration`) is above
``cap``: the saturation of energy shaping, applied to the MPC's first control. Why: after a
first swing that falls short, the planner pumped the next one to ``h`` ≈ 0.87 (median of the
6.5-7 N·m pendulums from hanging down that energy shaping with the true parameters caught and
it did not, 50 of 479 at N = 10,000, seed 0), more than braking near upright can take out,
and the pendulum went over the top; energy shaping stayed below 0.14.
"""

from __future__ import annotations

import numpy as np


def energy_excess(obs: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """``h = θ̇²/(2a) + cos θ - 1`` of observations ``obs (E, 3)`` = (cos θ, sin θ, θ̇ rad/s)
    with gravity accelerations ``accel (E,)`` (rad/s²) -> ``(E,)``; NaN where ``accel`` is not
    positive and finite."""
    obs = np.asarray(obs, dtype=np.float64)
    a = np.asarray(accel, dtype=np.float64)
    good = np.isfinite(a) & (a > 0)
    return np.where(good, obs[:, 2] ** 2 / (2 * np.where(good, a, 1.0)) + obs[:, 0] - 1.0, np.nan)


def cap_pumping(u: np.ndarray, obs: np.ndarray, accel: np.ndarray, cap: float,
                max_cos: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Torques ``u (E, 1)`` (N·m) with those that would add energy (``u · θ̇ > 0``) set to 0
    where :func:`energy_excess` is above ``cap`` and cos θ is at most ``max_cos``; returns
    ``(u (E, 1), capped (E,) bool)``. Instances without a finite ``accel`` are left alone."""
    u = np.array(u, dtype=np.float64, copy=True)
    obs = np.asarray(obs, dtype=np.float64)
    h = energy_excess(obs, accel)
    capped = (np.nan_to_num(h, nan=-np.inf) > cap) & (obs[:, 0] <= max_cos) & (u[:, 0] * obs[:, 2] > 0)
    u[capped] = 0.0
    return u, capped


__all__ = ["cap_pumping", "energy_excess"]
