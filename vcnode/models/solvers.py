"""Latent rollouts under piecewise-constant controls, solver chosen by name from one dict.

``rollout(system, z0 (B, nz), u (B, H, du), solver) -> z (B, H, nz)``: the latents after each
control, z0 excluded. Control ``u[:, k]`` is held constant over ``[k·dt, (k+1)·dt)``.

Solvers (``SOLVERS``):

- ``"exact"``: zero-order hold, one ``matrix_exp`` per batch element (see ``latent.py``), then
  the recurrence ``z_{k+1} = A_d z_k + B_d u_k + o_d``. Exact for this model; the fastest.
- ``"euler"``, ``"rk4"``: torchdiffeq fixed-grid solvers, one call over the grid ``k·dt`` with
  ``perturb=True``, so every stage of step k reads ``u_k`` (never ``u_{k+1}`` at the step's end).
  Euler reproduces ``z_{k+1} = (I + Δ) z_k + B u_k + o`` exactly.
- ``"dopri5"``: torchdiffeq adaptive Dormand–Prince, one call with ``jump_t`` at every control
  switch (the solver restarts there instead of shrinking its step over the discontinuity).

The control index at time t is ``searchsorted(grid, t, right=True) - 1`` against the very grid
torchdiffeq perturbs around, so a nudged time lands on the correct side of each switch.
"""

from __future__ import annotations

from typing import Callable

import torch
from torchdiffeq import odeint

from vcnode.models.latent import DiscreteSystem, LatentSystem, zoh_discretise

#: tolerances of the adaptive solver (normalised latent units)
DOPRI5_RTOL = 1e-6
DOPRI5_ATOL = 1e-7


def matvec(A: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Batched ``A z`` for ``A (B, n, m)``, ``z (B, m)`` -> (B, n).

    Broadcast-multiply-sum: in a 60-step recurrence its backward is ~1.7x faster on CPU than
    ``bmm`` with a size-one dimension (measured, torch 2.13).
    """
    return (A * z.unsqueeze(-2)).sum(-1)


def rollout_discrete(disc: DiscreteSystem, z0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Recurrence ``z_{k+1} = A_d z_k + B_d u_k + o_d`` for k < H. Returns (B, H, nz)."""
    drive = torch.einsum("bij,bkj->bki", disc.B_d, u) + disc.o_d.unsqueeze(1)  # (B, H, nz)
    z = z0
    out = []
    for k in range(u.shape[1]):
        z = matvec(disc.A_d, z) + drive[:, k]
        out.append(z)
    return torch.stack(out, dim=1)


def _rollout_exact(system: LatentSystem, z0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    return rollout_discrete(zoh_discretise(system), z0, u)


class _PiecewiseLinearField(torch.nn.Module):
    """dz/dt = F z + G u(t) + c with u(t) = u_k on [t_k, t_{k+1})."""

    def __init__(self, system: LatentSystem, u: torch.Tensor, grid: torch.Tensor) -> None:
        super().__init__()
        self.f_t = system.F.transpose(-1, -2)
        self.drive = torch.einsum("bij,bkj->bki", system.G, u) + system.c.unsqueeze(1)  # (B, H, nz)
        self.grid = grid
        self.last = u.shape[1] - 1

    def forward(self, t: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        k = int(torch.searchsorted(self.grid, t.reshape(1), right=True).item()) - 1
        k = min(max(k, 0), self.last)
        return torch.bmm(z.unsqueeze(1), self.f_t).squeeze(1) + self.drive[:, k]


def _time_grid(system: LatentSystem, horizon: int, like: torch.Tensor) -> torch.Tensor:
    return torch.arange(horizon + 1, dtype=like.dtype, device=like.device) * system.dt


def _rollout_fixed(method: str) -> Callable[[LatentSystem, torch.Tensor, torch.Tensor], torch.Tensor]:
    def run(system: LatentSystem, z0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        grid = _time_grid(system, u.shape[1], z0)
        field = _PiecewiseLinearField(system, u, grid)
        z = odeint(field, z0, grid, method=method, options=dict(perturb=True))
        return z[1:].transpose(0, 1)

    return run


def _rollout_dopri5(system: LatentSystem, z0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    grid = _time_grid(system, u.shape[1], z0)
    field = _PiecewiseLinearField(system, u, grid)
    options = dict(jump_t=grid[1:-1]) if u.shape[1] > 1 else {}
    z = odeint(field, z0, grid, method="dopri5", rtol=DOPRI5_RTOL, atol=DOPRI5_ATOL, options=options)
    return z[1:].transpose(0, 1)


#: solver name -> rollout(system, z0 (B, nz), u (B, H, du)) -> (B, H, nz)
SOLVERS: dict[str, Callable[[LatentSystem, torch.Tensor, torch.Tensor], torch.Tensor]] = {
    "exact": _rollout_exact,
    "euler": _rollout_fixed("euler"),
    "rk4": _rollout_fixed("rk4"),
    "dopri5": _rollout_dopri5,
}


def rollout(system: LatentSystem, z0: torch.Tensor, u: torch.Tensor, solver: str = "exact") -> torch.Tensor:
    """Roll the latent system forward under piecewise-constant controls.

    Args:
        system: batch of B latent systems (``delta (B,nz,nz)``, ``b (B,nz,du)``, ``o (B,nz)``).
        z0: (B, nz) latent at time 0.
        u: (B, H, du) normalised controls, ``u[:, k]`` held over step k (du may be 0).
        solver: a key of ``SOLVERS``.

    Returns:
        (B, H, nz): latents at times dt, 2·dt, …, H·dt.
    """
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; choose one of {sorted(SOLVERS)}")
    if z0.ndim != 2 or u.ndim != 3 or u.shape[0] != z0.shape[0]:
        raise ValueError(f"expected z0 (B, nz) and u (B, H, du); got {tuple(z0.shape)} and {tuple(u.shape)}")
    if u.shape[1] == 0:
        return z0.new_zeros(z0.shape[0], 0, z0.shape[1])
    return SOLVERS[solver](system, z0, u)
