"""Predictions that need no training: the known equations with the family's nominal
parameters (no identification), and with parameters fitted by least squares to the window.

For the pendulum (Gymnasium's ``Pendulum-v1`` equations, :class:`vcnode.systems.pendulum.Pendulum`)
the speed update ``θ̇' = θ̇ + dt (a sin θ + b u)`` is linear in ``a = 3g/(2l)`` and
``b = 3/(m l²)``, so the 30 observed transitions of the context fit them by least squares
(transitions whose new speed hit the ±8 rad/s clip are left out); ``(a, b)`` then act through
the same equations as ``(g, m, l) = (2a/3, 3/b, 1)``. A window whose fit has ``a`` or ``b``
not positive, or that has fewer than two usable transitions, falls back to the nominal parameters
for that window. This is what an engineer who knows the structure but not the instance would do.

Shorter windows (``context=K``, ``evaluate identify --context``): the fit reads the K-step window
the models get, ``x[30-K:30], u[30-K:30]``, i.e. its K − 1 transitions (the transition into x[30]
is left out, as the models do not see it): K ≤ 2 always falls back to the nominal parameters, and
K = 30 uses 29 transitions where the default row uses 30.

Both predict the same two measures as the learned models (:mod:`vcnode.evaluate.identify`):
30 steps open loop from ``x[30]`` under ``u[30:60]``, and each of those steps one step from the
true previous state. Windows are raw: ``x (W, 61, 3)`` as ``(cos θ, sin θ, θ̇)``, ``u (W, 61, 1)``.
"""

from __future__ import annotations

import numpy as np

from vcnode.data.windows import CONTEXT, HORIZON
from vcnode.evaluate import physics_cartpole
from vcnode.evaluate.physics_cartpole import window_steps
from vcnode.systems.pendulum import DT, MAX_SPEED, MAX_TORQUE, Pendulum, theta_from_obs

#: pendulum systems whose windows these rows can predict
PENDULUM_FAMILIES = ("pendulum", "mujoco-pendulum")
#: every system with physics rows: the pendulum's here, the cart-pole's in
#: :mod:`vcnode.evaluate.physics_cartpole`
FAMILIES = PENDULUM_FAMILIES + physics_cartpole.FAMILIES


def _state(x: np.ndarray) -> np.ndarray:
    """``(θ, θ̇)`` of observations ``(..., 3)``."""
    return np.stack([theta_from_obs(x), x[..., 2]], axis=-1)


def fit_window(x: np.ndarray, u: np.ndarray, context: int | None = None) -> np.ndarray:
    """``(g, m, l) (W, 3)`` fitted to the context transitions ``x[:, :31]``, ``u[:, :30]``; with
    ``context=K`` to the K − 1 transitions of ``x[:, 30-K:30]``, ``u[:, 30-K:29]`` (module docstring)."""
    nominal = Pendulum.nominal
    lo, hi = window_steps(context)
    th, w = theta_from_obs(x[:, lo:hi]), x[:, lo:hi, 2]
    dw = (w[:, 1:] - w[:, :-1]) / DT  # (W, hi-lo-1) = a sin θ + b u, where unclipped
    torque = np.clip(u[:, lo:hi - 1, 0], -MAX_TORQUE, MAX_TORQUE)  # what the pendulum applied
    feats = np.stack([np.sin(th[:, :-1]), torque], axis=-1)  # (W, 30, 2)
    use = (np.abs(w[:, 1:]) < MAX_SPEED - 1e-9)[..., None]
    F, y = feats * use, dw * use[..., 0]
    gram = np.einsum("wki,wkj->wij", F, F) + 1e-9 * np.eye(2)
    coef = np.linalg.solve(gram, np.einsum("wki,wk->wi", F, y)[..., None])[..., 0]  # (W, 2): a, b
    a, b = coef[:, 0], coef[:, 1]
    enough = use[..., 0].sum(axis=1) >= 2  # two unknowns: one transition (or none) fits nothing
    good = enough & (a > 0) & (b > 0) & np.isfinite(a) & np.isfinite(b)
    params = np.tile(nominal, (len(x), 1)).astype(np.float64)
    params[good] = np.stack([2 * a[good] / 3, 3 / b[good], np.ones(good.sum())], axis=1)
    return params


def predict(x: np.ndarray, u: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raw predictions of ``x[:, 31:61]`` with the pendulum equations and ``params (W, 3)``:
    open loop from ``x[:, 30]`` and one step from each true ``x[:, 30:60]``, both ``(W, 30, 3)``."""
    system = Pendulum()
    state = _state(x[:, CONTEXT])
    open_loop, one_step = [], []
    for k in range(HORIZON):
        uk = u[:, CONTEXT + k]
        state = system.step(state, uk, params)
        open_loop.append(system.observe(state))
        one_step.append(system.observe(system.step(_state(x[:, CONTEXT + k]), uk, params)))
    return np.stack(open_loop, axis=1), np.stack(one_step, axis=1)


def physics_predictions(x: np.ndarray, u: np.ndarray, system: str = "pendulum",
                        context: int | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{"nominal equations": (open_loop, one_step), "least-squares fit": (...)}`` for windows of
    ``system`` (see the module docstring; ``context=K``: the fit from the K-step window); the
    cart-pole families' are :func:`vcnode.evaluate.physics_cartpole.physics_predictions`."""
    if system in physics_cartpole.FAMILIES:
        return physics_cartpole.physics_predictions(x, u, context)
    nominal = np.tile(Pendulum.nominal, (len(x), 1)).astype(np.float64)
    return {"nominal equations": predict(x, u, nominal),
            "least-squares fit": predict(x, u, fit_window(x, u, context))}


__all__ = ["FAMILIES", "PENDULUM_FAMILIES", "fit_window", "physics_predictions", "predict"]
