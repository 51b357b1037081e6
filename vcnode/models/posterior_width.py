"""How wide an identification's posterior is: one number for the posterior over the embedding d,
one for the cloud of eigenvalues its draws give, and the width along a closed loop whose window
grows from its first step.

The posterior of a VCNODETI is ``q(d) = N(mu, diag(sigma²))`` (``Identified.d_mean``,
``Identified.d_std``, E dimensions, the model's normalised units). Its **width** is the mean
standard deviation ``mean_i sigma_i`` (no units). A window that says little about the system
should give a wide posterior; whether it does depends on how the model was trained (the width of a
model trained with a tiny KL weight is not calibrated: see
``docs/experiments/2026-12-25-any-window-length.md``).
"""

from __future__ import annotations

import numpy as np

from vcnode.models.predictor import Predictor

#: observed (x, u) pairs of a full window (the model's ``context_len``)
FULL_WINDOW = 30


def posterior_width(d_std: np.ndarray) -> np.ndarray:
    """Mean posterior standard deviation over the embedding: ``d_std (..., E) -> (...)`` float64;
    NaN where E = 0 (a deterministic model, e.g. CNODE, has no posterior)."""
    d_std = np.asarray(d_std, dtype=np.float64)
    if d_std.shape[-1] == 0:
        return np.full(d_std.shape[:-1], np.nan)
    return np.mean(d_std, axis=-1)


def eigenvalue_spread(samples: np.ndarray, mean: np.ndarray) -> float:
    """How far the eigenvalues of posterior draws lie from those of the posterior mean: the RMS,
    over draws and modes, of ``|λ_sample - λ_mean nearest to it|``. ``samples (K, nz)``,
    ``mean (nz,)`` complex (no units, the discrete-time plane). NaN for K = 0."""
    lam = np.asarray(samples, dtype=np.complex128).reshape(-1)
    ref = np.asarray(mean, dtype=np.complex128).reshape(-1)
    if lam.size == 0 or ref.size == 0:
        return float("nan")
    nearest = np.min(np.abs(lam[:, None] - ref[None, :]), axis=1)
    return float(np.sqrt(np.mean(nearest**2)))


def window_width(predictor: Predictor, x_hist: np.ndarray, u_hist: np.ndarray) -> float:
    """Posterior width (:func:`posterior_width`) of one identification from ``x_hist (N, dx)``,
    ``u_hist (N, du)`` raw (N = 1..30 for a VCNODETI); NaN for N = 0 (nothing observed yet)."""
    if len(x_hist) == 0:
        return float("nan")
    ident = predictor.identify(np.asarray(x_hist)[None], np.asarray(u_hist)[None])
    return float(posterior_width(ident.d_std)[0])


def growing_window_widths(predictor: Predictor, obs: np.ndarray, u: np.ndarray,
                          history: int = FULL_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """The width of the identification a controller can make at each step of a closed loop whose
    window grows from its first step: at step ``t`` from the pairs before it,
    ``obs[max(0, t - history):t], u[same]`` (``obs (T+1, dx)`` or longer, ``u (T, du)`` raw).

    Returns ``(width (T,) float64, window (T,) int)``: the width (NaN at t = 0, no pair yet)
    and the window's length ``min(t, history)``. The full windows are identified in one batch."""
    obs = np.asarray(obs, dtype=np.float32)
    u = np.asarray(u, dtype=np.float32).reshape(len(u), -1)
    T = len(u)
    if len(obs) < T:
        raise ValueError(f"obs must hold at least the {T} states the {T} controls were applied at, got {len(obs)}")
    window = np.minimum(np.arange(T), int(history))
    width = np.full(T, np.nan)
    for t in range(1, min(T, history + 1)):
        width[t] = window_width(predictor, obs[:t], u[:t])
    full = np.arange(history + 1, T)
    if len(full):
        x_win = np.stack([obs[t - history:t] for t in full])
        u_win = np.stack([u[t - history:t] for t in full])
        width[full] = posterior_width(predictor.identify(x_win, u_win).d_std)
    return width, window


__all__ = ["FULL_WINDOW", "eigenvalue_spread", "growing_window_widths", "posterior_width", "window_width"]
