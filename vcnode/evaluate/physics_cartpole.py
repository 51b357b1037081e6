"""The cart-pole's predictions that need no training: its equations with the family's nominal
parameters, and with ``(g, m_cart, m_pole, l)`` fitted by least squares to the window.

The equations (:mod:`vcnode.systems.cartpole`, Gymnasium's ``CartPoleEnv``; M = m_cart,
m = m_pole, l the half-length, c = cos θ, s = sin θ, F the force clipped to ±10 N) are the two
equations of motion

    (M + m) ẍ + m l (c θ̈ − θ̇² s) = F                 (cart)
    4/3 θ̈ = (g/l) s − (1/l) c ẍ                       (pole)

solved for ẍ and θ̈ and stepped by explicit Euler, ``ẋ' = ẋ + τ ẍ``, ``θ̇' = θ̇ + τ θ̈``
(τ = 0.02 s). The velocities are observed, so each of the context's 30 transitions gives the
accelerations ``ẍ = (ẋ' − ẋ)/τ`` and ``θ̈ = (θ̇' − θ̇)/τ`` exactly, and the two equations are
*linear* in ``a = g/l, b = 1/l`` (pole) and ``p = M + m, q = m l`` (cart): two 2 × 2 least-squares
problems per window (the ``cart`` one with the right-hand side F), vectorised over windows. Then

    l = 1/b,  g = a/b,  m_pole = q b,  m_cart = p − q b.

On noise-free windows of these equations the fit is exact up to rounding. A window whose fit
is not finite, or gives a parameter outside the MuJoCo cart-pole's allowed range
(:data:`vcnode.systems.mujoco_cartpole.PARAM_RANGES`, which holds every positive physical
value worth simulating) or a near-singular normal matrix, falls back to the nominal parameters.

Shorter windows (``context=K``): the fit reads the K-step window the models get,
``x[30-K:30], u[30-K:30]``, its K − 1 transitions (:func:`window_steps`; the default rows also use
the transition into x[30]); fewer than two transitions cannot determine either 2 × 2 problem, so
K ≤ 2 falls back to the nominal parameters.

Windows are raw: ``x (W, 61, 5)`` as ``(x, ẋ, cos θ, sin θ, θ̇)``, ``u (W, 61, 1)`` the applied
force in N; the two measures are those of :mod:`vcnode.evaluate.physics`.
"""

from __future__ import annotations

import numpy as np

from vcnode.data.windows import CONTEXT, HORIZON
from vcnode.mpc.cartpole.dynamics import state_from_obs
from vcnode.systems.cartpole import MAX_FORCE, TAU, CartPole

#: systems whose windows these rows can predict
FAMILIES = ("cartpole", "mujoco-cartpole")
#: smallest reciprocal condition number of a window's 2 × 2 normal matrix that is still fitted
MIN_RCOND = 1e-10


