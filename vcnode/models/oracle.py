"""Oracle: the upper bound of VCNODETI, with the dynamics embedding computed from the TRUE parameters.

Same latent linear structure as :mod:`vcnode.models.vcnodeti` (state encoder, heads ``Δ, B, o``,
zero-order hold, decoder), but the embedding comes deterministically from the instance's
physical parameters instead of the LSTM dynamics encoder::

    p_n  = (params - param_center) / param_scale        true parameters, normalised
    d    = φ_params(p_n)                                MLP P -> E (hidden_layers × hidden)
    Δ, B, o = heads(d);  z_{N+k} from z_N = φ_enc(x0) by ZOH;  x = φ_dec(z)

It shows how well the latent linear model could predict if identification were perfect.

**Passing the parameters.** Every public method takes a keyword ``params (B, P)``: raw physical
values in the column order of ``system.param_names`` (pendulum: g, m, l), one row per window or
context. For windowed data that is ``dataset.params[windows.instance]``. Training code calls
``model.training_loss(x, u, params=p, teacher_forcing=..., generator=..., noise_std=...)`` (the
other models do not take ``params``: pass it only when ``model.kind == "oracle"``, or check
``getattr(model, "needs_params", False)``). ``Predictor`` does not pass params, so evaluation
calls ``model.identify/predict`` directly in normalised units. Set ``param_center`` to the
system's nominal values and ``param_scale`` to ``0.3 · nominal`` (the randomisation std), so
``p_n`` is about N(0, 1); empty lists mean the params arrive already normalised.
The context ``x_ctx, u_ctx`` is shape-checked and otherwise unused. ``d_logvar`` is ``-inf``
(the embedding is exact: std 0) and ``kl`` is 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import torch

from vcnode.models.base import (
    Identification, Model, SavedConfig, add_input_noise, check_future_inputs, check_param_normalisation, check_window,
    check_window_inputs, identification_of,
)
from vcnode.models.latent import LatentHeads, LatentSystem, zoh_discretise
from vcnode.models.layers import MLP
from vcnode.models.rollout_loss import latent_rollout_loss
from vcnode.models.solvers import rollout


@dataclass
class OracleConfig(SavedConfig):
    """Architecture and loss settings of :class:`Oracle` (saved in every checkpoint)."""

    obs_dim: int
    """dx: size of one normalised observation (pendulum: 3)."""
    action_dim: int
    """du: size of one normalised action."""
    param_dim: int = 3
    """P: number of physical parameters (pendulum: g, m, l)."""
    dt: float = 0.05
    """Control / sample period in seconds (F = Δ/dt)."""
    latent_dim: int = 16
    """nz: size of the encoded state z."""
    embed_dim: int = 16
    """E: size of the dynamics embedding d = φ_params(p_n)."""
    hidden: int = 128
    """Width of the encoder, decoder and φ_params hidden layers."""
    hidden_layers: int = 4
    """Number of hidden layers of those MLPs."""
    rank_one: bool = False
    """If true, Δ = r vᵀ (as VCNODETI)."""
    delta_init_scale: float = 0.01
    """Initial weight scale of the Δ head (A ≈ I at the start)."""
    context_len: int = 30
    """N: context length of a window (the rollout start is drawn from 0..N, as VCNODETI)."""
    horizon: int = 30
    """H: predicted steps after the current state (window length N + H + 1)."""
    autoencoder_weight: float = 1.0
    """Weight of MSE(dec(enc(x)), x) on the states outside the rollout (as VCNODETI)."""
    latent_weight: float = 0.0
    """Weight of MSE(predicted z_t, enc(x_t)) on the rolled-out steps (0 = off)."""
    param_center: list[float] = field(default_factory=list)
    """Subtracted from the raw params (set to the system's nominal); empty = already normalised."""
    param_scale: list[float] = field(default_factory=list)
    """Divides the centred params (set to 0.3 · nominal); empty = already normalised."""


class Oracle(Model):
    """VCNODETI's latent linear model driven by the true parameters (see the module docstring).

    ``identify(x_ctx, u_ctx, *, params (B,P)) -> Identification``.
    ``predict(x_ctx, u_ctx, x0 (B,dx), u_future (B,H,du), samples, solver, *, params) -> (K,B,H,dx)``
    (deterministic: K = max(samples, 1) identical copies).
    ``training_loss(x (B,N+H+1,dx), u, *, params (B,P), teacher_forcing, generator, noise_std)``.
    """

    kind: ClassVar[str] = "oracle"
    needs_params: ClassVar[bool] = True

    def __init__(self, config: OracleConfig) -> None:
        super().__init__()
        c = config
        check_param_normalisation(c.param_dim, list(c.param_center), list(c.param_scale))
        self.config = c
        self.encoder = MLP(c.obs_dim, c.latent_dim, c.hidden, c.hidden_layers)
        self.decoder = MLP(c.latent_dim, c.obs_dim, c.hidden, c.hidden_layers)
        self.param_net = MLP(c.param_dim, c.embed_dim, c.hidden, c.hidden_layers)
        self.heads = LatentHeads(c.embed_dim, c.latent_dim, c.action_dim, c.rank_one, c.delta_init_scale)

    # --- parts -----------------------------------------------------------------------------
    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """States (..., dx) -> latents (..., nz)."""
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latents (..., nz) -> states (..., dx)."""
        return self.decoder(z)

    def embedding(self, params: torch.Tensor | None, batch: int) -> torch.Tensor:
        """Raw params ``(B, P)`` -> embedding ``d (B, E)``; a missing or misshapen one raises ``ValueError``."""
        c = self.config
        if params is None:
            raise ValueError(
                "the oracle needs params=(B, P): the true physical parameters per window "
                "(raw units, columns system.param_names), e.g. dataset.params[windows.instance]"
            )
        if params.shape != (batch, c.param_dim):
            raise ValueError(f"params must be ({batch}, {c.param_dim}); got {tuple(params.shape)}")
        p = params.to(dtype=next(self.parameters()).dtype)
        if c.param_center:
            p = (p - p.new_tensor(c.param_center)) / p.new_tensor(c.param_scale)
        return self.param_net(p)

    def system(self, d: torch.Tensor) -> LatentSystem:
        """Embedding ``d (B, E)`` -> latent system (``delta (B,nz,nz)``, ``b``, ``o``)."""
        delta, b, o = self.heads(d)
        return LatentSystem(delta, b, o, self.config.dt)

    # --- public contract -------------------------------------------------------------------
    def identify(
        self, x_ctx: torch.Tensor, u_ctx: torch.Tensor, *, params: torch.Tensor | None = None
    ) -> Identification:
        check_window_inputs(x_ctx, u_ctx, self.config.obs_dim, self.config.action_dim)
        d = self.embedding(params, x_ctx.shape[0])
        return identification_of(self.system(d), d, torch.full_like(d, float("-inf")))

    def predict(
        self,
        x_ctx: torch.Tensor,
        u_ctx: torch.Tensor,
        x0: torch.Tensor,
        u_future: torch.Tensor,
        samples: int = 0,
        solver: str = "exact",
        generator: torch.Generator | None = None,
        *,
        params: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """States after each future control ``(K, B, H, dx)``; K = max(samples, 1) identical copies."""
        c = self.config
        check_window_inputs(x_ctx, u_ctx, c.obs_dim, c.action_dim)
        batch = x_ctx.shape[0]
        check_future_inputs(x0, u_future, batch, c.obs_dim, c.action_dim)
        if samples < 0:
            raise ValueError(f"samples must be >= 0, got {samples}")
        sys = self.system(self.embedding(params, batch))
        z = rollout(sys, self.encoder(x0), u_future, solver)
        x = self.decoder(z)
        return x.unsqueeze(0).expand(max(samples, 1), *x.shape)

    def training_loss(
        self,
        x: torch.Tensor,
        u: torch.Tensor,
        *,
        params: torch.Tensor | None = None,
        teacher_forcing: float = 0.0,
        generator: torch.Generator | None = None,
        noise_std: float = 0.0,
    ) -> dict[str, torch.Tensor]:
        """VCNODETI's loss without the KL: random start ``s ~ U{0..N}``, teacher-forced ZOH rollout
        from ``enc(x_s)`` to step T-1; ``recon`` (MSE on the rolled-out steps), ``autoencoder``
        (MSE of dec(enc(x_t)) for t <= s), ``latent``; ``loss = recon + autoencoder_weight ·
        autoencoder + latent_weight · latent``; ``kl`` = 0. ``params (B, P)`` raw, required."""
        c = self.config
        total = c.context_len + c.horizon + 1
        check_window(x, u, total, c.obs_dim, c.action_dim, teacher_forcing)
        disc = zoh_discretise(self.system(self.embedding(params, x.shape[0])))
        z_true = self.encoder(add_input_noise(x, noise_std, generator))  # (B, T, nz)
        terms = latent_rollout_loss(disc, z_true, x, u, self.decoder, c.context_len, teacher_forcing, generator)
        recon, autoencoder, latent = terms["recon"], terms["autoencoder"], terms["latent"]
        loss = recon + c.autoencoder_weight * autoencoder + c.latent_weight * latent
        return dict(loss=loss, recon=recon, kl=recon.new_zeros(()), autoencoder=autoencoder, latent=latent)
