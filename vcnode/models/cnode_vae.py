"""CNODE-VAE baseline: a latent-ODE VAE over the window, as in Chen et al. 2018 (latent ODE), with
controls (the paper's "CNODE-VAE" row of Table I).

Dynamics and state are packed into one latent vector (what the paper contrasts with its own
separation of the two)::

    μ, logσ²      = GRU over the context (x_t, u_t), t = N-1 … 0 (reversed in time)  -> q(z_0)
    z_0           ~ q(z_0)                         prior N(0, I)
    z_1 … z_T-1   = ODESolve(dz/dt = f(z, u), z_0, u_0 … u_T-2)   f: MLP (nz+du) -> nz, 4 × 128
    x_t           ~ N(φ_dec(z_t), σ²)               φ_dec: MLP nz -> dx, 4 × 128

``z_0`` is the latent at the **first** context step (the encoder reads the context backwards,
so its last input is x_0). ``predict`` rolls from there through the context controls and then
the future controls; it checks ``x0`` (the current state) but does not use it: a latent ODE has
no state encoder, everything it knows comes from the context through q(z_0).

``identify`` returns the Jacobian linearisation of ``f`` about the mean latent at the current
time (``z_N``, rolled from the mean z_0 through the context controls) and the last context
control; ``d_mean``/``d_logvar`` are q(z_0). ``decode`` works; ``encode`` does not exist
(``NotImplementedError``), so this model cannot drive the latent MPC (the paper reports it
diverging there). ``training_loss`` ignores ``teacher_forcing`` (no state encoder to force with).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from vcnode.models.base import (
    Identification, Model, SavedConfig, add_input_noise, check_future_inputs, check_window, check_window_inputs,
    identification_of, sample_embedding, standard_normal_kl,
)
from vcnode.models.layers import MLP
from vcnode.models.neural_field import field_mlp, linearise_field, resolve_solver, rollout_field


@dataclass
class CNODEVAEConfig(SavedConfig):
    """Architecture and loss settings of :class:`CNODEVAE` (saved in every checkpoint)."""

    obs_dim: int
    """dx: size of one normalised observation (pendulum: 3)."""
    action_dim: int
    """du: size of one normalised action (0 for uncontrolled systems)."""
    dt: float = 0.05
    """Control / sample period in seconds."""
    latent_dim: int = 16
    """nz: size of the latent z (state and dynamics together)."""
    hidden: int = 128
    """Width of the hidden layers of the latent field f and the decoder."""
    hidden_layers: int = 4
    """Number of hidden layers of f and the decoder (4 of 128, ReLU)."""
    rnn_hidden: int = 32
    """Hidden size of the GRU recognition network."""
    solver: str = "rk4"
    """Solver for training and for ``solver="exact"``: "euler", "rk4" or "dopri5"."""
    field_init_scale: float = 0.1
    """The output layer of f starts scaled by this (a gentle initial flow)."""
    beta: float = 1e-3
    """Weight of KL(q(z_0) ‖ N(0, I)) (nats, summed over z) against the per-element MSE."""
    context_len: int = 30
    """N: observed (x, u) pairs the encoder reads."""
    horizon: int = 30
    """H: predicted steps after the current state (window length N + H + 1)."""


class CNODEVAE(Model):
    """Latent-ODE VAE with controls (see the module docstring).

    ``identify(x_ctx (B,N,dx), u_ctx (B,N,du)) -> Identification`` (linearisation at z_N).
    ``predict(x_ctx, u_ctx, x0 (B,dx), u_future (B,H,du), samples=K, solver) -> (K,B,H,dx)``.
    ``training_loss(x (B,N+H+1,dx), u, *, teacher_forcing (ignored), generator, noise_std)``.
    """

    kind: ClassVar[str] = "cnode_vae"
    predicts_from_x0: ClassVar[bool] = False  # z_0 comes from the whole context, x0 is not used

    def __init__(self, config: CNODEVAEConfig) -> None:
        super().__init__()
        c = config
        resolve_solver(c.solver, "rk4")
        self.config = c
        self.recognition = nn.GRU(c.obs_dim + c.action_dim, c.rnn_hidden, batch_first=True)
        self.to_stats = nn.Linear(c.rnn_hidden, 2 * c.latent_dim)
        self.field = field_mlp(c.latent_dim + c.action_dim, c.latent_dim, c.hidden, c.hidden_layers, c.field_init_scale)
        self.decoder = MLP(c.latent_dim, c.obs_dim, c.hidden, c.hidden_layers)

    # --- parts -----------------------------------------------------------------------------
    def posterior(self, x_ctx: torch.Tensor, u_ctx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z_0 | context): ``(mean (B,nz), logvar (B,nz))``; the GRU reads the context backwards."""
        check_window_inputs(x_ctx, u_ctx, self.config.obs_dim, self.config.action_dim)
        seq = torch.cat([x_ctx, u_ctx], dim=-1).flip(1)
        _, h_n = self.recognition(seq)  # (1, B, rnn_hidden)
        mean, logvar = self.to_stats(h_n[-1]).chunk(2, dim=-1)
        return mean, logvar

    def vector_field(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``f(z (B,nz), u (B,du)) -> dz/dt (B,nz)``."""
        return self.field(torch.cat([z, u], dim=-1))

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latents (..., nz) -> normalised states (..., dx)."""
        return self.decoder(z)

    # --- public contract -------------------------------------------------------------------
    def identify(self, x_ctx: torch.Tensor, u_ctx: torch.Tensor) -> Identification:
        c = self.config
        mean, logvar = self.posterior(x_ctx, u_ctx)
        z_now = rollout_field(self.vector_field, mean, u_ctx, c.dt, c.solver)[:, -1]
        return identification_of(linearise_field(self.vector_field, z_now, u_ctx[:, -1], c.dt), mean, logvar)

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
        """States after each future control ``(K, B, H, dx)``; ``samples=0`` -> mean z_0, K = 1.

        The latent ODE runs from z_0 through ``u_ctx`` (N steps) and ``u_future`` (H steps);
        ``x0`` is shape-checked only (see the module docstring).
        """
        c = self.config
        mean, logvar = self.posterior(x_ctx, u_ctx)
        batch, horizon = mean.shape[0], u_future.shape[1]
        check_future_inputs(x0, u_future, batch, c.obs_dim, c.action_dim)
        z0 = sample_embedding(mean, logvar, samples, generator)  # (K, B, nz)
        k = z0.shape[0]
        u_all = torch.cat([u_ctx, u_future], dim=1).repeat(k, 1, 1)
        z = rollout_field(self.vector_field, z0.reshape(k * batch, -1), u_all, c.dt, resolve_solver(solver, c.solver))
        return self.decoder(z[:, u_ctx.shape[1] :]).reshape(k, batch, horizon, c.obs_dim)

    def training_loss(
        self,
        x: torch.Tensor,
        u: torch.Tensor,
        *,
        teacher_forcing: float = 0.0,
        generator: torch.Generator | None = None,
        noise_std: float = 0.0,
    ) -> dict[str, torch.Tensor]:
        """Negative ELBO (per element) on windows ``x (B, T, dx)``, ``u (B, T, du)``, T = N+H+1.

        q(z_0) from the (noisy, ``noise_std``) context; one reparameterised z_0 per window; the
        latent ODE runs T-1 steps under ``u[:, :T-1]``; ``recon`` = MSE of the decoded
        ``z_0 … z_{T-1}`` against the clean ``x`` (all T states: context reconstruction and
        extrapolation, as in the latent ODE); ``future`` = the same MSE on ``x[:, N+1:]`` only
        (for monitoring); ``kl`` = KL(q ‖ N(0, I)) summed over z, mean over windows;
        ``loss = recon + beta·kl``. ``teacher_forcing`` is validated and ignored.
        """
        c = self.config
        n, total = c.context_len, c.context_len + c.horizon + 1
        check_window(x, u, total, c.obs_dim, c.action_dim, teacher_forcing)
        x_in = add_input_noise(x, noise_std, generator)
        mean, logvar = self.posterior(x_in[:, :n], u[:, :n])
        z0 = sample_embedding(mean, logvar, 1, generator)[0]
        z = rollout_field(self.vector_field, z0, u[:, : total - 1], c.dt, c.solver)
        x_hat = self.decoder(torch.cat([z0.unsqueeze(1), z], dim=1))  # (B, T, dx)
        sq_err = (x_hat - x) ** 2
        recon = sq_err.mean()
        future = sq_err[:, n + 1 :].mean()
        kl = standard_normal_kl(mean, logvar)
        return dict(loss=recon + c.beta * kl, recon=recon, kl=kl, future=future)
