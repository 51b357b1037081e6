"""CNODE-only baseline: a controlled neural ODE in state space, ``dx/dt = f_θ(x, u)`` (the paper's
"CNODE-only" row of Table I).

No dynamics encoder and no latent space: the model never looks at the context, so every
instance of a system family gets the same (average) dynamics. It is the ablation that shows what
the few-shot identification buys.

- ``f_θ``: MLP ``(dx + du) -> dx`` (4 × 128, ReLU), in normalised units per second.
- Rollout: one torchdiffeq integration per control period with the control held constant
  (zero-order hold on u), so a switch never falls inside a step. ``solver`` names
  ``"euler"``, ``"rk4"`` or ``"dopri5"``; ``"exact"`` (the contract's default, exact only for a
  linear latent system) means the config's ``solver`` (``"rk4"`` unless changed).
- ``identify`` returns the **Jacobian linearisation** of ``f_θ`` about the last context pair
  ``(x*, u*) = (x_ctx[:, -1], u_ctx[:, -1])``: ``F = ∂f/∂x``, ``G = ∂f/∂u``,
  ``c = f(x*, u*) - F x* - G u*``, stored as Euler deviations ``Δ = F dt`` etc. and
  discretised by zero-order hold like every other model. The "latent" is the normalised state
  itself: ``encode``/``decode`` are the identity and ``config.latent_dim == obs_dim``, so the
  explorer and the latent MPC can use it unchanged. The embedding is empty (E = 0).

The field helpers (stepping, rollout, linearisation) live in :mod:`vcnode.models.neural_field`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from vcnode.models.base import (
    Identification, Model, SavedConfig, add_input_noise, check_future_inputs, check_window, check_window_inputs,
    identification_of,
)
from vcnode.models.neural_field import field_mlp, linearise_field, resolve_solver, rollout_field
from vcnode.models.rollout_loss import rollout_masks


@dataclass
class CNODEConfig(SavedConfig):
    """Architecture of :class:`CNODE` (saved in every checkpoint)."""

    obs_dim: int
    """dx: size of one normalised observation (pendulum: 3)."""
    action_dim: int
    """du: size of one normalised action (0 for uncontrolled systems)."""
    dt: float = 0.05
    """Control / sample period in seconds."""
    hidden: int = 128
    """Width of the hidden layers of f_θ."""
    hidden_layers: int = 4
    """Number of hidden layers of f_θ (the paper: 4 of 128, ReLU)."""
    solver: str = "rk4"
    """Solver for training and for ``solver="exact"``: "euler", "rk4" or "dopri5"."""
    field_init_scale: float = 0.1
    """The output layer of f_θ starts scaled by this, so the initial flow is gentle."""
    context_len: int = 30
    """N: context length of a window (unused by the model, kept for the window shape)."""
    horizon: int = 30
    """H: predicted steps after the current state (window length N + H + 1)."""

    @property
    def latent_dim(self) -> int:
        """The 'latent' is the normalised state: nz = dx (not a saved field)."""
        return self.obs_dim


class CNODE(Model):
    """Controlled neural ODE in normalised state space; ignores the context (see module docstring).

    ``identify(x_ctx (B,N,dx), u_ctx (B,N,du)) -> Identification`` (linearisation, E = 0).
    ``predict(x_ctx, u_ctx, x0 (B,dx), u_future (B,H,du), samples, solver) -> (K,B,H,dx)``;
    deterministic, so K = max(samples, 1) identical copies.
    ``training_loss(x (B,N+H+1,dx), u, *, teacher_forcing, generator, noise_std)``.
    """

    kind: ClassVar[str] = "cnode"

    def __init__(self, config: CNODEConfig) -> None:
        super().__init__()
        c = config
        resolve_solver(c.solver, "rk4")
        self.config = c
        self.field = field_mlp(c.obs_dim + c.action_dim, c.obs_dim, c.hidden, c.hidden_layers, c.field_init_scale)

    def vector_field(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``f_θ(x (B,dx), u (B,du)) -> dx/dt (B,dx)`` in normalised units per second."""
        return self.field(torch.cat([x, u], dim=-1))

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Identity: the state is the 'latent' (nz = dx)."""
        return x

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Identity: the state is the 'latent' (nz = dx)."""
        return z

    def identify(self, x_ctx: torch.Tensor, u_ctx: torch.Tensor) -> Identification:
        check_window_inputs(x_ctx, u_ctx, self.config.obs_dim, self.config.action_dim)
        sys = linearise_field(self.vector_field, x_ctx[:, -1], u_ctx[:, -1], self.config.dt)
        empty = x_ctx.new_zeros(x_ctx.shape[0], 0)
        return identification_of(sys, empty, empty.clone())

    def predict(
        self,
        x_ctx: torch.Tensor,
        u_ctx: torch.Tensor,
        x0: torch.Tensor,
        u_future: torch.Tensor,
        samples: int = 0,
        solver: str = "exact",
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """States after each future control ``(K, B, H, dx)``; the context is only shape-checked."""
        c = self.config
        check_window_inputs(x_ctx, u_ctx, c.obs_dim, c.action_dim)
        check_future_inputs(x0, u_future, x_ctx.shape[0], c.obs_dim, c.action_dim)
        if samples < 0:
            raise ValueError(f"samples must be >= 0, got {samples}")
        x = rollout_field(self.vector_field, x0, u_future, c.dt, resolve_solver(solver, c.solver))
        return x.unsqueeze(0).expand(max(samples, 1), *x.shape)

    def training_loss(
        self,
        x: torch.Tensor,
        u: torch.Tensor,
        *,
        teacher_forcing: float = 0.0,
        generator: torch.Generator | None = None,
        noise_std: float = 0.0,
    ) -> dict[str, torch.Tensor]:
        """Multi-step MSE on windows ``x (B, T, dx)``, ``u (B, T, du)``, T = N+H+1.

        As VCNODETI's rollout term: per window a start ``s ~ U{0..N}``; the ODE runs from the
        (noisy, ``noise_std``) state ``x_s`` to step T-1, each next start replaced by the noisy true
        state with probability ``teacher_forcing``; ``recon`` = MSE of the predictions against
        the clean ``x[:, s+1:T]``. ``kl`` is 0 (no latent variable); ``loss = recon``.
        """
        c = self.config
        total = c.context_len + c.horizon + 1
        check_window(x, u, total, c.obs_dim, c.action_dim, teacher_forcing)
        batch = x.shape[0]
        x_in = add_input_noise(x, noise_std, generator)
        predicted, use_true = rollout_masks(batch, c.context_len, total, teacher_forcing, generator, x.device)
        pred = rollout_field(
            self.vector_field, x_in[:, 0], u[:, : total - 1], c.dt, c.solver, true_next=x_in[:, 1:], use_true=use_true
        )
        w = predicted.to(x.dtype).unsqueeze(-1)
        recon = (((pred - x[:, 1:]) ** 2) * w).sum() / (w.sum() * c.obs_dim)
        zero = recon.new_zeros(())
        return dict(loss=recon, recon=recon, kl=zero)
