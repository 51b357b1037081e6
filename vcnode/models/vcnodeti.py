"""VCNODETI: variational controlled neural ODE for time-invariant dynamics (the paper's Sec. 3.1).

Pipeline (normalised units; N context pairs, any N from 1 to ``context_len``, H future controls)::

    z_1..z_N      = φ_enc(x_1..x_N)                       MLP dx -> nz (4 × 128, ReLU)
    μ_d, logσ²_d  = BiLSTM((z, u)_1..N)                   2 layers, 32 per direction
                                                          (context_standardize: also std(z)_1..N)
                    (+ MLP(window_fit(x, u)))             context_lsq: the window's least-squares
                                                          rates (window_fit.py), 2 × 64
    d             ~ N(μ_d, σ²_d)                          reparameterised; prior N(0, I)
    d             = φ_dynamics(d)                         optional MLP (4 × 128)
    Δ, B, o       = heads(d)                              Δ full or rank one r vᵀ
    z_{N+1..N+H}  = ODESolve(z_N = φ_enc(x0), F=Δ/dt, G=B/dt, c=o/dt, u_{N..N+H-1})
    x_t           = φ_dec(z_t)                            MLP nz -> dx (4 × 128, ReLU)

With ``state_inclusive`` the encoder is ``z = [x, ψ(x)]`` (ψ the MLP, nz − dx features) and the
decoder the first dx coordinates of z (exact, linear).

The deviation Δ is the forward-Euler deviation from identity: the Euler discrete matrix is
``A = I + Δ``, the continuous generator ``F = Δ/dt``, and the zero-order-hold matrices
``[A_d B_d o_d] = expm([[F, G, c], [0, 0, 0]]·dt)`` (``latent.py``) are what ``identify`` returns
and MPC plans with. Controls are not encoded (B acts on the normalised action directly).

Window length. ``identify``/``posterior``/``predict`` read a context of any length K = N in
``1..context_len`` (all windows of a call share K; outside that range: ``ValueError`` naming K):
the LSTM runs over the K pairs it is given, and the window fit over their K − 1 transitions (K = 1:
its "no information" features, ``window_fit.no_information``). At K = ``context_len`` nothing
changes. ``training_loss(..., context_steps=K)`` identifies from the last K context steps
``x[:, N-K:N]`` (the rollout and its terms are unchanged); ``TrainConfig.random_context`` draws K
per batch part.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import nn

from vcnode.models.base import (
    Identification, Model, add_input_noise, check_context_steps, check_future_inputs, check_param_normalisation,
    check_window, check_window_inputs, identification_of, sample_embedding, standard_normal_kl,
)
from vcnode.models.config import VCNODETIConfig
from vcnode.models.latent import LatentHeads, LatentSystem, zoh_discretise_taylor
from vcnode.models.layers import MLP, DynamicsEncoder, StateInclusiveEncoder, coordinate_decoder, train_forward
from vcnode.models.rollout_loss import rollout_masks, rollout_terms
from vcnode.models.solvers import rollout
from vcnode.models.window_fit import window_fit, window_fit_dim

#: width and depth of the MLP that reads the window's least-squares fit (``context_lsq``)
FIT_HIDDEN, FIT_LAYERS = 64, 2


def standardize_context(z: torch.Tensor, eps: float = 1e-4) -> torch.Tensor:
    """Context latents ``z (B, N, nz)`` centred on their window mean and divided by one scalar per
    window, the RMS distance from that mean (``sqrt(ms + eps²)``): ``(B, N, nz)``, RMS ≈ 1.
    A linear system's Δ is unchanged by such a shift and isotropic scaling of its trajectory."""
    centred = z - z.mean(dim=1, keepdim=True)
    scale = torch.sqrt((centred ** 2).sum(dim=-1).mean(dim=1) + eps ** 2)  # (B,)
    return centred / scale[:, None, None]


