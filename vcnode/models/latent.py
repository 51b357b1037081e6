"""The identified latent linear system: heads, continuous generator, zero-order-hold discretisation.

Conventions (normalised units, latent size nz, action size du, period dt in seconds):

- The heads predict the *deviation* ``Δ (B, nz, nz)`` (full, or rank one ``Δ = r vᵀ``), the
  input matrix ``B (B, nz, du)`` and the offset ``o (B, nz)``.
- Under forward Euler with step dt the discrete system is exactly
  ``z_{k+1} = A z_k + B u_k + o`` with ``A = I + Δ`` (the paper's "deviation around the
  identity"; rank one gives ``A = I + r vᵀ`` as in E2C).
- The continuous-time system behind it is ``dz/dt = F z + G u + c`` with the generator
  ``F = Δ/dt``, ``G = B/dt``, ``c = o/dt``.
- Zero-order hold (u constant over each period) discretises it exactly:
  ``[[A_d, B_d, o_d], [0, I, 0], [0, 0, 1]] = expm([[F, G, c], [0, 0, 0]] · dt)``,
  i.e. ``A_d = e^{F dt} = e^{Δ}`` and ``B_d = ∫_0^dt e^{F s} ds · G``. Since ``F·dt = Δ``, the block
  matrix is just ``[[Δ, B, o], [0, 0, 0]]``; to first order ``A_d ≈ I + Δ = A``.
  ``A_d, B_d, o_d`` is the system MPC plans with, and its eigenvalues are those reported
  (``|λ| < 1`` is stable; ``λ = e^{μ dt}`` for each eigenvalue μ of F).

:func:`zoh_discretise` (``torch.linalg.matrix_exp``) is what identification and prediction use.
The training loss uses :func:`zoh_discretise_taylor`, the same matrices to float rounding by
scaling and squaring a Taylor polynomial, because autograd through a few batched matrix products
is several times cheaper than ``matrix_exp``'s backward (a matrix exponential of twice the size).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn


@dataclass
class LatentSystem:
    """A batch of continuous-time latent linear systems given by their Euler deviations.

    ``delta (B, nz, nz)``, ``b (B, nz, du)``, ``o (B, nz)``; ``dt`` seconds.
    """

    delta: torch.Tensor
    b: torch.Tensor
    o: torch.Tensor
    dt: float

    @property
    def F(self) -> torch.Tensor:
        """Continuous generator F = Δ/dt, (B, nz, nz), in 1/s."""
        return self.delta / self.dt

    @property
    def G(self) -> torch.Tensor:
        """Continuous input matrix G = B/dt, (B, nz, du)."""
        return self.b / self.dt

    @property
    def c(self) -> torch.Tensor:
        """Continuous offset c = o/dt, (B, nz)."""
        return self.o / self.dt

    @property
    def A_euler(self) -> torch.Tensor:
        """Forward-Euler discrete matrix A = I + Δ, (B, nz, nz)."""
        eye = torch.eye(self.delta.shape[-1], dtype=self.delta.dtype, device=self.delta.device)
        return eye + self.delta

    def flatten_samples(self) -> "LatentSystem":
        """Merge leading sample dims (K, B, ...) into one batch dim (K·B, ...)."""
        nz, du = self.b.shape[-2], self.b.shape[-1]
        batch = self.o.reshape(-1, nz).shape[0]
        return LatentSystem(
            self.delta.reshape(batch, nz, nz), self.b.reshape(batch, nz, du), self.o.reshape(batch, nz), self.dt
        )


@dataclass
class DiscreteSystem:
    """Zero-order-hold discretisation: ``z_{k+1} = A_d z_k + B_d u_k + o_d``.

    ``A_d (B, nz, nz)``, ``B_d (B, nz, du)``, ``o_d (B, nz)``.
    """

    A_d: torch.Tensor
    B_d: torch.Tensor
    o_d: torch.Tensor


def zoh_discretise(system: LatentSystem) -> DiscreteSystem:
    """Exact ZOH discretisation by one ``matrix_exp`` of ``[[F, G, c], [0, 0, 0]]·dt``.

    Differentiable; one (nz+du+1)² matrix exponential per batch element.
    """
    return _zoh(system, torch.linalg.matrix_exp)


def _zoh(system: LatentSystem, expm) -> DiscreteSystem:  # noqa: ANN001
    delta, b, o = system.delta, system.b, system.o
    batch, nz, du = b.shape[0], b.shape[1], b.shape[2]
    size = nz + du + 1
    top = torch.cat([delta, b, o.unsqueeze(-1)], dim=-1)  # (B, nz, size) == [F, G, c]·dt
    block = torch.cat([top, top.new_zeros(batch, size - nz, size)], dim=1)
    e = expm(block)
    return DiscreteSystem(e[:, :nz, :nz], e[:, :nz, nz : nz + du], e[:, :nz, nz + du])


#: Taylor degree m and the largest 1-norm θ after scaling, per dtype: θ^(m+1)/(m+1)! is below the
#: dtype's unit roundoff (float32: 3.1e-8 < 6e-8; float64: 8e-18 < 1.1e-16). θ is large enough that
#: a trained pendulum model's blocks (1-norms 1.5-2.3) need at most one squaring, whose rounding
#: errors would add up.
TAYLOR_DEGREE_THETA = {torch.float32: (12, 1.5), torch.float64: (18, 1.0)}


def expm_taylor(X: torch.Tensor) -> torch.Tensor:
    """``expm(X)`` for ``X (B, n, n)`` by scaling and squaring: ``X / 2^s`` with every 1-norm at
    most θ (one s for the batch), its degree-m Taylor polynomial by Horner's rule, then s
    squarings (:data:`TAYLOR_DEGREE_THETA`). Differentiable through its products; a batch that
    is not finite goes to ``torch.linalg.matrix_exp``."""
    degree, theta = TAYLOR_DEGREE_THETA.get(X.dtype, TAYLOR_DEGREE_THETA[torch.float64])
    norm = float(X.detach().abs().sum(dim=-2).amax()) if X.numel() else 0.0
    if not math.isfinite(norm):
        return torch.linalg.matrix_exp(X)
    squarings = max(0, math.ceil(math.log2(norm / theta))) if norm > theta else 0
    Y = X / 2.0 ** squarings if squarings else X
    eye = torch.eye(X.shape[-1], dtype=X.dtype, device=X.device)
    P = eye + Y / degree
    for k in range(degree - 1, 0, -1):
        P = eye + torch.matmul(Y, P) / k
    for _ in range(squarings):
        P = torch.matmul(P, P)
    return P


def zoh_discretise_taylor(system: LatentSystem) -> DiscreteSystem:
    """:func:`zoh_discretise` with :func:`expm_taylor` (the training loss's): equal to float
    rounding, a cheaper backward."""
    return _zoh(system, expm_taylor)


def eigenvalues(A_d: torch.Tensor) -> torch.Tensor:
    """Complex eigenvalues of the discrete matrices, (B, nz) ``complex64/128``, sorted by |λ| descending."""
    lam = torch.linalg.eigvals(A_d)
    order = torch.argsort(lam.abs(), dim=-1, descending=True)
    return torch.gather(lam, -1, order)


class LatentHeads(nn.Module):
    """Linear heads from the (processed) embedding d to ``Δ, B, o``.

    ``forward(d (..., embed_dim)) -> (delta (..., nz, nz), b (..., nz, du), o (..., nz))``.
    With ``rank_one`` the Δ head predicts r, v ∈ R^nz and Δ = r vᵀ. ``action_dim`` may be 0.
    The Δ head starts with weights of scale ``delta_init_scale`` and zero bias (A ≈ I).
    With ``offset=False`` there is no o head and ``o ≡ 0`` (the equilibrium for u = 0 is z = 0).
    """

    def __init__(
        self, embed_dim: int, latent_dim: int, action_dim: int, rank_one: bool = False,
        delta_init_scale: float = 0.01, offset: bool = True,
    ) -> None:
        super().__init__()
        self.latent_dim, self.action_dim, self.rank_one = latent_dim, action_dim, rank_one
        n_delta = 2 * latent_dim if rank_one else latent_dim * latent_dim
        self.delta = nn.Linear(embed_dim, n_delta)
        self.b = nn.Linear(embed_dim, latent_dim * action_dim) if action_dim > 0 else None
        self.o = nn.Linear(embed_dim, latent_dim) if offset else None
        with torch.no_grad():
            scale = delta_init_scale if not rank_one else delta_init_scale ** 0.5
            self.delta.weight.normal_(0.0, scale / embed_dim ** 0.5)
            self.delta.bias.zero_()
            if self.o is not None:
                self.o.weight.mul_(0.1)
                self.o.bias.zero_()

    def forward(self, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        lead, nz, du = d.shape[:-1], self.latent_dim, self.action_dim
        raw = self.delta(d)
        if self.rank_one:
            r, v = raw.chunk(2, dim=-1)
            delta = r.unsqueeze(-1) * v.unsqueeze(-2)
        else:
            delta = raw.reshape(*lead, nz, nz)
        b = self.b(d).reshape(*lead, nz, du) if self.b is not None else d.new_zeros(*lead, nz, 0)
        o = self.o(d) if self.o is not None else d.new_zeros(*lead, nz)
        return delta, b, o
