"""A closed-form summary of a context window: the ridge least-squares fit of its one-step changes.

Over the window's N-1 transitions (normalised units), with regressors ``r_t = [x_t; u_t]``::

    x_{t+1} - x_t  ≈  Θᵀ (r_t - r̄) + c          (ridge λ on the centred regressors)

``Θ/dt`` estimates how fast each feature changes with each regressor (for the pendulum, whose
θ̇ row is θ̈ = (3g/2l)·sin θ + 3/(m l²)·u, it holds both rates to a few per cent from a noise-free
window); ``c/dt`` is the mean rate of change, and ``log(var r + λ)`` says how well each column of Θ
is determined (a window that barely moves gives a Θ the encoder should not trust). Nothing here
is learned and nothing is specific to a system; VCNODETI's ``context_lsq`` option feeds these
numbers to the dynamics encoder beside its LSTM, because an LSTM trained on this machine's
budget recovers such rates poorly (``docs/experiments/2026-12-16-window-fit-and-parameter-term.md``).

Short windows. One transition (N = 2) has no spread: Θ = 0, the log-variances are ``log λ`` and
only ``c/dt`` (that step's rate) is informative. A single step (N = 1) has no transition at all: the
features are their "no information" values, :func:`no_information` (Θ = 0, c = 0, ``log λ``), the
limit of a window that does not move.
"""

from __future__ import annotations

import math

import torch

#: ridge added to the regressors' covariance (normalised units; an excited window's variances are 1e-3..1e-1, and
#: on noise-free pendulum windows 1e-6 gave median errors of the two rates of 0.01-0.02 %, 1e-4 of 0.4-1.2 %)
RIDGE = 1e-6


def window_fit_dim(obs_dim: int, action_dim: int) -> int:
    """Length of :func:`window_fit`'s feature vector: ``dx·(dx+du)`` rates, ``dx`` means, ``dx+du`` log-variances."""
    r = obs_dim + action_dim
    return obs_dim * r + obs_dim + r


def window_fit(x_ctx: torch.Tensor, u_ctx: torch.Tensor, dt: float, ridge: float = RIDGE) -> torch.Tensor:
    """Features ``(B, window_fit_dim)`` of a context ``x_ctx (B, N, dx)``, ``u_ctx (B, N, du)``.

    ``[Θ/dt flattened (dx+du rows of dx), c/dt (dx), log(var r + ridge) (dx+du)]``. Rates of columns
    the window does not determine (collinear regressors) can be large (on pendulum training
    windows the spread of some entries is 40 per second); the log-variances tell them apart. The last
    control ``u_ctx[:, N-1]`` has no observed effect and is not used. N = 1 (no transition) gives
    :func:`no_information`; N = 0 raises ``ValueError``."""
    if x_ctx.shape[1] < 1:
        raise ValueError(f"window_fit needs at least 1 step, got {x_ctx.shape[1]}")
    if x_ctx.shape[1] == 1:
        return no_information(x_ctx.shape[0], x_ctx.shape[-1], u_ctx.shape[-1], ridge, x_ctx)
    reg = torch.cat([x_ctx[:, :-1], u_ctx[:, :-1]], dim=-1)  # (B, N-1, r)
    step = x_ctx[:, 1:] - x_ctx[:, :-1]  # (B, N-1, dx)
    n = reg.shape[1]
    reg_c = reg - reg.mean(dim=1, keepdim=True)
    cov = reg_c.transpose(1, 2) @ reg_c / n  # (B, r, r)
    eye = torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device)
    theta = torch.linalg.solve(cov + ridge * eye, reg_c.transpose(1, 2) @ (step - step.mean(dim=1, keepdim=True)) / n)
    log_var = torch.log(torch.diagonal(cov, dim1=-2, dim2=-1) + ridge)
    return torch.cat([theta.flatten(1) / dt, step.mean(dim=1) / dt, log_var], dim=-1)


def no_information(batch: int, obs_dim: int, action_dim: int, ridge: float = RIDGE,
                   like: torch.Tensor | None = None) -> torch.Tensor:
    """:func:`window_fit`'s features of a window without a transition (N = 1), ``(batch, window_fit_dim)``:
    rates Θ/dt = 0, mean rate c/dt = 0, log-variances ``log ridge`` (what a window that does not move
    gives); dtype and device of ``like`` (float32 CPU without it)."""
    r = obs_dim + action_dim
    kw = dict(dtype=like.dtype, device=like.device) if like is not None else dict(dtype=torch.float32)
    out = torch.zeros(batch, window_fit_dim(obs_dim, action_dim), **kw)
    out[:, obs_dim * r + obs_dim:] = math.log(ridge)
    return out


__all__ = ["RIDGE", "no_information", "window_fit", "window_fit_dim"]
