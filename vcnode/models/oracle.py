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

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch

from vcnode.models.base import Identification, Model, check_window_inputs
from vcnode.models.cnode import check_future_inputs, check_window, identification_of, rollout_masks
from vcnode.models.config import config_from_dict
from vcnode.models.latent import DiscreteSystem, LatentHeads, LatentSystem, zoh_discretise
from vcnode.models.layers import MLP
from vcnode.models.solvers import matvec, rollout


@dataclass
class OracleConfig:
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

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "OracleConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        return config_from_dict(cls, data)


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
        for name in ("param_center", "param_scale"):
            values = list(getattr(c, name))
            if values and len(values) != c.param_dim:
                raise ValueError(f"{name} has {len(values)} entries; param_dim is {c.param_dim}")
        if bool(c.param_center) != bool(c.param_scale):
            raise ValueError("give both param_center and param_scale, or neither")
        if any(s == 0 for s in c.param_scale):
            raise ValueError(f"param_scale must be non-zero, got {list(c.param_scale)}")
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
        batch, dtype = x.shape[0], x.dtype
        disc = zoh_discretise(self.system(self.embedding(params, batch)))
        x_in = x
        if noise_std > 0:
            x_in = x + noise_std * torch.randn(x.shape, generator=generator, dtype=dtype, device=x.device)
        z_true = self.encoder(x_in)  # (B, T, nz)
        predicted, use_true = rollout_masks(batch, c.context_len, total, teacher_forcing, generator, x.device)
        z_pred = _forced_recurrence(disc, z_true, u[:, : total - 1], use_true)  # (B, T-1, nz)

        mask = predicted.unsqueeze(-1)
        z_dec = torch.cat([z_true[:, :1], torch.where(mask, z_pred, z_true[:, 1:])], dim=1)
        sq_err = (self.decoder(z_dec) - x) ** 2
        w_pred = torch.cat([predicted.new_zeros(batch, 1), predicted], dim=1).to(dtype).unsqueeze(-1)
        recon = (sq_err * w_pred).sum() / (w_pred.sum() * c.obs_dim)
        autoencoder = (sq_err * (1.0 - w_pred)).sum() / ((1.0 - w_pred).sum() * c.obs_dim)
        weight = predicted.to(dtype).unsqueeze(-1)
        latent = ((z_pred - z_true[:, 1:].detach()) ** 2 * weight).sum() / (weight.sum() * c.latent_dim)
        loss = recon + c.autoencoder_weight * autoencoder + c.latent_weight * latent
        return dict(loss=loss, recon=recon, kl=recon.new_zeros(()), autoencoder=autoencoder, latent=latent)


def _forced_recurrence(
    disc: DiscreteSystem, z_true: torch.Tensor, u: torch.Tensor, use_true: torch.Tensor
) -> torch.Tensor:
    """``z_{t+1} = A_d z_t + B_d u_t + o_d`` from ``z_true[:, 0]``; after each step the next input is
    ``z_true[:, t+1]`` where ``use_true[:, t]``. ``z_true (B, T, nz)``, ``u (B, T-1, du)`` -> (B, T-1, nz)."""
    drive = torch.einsum("bij,bkj->bki", disc.B_d, u) + disc.o_d.unsqueeze(1)
    z, preds = z_true[:, 0], []
    for t in range(u.shape[1]):
        z_next = matvec(disc.A_d, z) + drive[:, t]
        preds.append(z_next)
        z = torch.where(use_true[:, t : t + 1], z_true[:, t + 1], z_next)
    return torch.stack(preds, dim=1)