class VCNODETI(Model):
    """Variational controlled neural ODE, time-invariant (see the module docstring).

    ``identify(x_ctx (B,N,dx), u_ctx (B,N,du)) -> Identification`` (A_d etc. for the mean d).
    ``predict(x_ctx, u_ctx, x0 (B,dx), u_future (B,H,du), samples=K, solver) -> (K,B,H,dx)``.
    ``training_loss(x (B,N+H+1,dx), u (B,N+H+1,du), *, teacher_forcing, generator, noise_std)``.

    A is the discrete-time forward-Euler matrix ``A = I + Δ``; the continuous-time generator is
    ``F = Δ/dt``; zero-order hold gives ``A_d = e^{F dt} = e^{Δ}`` (and ``B_d``, ``o_d`` from the
    same block matrix exponential).
    """

    kind: ClassVar[str] = "vcnodeti"
    #: identifies from any context length 1..context_len, and trains on one (``training_loss(context_steps=)``)
    variable_context: ClassVar[bool] = True

    def __init__(self, config: VCNODETIConfig) -> None:
        super().__init__()
        self.config = config
        c = config
        if c.state_inclusive:  # z = [x, ψ(x)], decoded exactly: no reconstruction floor
            self.encoder = StateInclusiveEncoder(c.obs_dim, c.latent_dim, c.hidden, c.hidden_layers)
            self.decoder = coordinate_decoder(c.latent_dim, c.obs_dim)
        else:
            self.encoder = MLP(c.obs_dim, c.latent_dim, c.hidden, c.hidden_layers)
            self.decoder = MLP(c.latent_dim, c.obs_dim, c.hidden, c.hidden_layers)
        context_dim = (2 if c.context_standardize else 1) * c.latent_dim + c.action_dim
        self.dynamics_encoder = DynamicsEncoder(context_dim, c.embed_dim, c.lstm_hidden, c.lstm_layers)
        self.phi_dynamics = MLP(c.embed_dim, c.embed_dim, c.hidden, c.hidden_layers) if c.phi_dynamics else nn.Identity()
        self.heads = LatentHeads(c.embed_dim, c.latent_dim, c.action_dim, c.rank_one, c.delta_init_scale,
                                 offset=c.latent_offset)
        if c.context_lsq:
            self.fit_net = MLP(window_fit_dim(c.obs_dim, c.action_dim), 2 * c.embed_dim, FIT_HIDDEN, FIT_LAYERS)
            nn.init.zeros_(self.fit_net[-1].weight)
            nn.init.zeros_(self.fit_net[-1].bias)
        if c.param_weight < 0:
            raise ValueError(f"param_weight must be >= 0, got {c.param_weight}")
        if c.param_weight > 0:
            if c.param_dim <= 0 or not c.param_center:
                raise ValueError("param_weight > 0 needs param_dim > 0 and param_center, param_scale of that length")
            check_param_normalisation(c.param_dim, list(c.param_center), list(c.param_scale))
            self.param_head = nn.Linear(c.embed_dim, c.param_dim)

    # --- parts -----------------------------------------------------------------------------
    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """States (..., dx) -> latents (..., nz)."""
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latents (..., nz) -> states (..., dx)."""
        return self.decoder(z)

    def posterior(self, x_ctx: torch.Tensor, u_ctx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(d | context): ``(mean (B,E), logvar (B,E))`` from the encoded context ``x_ctx (B,K,dx)``,
        ``u_ctx (B,K,du)``, any K in ``1..context_len`` (else ``ValueError`` naming K)."""
        c = self.config
        check_window_inputs(x_ctx, u_ctx, c.obs_dim, c.action_dim, max_steps=c.context_len)
        return self._posterior_from_latents(self.encoder(x_ctx), u_ctx, x_ctx)

    def _posterior_from_latents(
        self, z_ctx: torch.Tensor, u_ctx: torch.Tensor, x_ctx: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """q(d) from the context latents ``z_ctx (B,N,nz)`` and, with ``context_lsq`` (which needs
        them), the clean observations ``x_ctx (B,N,dx)`` (through :func:`window_fit`)."""
        c = self.config
        if c.context_standardize:
            z_ctx = torch.cat([z_ctx, standardize_context(z_ctx)], dim=-1)
        mean, logvar = self.dynamics_encoder(torch.cat([z_ctx, u_ctx], dim=-1))
        if c.context_lsq:
            if x_ctx is None:
                raise ValueError("context_lsq: the posterior needs the context observations x_ctx")
            extra_mean, extra_logvar = self.fit_net(window_fit(x_ctx, u_ctx, c.dt)).chunk(2, dim=-1)
            mean, logvar = mean + extra_mean, logvar + extra_logvar
        return mean, logvar

    def system(self, d: torch.Tensor) -> LatentSystem:
        """Embedding d (..., E) -> latent system with ``delta (..., nz, nz)``, ``b``, ``o``."""
        delta, b, o = self.heads(self.phi_dynamics(d))
        return LatentSystem(delta, b, o, self.config.dt)

    # --- public contract -------------------------------------------------------------------
    def identify(self, x_ctx: torch.Tensor, u_ctx: torch.Tensor) -> Identification:
        mean, logvar = self.posterior(x_ctx, u_ctx)
        return identification_of(self.system(mean), mean, logvar)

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
        """States after each future control, ``(K, B, H, dx)``; ``samples=0`` -> posterior mean, K=1."""
        c = self.config
        mean, logvar = self.posterior(x_ctx, u_ctx)
        batch = mean.shape[0]
        check_future_inputs(x0, u_future, batch, c.obs_dim, c.action_dim)
        d = sample_embedding(mean, logvar, samples, generator)  # (K, B, E)
        k = d.shape[0]
        sys = self.system(d).flatten_samples()
        z0 = self.encoder(x0).repeat(k, 1)
        z = rollout(sys, z0, u_future.repeat(k, 1, 1), solver)  # (K·B, H, nz)
        return self.decoder(z).reshape(k, batch, u_future.shape[1], c.obs_dim)

    def training_loss(
        self,
        x: torch.Tensor,
        u: torch.Tensor,
        *,
        teacher_forcing: float = 0.0,
        generator: torch.Generator | None = None,
        noise_std: float = 0.0,
        params: torch.Tensor | None = None,
        context_steps: int | None = None,
    ) -> dict[str, torch.Tensor]:
        """Negative ELBO (per element) on windows ``x (B, T, dx)``, ``u (B, T, du)``, T = N+H+1.

        - Inputs: x plus N(0, noise_std²) noise (augmentation; targets stay clean; u is exact).
        - Context: the (noisy) encoded ``x[:, :N]`` with ``u[:, :N]`` -> q(d); one reparameterised d
          per window; ``kl`` = KL(q ‖ N(0, I)) summed over d, averaged over windows.
          ``context_steps=K`` (1..N; None: N, today's loss bit for bit): q(d) reads only the last
          K context steps ``x[:, N-K:N], u[:, N-K:N]`` (a shorter window, as ``identify`` gets one);
          no extra draw, the rest of the loss unchanged.
        - Rollout: per window a start ``s ~ U{0..N}`` (``generator``); the latent recurrence (ZOH,
          the ``exact`` solver's matrices, by ``latent.zoh_discretise_taylor``) runs from ``z_s = enc(x_s)`` through
          step T-1; after the start each next latent is, with probability ``teacher_forcing``
          (per step and window), replaced by the encoded true state. Vectorised: before ``s``
          the true encodings are carried and masked out of the loss.
        - ``recon``: MSE of the decoded predictions against ``x[:, s+1:T]`` (the Gaussian
          log-likelihood with fixed variance up to scale and constant).
        - ``autoencoder``: MSE(dec(enc(x_t)), x_t) on the states outside the rollout (t <= s),
          which keeps the latent decodable; with ``recon`` it is one decoder pass over T
          latents per window (the states' distribution does not depend on t, so this random
          subset costs nothing extra and covers the same states).
        - ``latent``: MSE(predicted z_t, enc(x_t)) over the rolled-out steps.
        - ``param`` (only with ``param_weight > 0``, which needs ``params (B, P)``, the windows' raw
          physical parameters): MSE of ``param_head(d)`` against ``(params − param_center) /
          param_scale``, with the same sampled d the rollout uses (so d must be precise where
          the head reads it); added as ``param_weight·param``.
        - ``loss = recon + beta·kl + autoencoder_weight·autoencoder + latent_weight·latent``.

        The rollout terms are :func:`vcnode.models.rollout_loss.rollout_terms` (shared with the
        oracle). The draws (noise, embedding, masks) come first, in that order, so the encodings
        that no gradient reaches (after the start and not teacher-forced: only the detached
        ``latent`` term reads them) are computed without autograd (:meth:`_encode_for_loss`).
        """
        c = self.config
        n, total = c.context_len, c.context_len + c.horizon + 1
        check_window(x, u, total, c.obs_dim, c.action_dim, teacher_forcing)
        k = n if context_steps is None else int(context_steps)
        check_context_steps(k, n)
        batch = x.shape[0]
        noisy = add_input_noise(x, noise_std, generator)
        stats = self.dynamics_encoder.to_stats.weight
        eps = torch.randn((1, batch, c.embed_dim), generator=generator, dtype=stats.dtype, device=stats.device)
        predicted, use_true = rollout_masks(batch, n, total, teacher_forcing, generator, x.device)
        z_true = self._encode_for_loss(noisy, use_true)  # (B, T, nz)
        mean, logvar = self._posterior_from_latents(z_true[:, n - k:n], u[:, n - k:n], x[:, n - k:n])
        d = (mean + torch.exp(0.5 * logvar) * eps)[0]  # sample_embedding(mean, logvar, 1, generator) on eps
        disc = zoh_discretise_taylor(self.system(d))
        terms = rollout_terms(disc, z_true, x, u, self.decoder, predicted, use_true)
        recon, autoencoder, latent = terms["recon"], terms["autoencoder"], terms["latent"]
        kl = standard_normal_kl(mean, logvar)
        loss = recon + c.beta * kl + c.autoencoder_weight * autoencoder + c.latent_weight * latent
        out = dict(loss=loss, recon=recon, kl=kl, autoencoder=autoencoder, latent=latent)
        if c.param_weight > 0:
            out["param"] = self.param_error(d, params)
            out["loss"] = loss + c.param_weight * out["param"]
        return out

    def _encode_for_loss(self, x: torch.Tensor, use_true: torch.Tensor) -> torch.Tensor:
        """``enc(x (B, T, dx)) -> (B, T, nz)`` for the loss, given its teacher-forcing mask
        ``use_true (B, T-1)``: the states a gradient reaches (the context, the start and before
        it, the forced ones: ``use_true[:, t-1]``) through autograd, the others without it."""
        n = self.config.context_len
        batch, total, dx = x.shape
        needed = torch.ones(batch, total, dtype=torch.bool, device=x.device)
        needed[:, 1:] = use_true
        needed[:, :n] = True
        if not torch.is_grad_enabled() or bool(needed.all()):
            return train_forward(self.encoder, x)
        flat, need = x.reshape(batch * total, dx), needed.reshape(-1)
        keep, rest = need.nonzero().squeeze(1), (~need).nonzero().squeeze(1)
        with torch.no_grad():
            z = flat.new_empty(batch * total, self.config.latent_dim)
            z[rest] = train_forward(self.encoder, flat[rest])
        return z.index_put((keep,), train_forward(self.encoder, flat[keep])).reshape(batch, total, -1)

    @property
    def trains_on_params(self) -> bool:
        """True when ``training_loss`` needs the windows' true parameters (``param_weight > 0``)."""
        return self.config.param_weight > 0

    def param_error(self, d: torch.Tensor, params: torch.Tensor | None) -> torch.Tensor:
        """MSE of ``param_head(d (B, E))`` against the normalised raw ``params (B, P)``."""
        c = self.config
        if params is None:
            raise ValueError("param_weight > 0: training_loss needs params (B, P), the windows' true parameters")
        if params.ndim != 2 or params.shape != (d.shape[0], c.param_dim):
            raise ValueError(f"params must be ({d.shape[0]}, {c.param_dim}); got {tuple(params.shape)}")
        center = torch.as_tensor(c.param_center, dtype=d.dtype)
        scale = torch.as_tensor(c.param_scale, dtype=d.dtype)
        return ((self.param_head(d) - (params.to(d.dtype) - center) / scale) ** 2).mean()
