"""Controlled neural vector fields ``d state/dt = f(state, u)``: one held-control step, rollouts,
Jacobian linearisation (shared by the CNODE-only and CNODE-VAE baselines).

Controls are held constant over each period ``dt`` (zero-order hold on u), so a switch never
falls inside a step: one torchdiffeq integration per control period. Solvers by name
(``FIELD_SOLVERS``); the contract's ``"exact"`` (exact only for a linear latent system) maps to
a model's configured default via :func:`resolve_solver`.
"""

from __future__ import annotations

from typing import Callable

import torch
from torch.func import jacrev, vmap
from torchdiffeq import odeint

from vcnode.models.latent import LatentSystem
from vcnode.models.layers import MLP
from vcnode.models.solvers import DOPRI5_ATOL, DOPRI5_RTOL

#: solvers for nonlinear fields (``"exact"`` maps to the config's default)
FIELD_SOLVERS = ("euler", "rk4", "dopri5")

Field = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""A controlled vector field ``f(state (B, n), u (B, du)) -> d state/dt (B, n)``."""


def field_mlp(in_dim: int, out_dim: int, hidden: int, hidden_layers: int, init_scale: float) -> MLP:
    """The MLP of a vector field, its output layer scaled by ``init_scale`` and zero bias (a gentle
    initial flow). ``(..., in_dim) -> (..., out_dim)``."""
    net = MLP(in_dim, out_dim, hidden, hidden_layers)
    with torch.no_grad():
        net[-1].weight.mul_(init_scale)
        net[-1].bias.zero_()
    return net


def resolve_solver(solver: str, default: str) -> str:
    """Map the contract's solver name to one usable on a nonlinear field (``"exact"`` -> default)."""
    name = default if solver == "exact" else solver
    if name not in FIELD_SOLVERS:
        raise ValueError(
            f"unknown solver {solver!r} for a neural-ODE field; choose 'exact' or one of {list(FIELD_SOLVERS)}"
        )
    return name


def ode_step(field: Field, state: torch.Tensor, u: torch.Tensor, dt: float, solver: str) -> torch.Tensor:
    """Integrate ``d state/dt = field(state, u)`` over one period ``dt`` (s) with ``u`` held.

    ``state (B, n)``, ``u (B, du)`` -> state after ``dt``, ``(B, n)``. ``solver`` in
    ``FIELD_SOLVERS``; fixed-grid solvers take exactly one step of length ``dt``.
    """
    t = torch.tensor([0.0, dt], dtype=state.dtype, device=state.device)

    def func(_t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        return field(s, u)

    if solver == "dopri5":
        out = odeint(func, state, t, method="dopri5", rtol=DOPRI5_RTOL, atol=DOPRI5_ATOL)
    else:
        out = odeint(func, state, t, method=solver)
    return out[1]


def rollout_field(
    field: Field,
    state0: torch.Tensor,
    u: torch.Tensor,
    dt: float,
    solver: str,
    true_next: torch.Tensor | None = None,
    use_true: torch.Tensor | None = None,
) -> torch.Tensor:
    """Roll a controlled field forward under piecewise-constant controls.

    Args:
        state0: (B, n) state at time 0.
        u: (B, H, du) controls; ``u[:, k]`` is held over ``[k dt, (k+1) dt)``.
        true_next, use_true: optional teacher forcing: ``true_next (B, H, n)`` are the true
            states after each step and ``use_true (B, H)`` (bool) says where the *next step*
            starts from the true state instead of the prediction.

    Returns:
        (B, H, n): the predicted states after each control (state0 excluded).
    """
    state, out = state0, []
    for k in range(u.shape[1]):
        nxt = ode_step(field, state, u[:, k], dt, solver)
        out.append(nxt)
        state = nxt if use_true is None else torch.where(use_true[:, k : k + 1], true_next[:, k], nxt)
    return torch.stack(out, dim=1) if out else state0.new_zeros(state0.shape[0], 0, state0.shape[1])


def linearise_field(field: Field, state: torch.Tensor, u: torch.Tensor, dt: float) -> LatentSystem:
    """Jacobian linearisation of ``field`` about ``(state (B, n), u (B, du))`` as a LatentSystem.

    ``dx/dt ≈ F x + G u + c`` with ``F = ∂f/∂x``, ``G = ∂f/∂u``, ``c = f* - F x* - G u*``; returned
    as Euler deviations ``delta = F dt (B, n, n)``, ``b = G dt (B, n, du)``, ``o = c dt (B, n)``.
    Works under ``torch.no_grad`` (``torch.func`` transforms ignore an outer no_grad).
    """

    def single(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return field(s.unsqueeze(0), a.unsqueeze(0)).squeeze(0)

    f_star = field(state, u)
    jac_x, jac_u = vmap(jacrev(single, argnums=(0, 1)))(state, u)  # (B, n, n), (B, n, du)
    c = f_star - (jac_x * state.unsqueeze(-2)).sum(-1) - (jac_u * u.unsqueeze(-2)).sum(-1)
    return LatentSystem(jac_x * dt, jac_u * dt, c * dt, dt)