def _solve2(features: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of ``target (W, K)`` on ``features (W, K, 2)``: ``(coef (W, 2), ok (W,))``,
    ``ok`` False where the normal matrix is (near) singular."""
    gram = np.einsum("wki,wkj->wij", features, features)
    rhs = np.einsum("wki,wk->wi", features, target)
    scale = np.maximum(np.trace(gram, axis1=1, axis2=2), 1e-300)
    det = gram[:, 0, 0] * gram[:, 1, 1] - gram[:, 0, 1] * gram[:, 1, 0]
    ok = np.isfinite(det) & (det > MIN_RCOND * scale**2)
    safe = np.where(ok, det, 1.0)
    coef = np.stack([gram[:, 1, 1] * rhs[:, 0] - gram[:, 0, 1] * rhs[:, 1],
                     gram[:, 0, 0] * rhs[:, 1] - gram[:, 1, 0] * rhs[:, 0]], axis=1) / safe[:, None]
    return coef, ok


def window_steps(context: int | None) -> tuple[int, int]:
    """The observations ``x[:, lo:hi]`` a window's fit reads (their ``hi − lo − 1`` transitions; both
    physics modules): ``(0, 31)`` for ``context=None`` (the context and the transition into x[30]),
    ``(30 − K, 30)`` for ``context=K`` in 1..30 (else ``ValueError``)."""
    if context is None:
        return 0, CONTEXT + 1
    if not 1 <= int(context) <= CONTEXT:
        raise ValueError(f"context K = {context} must be within 1..{CONTEXT}")
    return CONTEXT - int(context), CONTEXT


def fit_window(x: np.ndarray, u: np.ndarray, context: int | None = None) -> np.ndarray:
    """``(g, m_cart, m_pole, l) (W, 4)`` fitted to the context transitions ``x[:, :31]``,
    ``u[:, :30]``, or with ``context=K`` to the K − 1 of ``x[:, 30-K:30]`` (see the module
    docstring); nominal where the fit is invalid."""
    from vcnode.systems.mujoco_cartpole import PARAM_NAMES, PARAM_RANGES  # imports mujoco: only when fitting

    x = np.asarray(x, dtype=np.float64)
    lo, hi = window_steps(context)
    if hi - lo - 1 < 2:  # too few transitions to fit: the nominal parameters
        return np.tile(CartPole.nominal, (len(x), 1)).astype(np.float64)
    ctx = x[:, lo:hi]
    x_acc = (ctx[:, 1:, 1] - ctx[:, :-1, 1]) / TAU  # (W, 30)
    th_acc = (ctx[:, 1:, 4] - ctx[:, :-1, 4]) / TAU
    cos, sin, th_dot = ctx[:, :-1, 2], ctx[:, :-1, 3], ctx[:, :-1, 4]
    force = np.clip(np.asarray(u, dtype=np.float64)[:, lo:hi - 1, 0], -MAX_FORCE, MAX_FORCE)

    pole_coef, pole_ok = _solve2(np.stack([sin, -cos * x_acc], axis=-1), 4.0 / 3.0 * th_acc)
    cart_coef, cart_ok = _solve2(np.stack([x_acc, cos * th_acc - th_dot**2 * sin], axis=-1), force)
    a, b = pole_coef.T
    p, q = cart_coef.T
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        fitted = np.stack([a / b, p - q * b, q * b, 1.0 / b], axis=1)
    good = pole_ok & cart_ok & np.all(np.isfinite(fitted), axis=1)
    for column, name in enumerate(PARAM_NAMES):
        low, high = PARAM_RANGES[name]
        good &= (fitted[:, column] >= low) & (fitted[:, column] <= high)
    params = np.tile(CartPole.nominal, (len(x), 1)).astype(np.float64)
    params[good] = fitted[good]
    return params


def predict(x: np.ndarray, u: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raw predictions of ``x[:, 31:61]`` with the cart-pole equations and ``params (W, 4)``:
    open loop from ``x[:, 30]`` and one step from each true ``x[:, 30:60]``, both ``(W, 30, 5)``."""
    system = CartPole()
    state = state_from_obs(x[:, CONTEXT])
    open_loop, one_step = [], []
    for k in range(HORIZON):
        uk = u[:, CONTEXT + k]
        state = system.step(state, uk, params)
        open_loop.append(system.observe(state))
        one_step.append(system.observe(system.step(state_from_obs(x[:, CONTEXT + k]), uk, params)))
    return np.stack(open_loop, axis=1), np.stack(one_step, axis=1)


def physics_predictions(x: np.ndarray, u: np.ndarray,
                        context: int | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{"nominal equations": (open_loop, one_step), "least-squares fit": (...)}`` for cart-pole
    windows (see the module docstring; ``context=K``: the fit from the K-step window)."""
    nominal = np.tile(CartPole.nominal, (len(x), 1)).astype(np.float64)
    return {"nominal equations": predict(x, u, nominal),
            "least-squares fit": predict(x, u, fit_window(x, u, context))}


__all__ = ["FAMILIES", "MIN_RCOND", "fit_window", "physics_predictions", "predict", "window_steps"]
