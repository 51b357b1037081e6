"""The pendulum's energy relative to upright at rest: on observations (the pump cap) and on
decoded latents (the terminal energy term).

In units of ``a`` (the gravity acceleration ``3g/(2l)``, rad/s², as the model identified it,
:func:`vcnode.mpc.pendulum.heaviness.identified_gravity_acceleration`) the energy is
``h = θ̇²/(2a) + cos θ - 1``: -2 hanging still, 0 when the swing would just reach upright.
A torque adds energy when it turns the way the pendulum does (``u · θ̇ > 0``). The pump cap
sets such a torque to zero once ``h`` is above the cap, away from upright: energy shaping's
saturation, applied to the MPC's first control, so a swing is not pumped past what braking
near upright can take out.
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


def energy_deficit(model, z: np.ndarray, accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``h`` of the decoded ``z (E, nz)`` and its gradient in z, with ``a = accel (E,)`` and
    ``cos θ = c / √(c² + s²)`` of the decoded ``(c, s, θ̇)``. Returns ``h (E,)``, ``∂h/∂z (E, nz)``."""
    x, Jd = model.decode_with_jacobian(np.asarray(z, dtype=np.float32))
    x, Jd = np.asarray(x, dtype=np.float64), np.asarray(Jd, dtype=np.float64)
    c, sn, w = x[:, 0], x[:, 1], x[:, 2]
    norm = np.sqrt(np.maximum(c**2 + sn**2, 1e-6))
    a = np.asarray(accel, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = w**2 / (2 * a) + c / norm - 1.0
        dh = np.stack([sn**2 / norm**3, -c * sn / norm**3, w / a], axis=1)  # (E, 3)
    return h, np.einsum("ei,ein->en", dh, Jd)


__all__ = ["cap_pumping", "energy_deficit", "energy_excess"]
