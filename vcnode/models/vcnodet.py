"""VCNODET: variational controlled neural ODE for time-variant dynamics (the paper's Sec. 3.2).

A VRNN (Chung et al. 2015) whose latent variable is the *dynamics* ``d_t`` rather than the
state: the system is re-identified at every step. Indexing: ``d_t`` governs the step that
*produces* ``z_t``, i.e. ``(z_{t-1}, u_{t-1}) -> z_t`` (as in the paper's loss, where the
posterior sees ``x_{≤t}`` and the prior ``x_{<t}``)::

    z_t             = φ_enc(x_t)                                     MLP dx -> nz (4 × 128)
    h_0             = GRU([z_0, u_0, 0], 0)
    p(d_t | h_{t-1}) = N(prior(h_{t-1}))                             prior: MLP
    q(d_t | h_{t-1}, z_t) = N(posterior([h_{t-1}, z_t]))             posterior: MLP
    d_t             ~ q (training, context) or p (generation)
    Δ_t, B_t, o_t   = heads(φ_dynamics(d_t))                         the VCNODETI heads
    ẑ_t             = ODESolve(z_{t-1}, F_t = Δ_t/dt, G_t, c_t, u_{t-1}) over one period
    h_t             = GRU([z_t, u_t, d_t], h_{t-1})                  z_t: observed or predicted
    x_t             ≈ φ_dec(ẑ_t)

``h_{t-1}`` already holds ``z_{t-1}`` and ``u_{t-1}``, the inputs of step t, so the prior predicts
the step's dynamics from the whole past, and the posterior additionally sees its outcome ``z_t``
(the current input). (A "posterior" ``q(d_t | h_{t-1}, z_t, u_t)`` driving ``z_t -> z_{t+1}`` would
hold exactly the information of this prior and never see its step's outcome; indexed as here, the
posterior is a true inference network and the KL a real bound term.)

- ``training_loss``: the per-step VRNN bound over the window,
  ``Σ_t KL(q_t ‖ p_t) + reconstruction of x_t`` (see :meth:`VCNODET.training_loss`).
- ``identify``: filters the context with posterior means and returns the **last step's** system
  (``d_{N-1}``, the step ``x_{N-2} -> x_{N-1}``), ZOH-discretised, with its eigenvalues.
- ``predict``: filters the context and the current state ``x0`` (posterior), then generates:
  ``d`` from the prior, ``h`` advanced with the predicted ``z`` (K samples, or means for K = 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from vcnode.models.base import (
    Identification, Model, SavedConfig, add_input_noise, check_future_inputs, check_window, check_window_inputs,
    identification_of,
)
from vcnode.models.latent import LatentHeads, LatentSystem
from vcnode.models.layers import MLP
from vcnode.models.solvers import SOLVERS, matvec, rollout


@dataclass
class VCNODETConfig(SavedConfig):
    """Architecture and loss settings of :class:`VCNODET` (saved in every checkpoint)."""

    obs_dim: int
    """dx: size of one normalised observation (pendulum: 3)."""
    action_dim: int
    """du: size of one normalised action (0 for uncontrolled systems)."""
    dt: float = 0.05
    """Control / sample period in seconds (F_t = Δ_t/dt)."""
    latent_dim: int = 16
    """nz: size of the encoded state z."""
    embed_dim: int = 16
    """E: size of the per-step dynamics embedding d_t."""
    hidden: int = 128
    """Width of the encoder, decoder and φ_dynamics hidden layers."""
    hidden_layers: int = 4
    """Number of hidden layers of those MLPs (the paper: 4 of 128, ReLU)."""
    rnn_hidden: int = 64
    """Size of the GRU state h_t."""
    stat_hidden: int = 64
    """Width of the prior and posterior MLPs (h -> mean, logvar of d)."""
    stat_layers: int = 2
    """Number of hidden layers of the prior and posterior MLPs."""
    rank_one: bool = False
    """If true, Δ_t = r vᵀ (as VCNODETI)."""
    phi_dynamics: bool = True
    """If true, d_t passes through an MLP before the heads (as VCNODETI)."""
    delta_init_scale: float = 0.01
    """Initial weight scale of the Δ head (A ≈ I at the start)."""
    context_len: int = 30
    """N: observed (x, u) pairs before the current state."""
    horizon: int = 30
    """H: predicted steps after the current state (window length N + H + 1)."""
    beta: float = 1e-3
    """Weight of Σ_t KL(q_t ‖ p_t) (nats per window) against the per-element MSE."""
    autoencoder_weight: float = 1.0
    """Weight of MSE(dec(enc(x_t)), x_t) over all window states."""
    train_solver: str = "exact"
    """Per-step discretisation in ``training_loss``: "exact" (ZOH, as ``predict``'s default; one
    ``matrix_exp`` per window and step, whose backward dominates the cost) or "euler"
    (``A = I + Δ``, the paper's choice; several times faster; then predict with ``solver="euler"``)."""
    generation_weight: float = 0.0
    """Weight of an extra free-running term: MSE of ``predict``'s prior rollout (from the filtered
    state at x_N) on ``x[:, N+1:]``. 0 = the paper's loss only."""


@dataclass
class FilterResult:
    """What :meth:`VCNODET.filter` returns for a sequence of M observed steps (M-1 transitions).

    ``z_pred (B, M-1, nz)``: ẑ_1..ẑ_{M-1} (``(B, 0, nz)`` when ``score=False`` skipped them);
    ``kl (B, M-1)``: KL(q_t ‖ p_t) per step (nats);
    ``post_mean, post_logvar (B, M-1, E)``: q(d_t); ``h (B, M, rnn_hidden)``: h_0..h_{M-1}
    (``h_t`` has consumed ``z_t, u_t, d_t``).
    """

    z_pred: torch.Tensor
    kl: torch.Tensor
    post_mean: torch.Tensor
    post_logvar: torch.Tensor
    h: torch.Tensor


def gaussian_kl(
    q_mean: torch.Tensor, q_logvar: torch.Tensor, p_mean: torch.Tensor, p_logvar: torch.Tensor
) -> torch.Tensor:
    """KL(N(q) ‖ N(p)) of diagonal Gaussians, summed over the last axis (nats); ≥ 0."""
    return 0.5 * (p_logvar - q_logvar + (q_logvar.exp() + (q_mean - p_mean) ** 2) / p_logvar.exp() - 1.0).sum(-1)


class VCNODET(Model):
    """Time-variant VCNODE: a VRNN over per-step dynamics embeddings (see the module docstring).

    ``identify(x_ctx (B,N,dx), u_ctx (B,N,du)) -> Identification`` (the last step's system).
    ``predict(x_ctx, u_ctx, x0 (B,dx), u_future (B,H,du), samples=K, solver) -> (K,B,H,dx)``.
    ``training_loss(x (B,N+H+1,dx), u (B,N+H+1,du), *, teacher_forcing, generator, noise_std)``.
    """

    kind: ClassVar[str] = "vcnodet"

    def __init__(self, config: VCNODETConfig) -> None:
        super().__init__()
        c = config
        if c.train_solver not in SOLVERS:
            raise ValueError(f"unknown train_solver {c.train_solver!r}; choose one of {sorted(SOLVERS)}")
        self.config = c
        self.encoder = MLP(c.obs_dim, c.latent_dim, c.hidden, c.hidden_layers)
        self.decoder = MLP(c.latent_dim, c.obs_dim, c.hidden, c.hidden_layers)
        self.cell = nn.GRUCell(c.latent_dim + c.action_dim + c.embed_dim, c.rnn_hidden)
        self.prior_net = MLP(c.rnn_hidden, 2 * c.embed_dim, c.stat_hidden, c.stat_layers)
        self.posterior_net = MLP(c.rnn_hidden + c.latent_dim, 2 * c.embed_dim, c.stat_hidden, c.stat_layers)
        self.phi_dynamics = (
            MLP(c.embed_dim, c.embed_dim, c.hidden, c.hidden_layers) if c.phi_dynamics else nn.Identity()
        )
        self.heads = LatentHeads(c.embed_dim, c.latent_dim, c.action_dim, c.rank_one, c.delta_init_scale)

    # --- parts -----------------------------------------------------------------------------
    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """States (..., dx) -> latents (..., nz)."""
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latents (..., nz) -> states (..., dx)."""
        return self.decoder(z)

    def system(self, d: torch.Tensor) -> LatentSystem:
        """Embedding ``d (B, E)`` -> latent system (``delta (B,nz,nz)``, ``b``, ``o``)."""
        delta, b, o = self.heads(self.phi_dynamics(d))
        return LatentSystem(delta, b, o, self.config.dt)

    def prior(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """p(d_t | h_{t-1}): ``(mean, logvar)``, each (B, E)."""
        mean, logvar = self.prior_net(h).chunk(2, dim=-1)
        return mean, logvar

    def posterior(self, h: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(d_t | h_{t-1}, z_t): ``(mean, logvar)``, each (B, E)."""
        mean, logvar = self.posterior_net(torch.cat([h, z], dim=-1)).chunk(2, dim=-1)
        return mean, logvar

    def _advance(self, h: torch.Tensor, z: torch.Tensor, u: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        return self.cell(torch.cat([z, u, d], dim=-1), h)

    def _step(self, z: torch.Tensor, u: torch.Tensor, d: torch.Tensor, solver: str) -> torch.Tensor:
        """One period of the latent system of ``d``: ``z (B,nz)``, ``u (B,du)`` -> (B, nz).

        ``"euler"`` is computed directly as ``(I + Δ) z + B u + o`` (what the solver module's
        Euler gives, without its per-call overhead); other names go through ``rollout``."""
        sys = self.system(d)
        if solver == "euler":
            return z + matvec(sys.delta, z) + matvec(sys.b, u) + sys.o
        return rollout(sys, z, u.unsqueeze(1), solver)[:, 0]

    @staticmethod
    def _draw(
        mean: torch.Tensor, logvar: torch.Tensor, sample: bool, generator: torch.Generator | None
    ) -> torch.Tensor:
        if not sample:
            return mean
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        return mean + torch.exp(0.5 * logvar) * eps

    def filter(
        self,
        z_obs: torch.Tensor,
        u: torch.Tensor,
        *,
        use_true: torch.Tensor | None = None,
        sample: bool = False,
        generator: torch.Generator | None = None,
        solver: str = "exact",
        score: bool = True,
    ) -> FilterResult:
        """Run the VRNN with the posterior over observed latents ``z_obs (B, M, nz)``, ``u (B, M, du)``.

        Step t = 1..M-1 draws ``d_t ~ q(d_t | h_{t-1}, z_obs_t)`` (its mean unless ``sample``),
        predicts ``ẑ_t`` from the step input ``z_in_{t-1}`` and then continues with
        ``z_in_t = z_obs_t`` where ``use_true[:, t]`` (default everywhere) else ``ẑ_t``.
        ``score=False`` (identify, predict) skips the predictions that feed nothing but the loss:
        then ``z_pred`` is empty unless some step follows its own prediction.
        """
        batch, m = z_obs.shape[0], z_obs.shape[1]
        if use_true is None:
            use_true = torch.ones(batch, m, dtype=torch.bool, device=z_obs.device)
        all_true = use_true.all(dim=0).tolist()  # steps whose prediction never feeds the recurrence
        d_zero = z_obs.new_zeros(batch, self.config.embed_dim)
        h = self._advance(z_obs.new_zeros(batch, self.config.rnn_hidden), z_obs[:, 0], u[:, 0], d_zero)
        z_in = z_obs[:, 0]
        preds: list[torch.Tensor | None] = []
        deferred: list[tuple[int, torch.Tensor, torch.Tensor]] = []  # (step, input latent, d)
        kls, means, logvars, hs = [], [], [], [h]
        for t in range(1, m):
            p_mean, p_logvar = self.prior(h)
            q_mean, q_logvar = self.posterior(h, z_obs[:, t])
            d = self._draw(q_mean, q_logvar, sample, generator)
            if all_true[t]:  # z_in_t is the observed latent: ẑ_t is only scored, batch it below
                if score:
                    deferred.append((t, z_in, d))
                preds.append(None)
                z_in = z_obs[:, t]
            else:
                z_hat = self._step(z_in, u[:, t - 1], d, solver)
                preds.append(z_hat)
                z_in = torch.where(use_true[:, t : t + 1], z_obs[:, t], z_hat)
            h = self._advance(h, z_in, u[:, t], d)
            kls.append(gaussian_kl(q_mean, q_logvar, p_mean, p_logvar))
            means.append(q_mean)
            logvars.append(q_logvar)
            hs.append(h)
        if deferred:  # one batched discretisation for all teacher-forced steps
            steps = [t for t, _, _ in deferred]
            z_hat = self._step(
                torch.cat([z for _, z, _ in deferred]), torch.cat([u[:, t - 1] for t in steps]),
                torch.cat([d for _, _, d in deferred]), solver,
            ).split(batch)
            for t, z in zip(steps, z_hat):
                preds[t - 1] = z
        if any(p is None for p in preds):  # score=False skipped some: report none
            preds = []
        empty = z_obs.new_zeros(batch, 0, self.config.embed_dim)
        return FilterResult(
            z_pred=torch.stack(preds, 1) if preds else z_obs.new_zeros(batch, 0, z_obs.shape[-1]),
            kl=torch.stack(kls, 1) if kls else z_obs.new_zeros(batch, 0),
            post_mean=torch.stack(means, 1) if means else empty,
            post_logvar=torch.stack(logvars, 1) if logvars else empty,
            h=torch.stack(hs, 1),
        )

    def generate(
        self,
        h: torch.Tensor,
        z: torch.Tensor,
        u_future: torch.Tensor,
        *,
        sample: bool = False,
        generator: torch.Generator | None = None,
        solver: str = "exact",
    ) -> torch.Tensor:
        """Prior rollout: from ``h (B, rnn_hidden)`` (which has consumed the current ``z`` and
        ``u_future[:, 0]``) and ``z (B, nz)``, draw ``d ~ p(d | h)`` (mean unless ``sample``), step,
        advance ``h`` with the predicted latent. Returns (B, H, nz), z excluded."""
        out = []
        for k in range(u_future.shape[1]):
            mean, logvar = self.prior(h)
            d = self._draw(mean, logvar, sample, generator)
            z = self._step(z, u_future[:, k], d, solver)
            out.append(z)
            if k + 1 < u_future.shape[1]:
                h = self._advance(h, z, u_future[:, k + 1], d)
        return torch.stack(out, 1) if out else z.new_zeros(z.shape[0], 0, z.shape[-1])

    # --- public contract -------------------------------------------------------------------
    def identify(self, x_ctx: torch.Tensor, u_ctx: torch.Tensor) -> Identification:
        """The last context step's system (posterior mean of ``d_{N-1}``), ZOH-discretised."""
        check_window_inputs(x_ctx, u_ctx, self.config.obs_dim, self.config.action_dim)
        if x_ctx.shape[1] < 2:
            raise ValueError(f"VCNODET needs at least 2 context steps to identify a transition; got {x_ctx.shape[1]}")
        res = self.filter(self.encoder(x_ctx), u_ctx, score=False)
        mean, logvar = res.post_mean[:, -1], res.post_logvar[:, -1]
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
        """States after each future control ``(K, B, H, dx)``; ``samples=0`` -> means, K = 1.

        The context and ``x0`` are filtered with the posterior (sampled when K > 0), then the
        prior generates the H future steps; each of the K samples is one joint trajectory draw.
        """
        c = self.config
        check_window_inputs(x_ctx, u_ctx, c.obs_dim, c.action_dim)
        batch, horizon = x_ctx.shape[0], u_future.shape[1]
        check_future_inputs(x0, u_future, batch, c.obs_dim, c.action_dim)
        if samples < 0:
            raise ValueError(f"samples must be >= 0, got {samples}")
        k = max(samples, 1)
        if horizon == 0:
            return x0.new_zeros(k, batch, 0, c.obs_dim)
        z_obs = self.encoder(torch.cat([x_ctx, x0.unsqueeze(1)], dim=1)).repeat(k, 1, 1)
        u_obs = torch.cat([u_ctx, u_future[:, :1]], dim=1).repeat(k, 1, 1)
        res = self.filter(z_obs, u_obs, sample=samples > 0, generator=generator, solver=solver, score=False)
        z = self.generate(
            res.h[:, -1], z_obs[:, -1], u_future.repeat(k, 1, 1), sample=samples > 0, generator=generator, solver=solver
        )
        return self.decoder(z).reshape(k, batch, horizon, c.obs_dim)

    def training_loss(
        self,
        x: torch.Tensor,
        u: torch.Tensor,
        *,
        teacher_forcing: float = 0.0,
        generator: torch.Generator | None = None,
        noise_std: float = 0.0,
    ) -> dict[str, torch.Tensor]:
        """Per-step VRNN bound on windows ``x (B, T, dx)``, ``u (B, T, du)``, T = N+H+1.

        - Inputs: x plus N(0, noise_std²) noise (targets stay clean).
        - :meth:`filter` over the whole window with reparameterised posterior draws (steps by
          ``train_solver``). The step input is the encoded true state for t ≤ N (context and
          current state: always observed, as in ``predict``); after it, with probability
          ``teacher_forcing`` per step and window, else the model's own prediction (``h`` follows
          the same input).
        - ``recon``: MSE of dec(ẑ_t) against x_t over t = 1..T-1 (the bound's likelihood term);
          ``future``: the same on t > N only (monitoring).
        - ``kl``: Σ_t KL(q(d_t | h_{t-1}, z_t) ‖ p(d_t | h_{t-1})), nats per window, mean over windows.
        - ``autoencoder``: MSE(dec(enc(x_t)), x_t) over all T states.
        - ``generation`` (only computed when ``generation_weight > 0``, else 0): MSE of the prior
          rollout from the filtered ``h_N`` and ``z_N`` against ``x[:, N+1:]``.
        - ``loss = recon + beta·kl + autoencoder_weight·autoencoder + generation_weight·generation``.
        """
        terms = self.window_terms(x, u, teacher_forcing=teacher_forcing, generator=generator, noise_std=noise_std)
        c = self.config
        kl = terms["kl_steps"].sum(-1).mean()
        loss = (
            terms["recon"] + c.beta * kl + c.autoencoder_weight * terms["autoencoder"]
            + c.generation_weight * terms["generation"]
        )
        return dict(
            loss=loss, recon=terms["recon"], kl=kl, future=terms["future"],
            autoencoder=terms["autoencoder"], generation=terms["generation"],
        )

    def window_terms(
        self,
        x: torch.Tensor,
        u: torch.Tensor,
        *,
        teacher_forcing: float = 0.0,
        generator: torch.Generator | None = None,
        noise_std: float = 0.0,
    ) -> dict[str, torch.Tensor]:
        """The unreduced pieces of :meth:`training_loss`: ``kl_steps (B, T-1)`` (per-step KL,
        nats) and the scalar MSEs ``recon``, ``future``, ``autoencoder``, ``generation``."""
        c = self.config
        n, total = c.context_len, c.context_len + c.horizon + 1
        check_window(x, u, total, c.obs_dim, c.action_dim, teacher_forcing)
        batch = x.shape[0]
        z_true = self.encoder(add_input_noise(x, noise_std, generator))  # (B, T, nz)
        use_true = torch.rand((batch, total), generator=generator, device=x.device) < teacher_forcing
        use_true[:, : n + 1] = True
        res = self.filter(z_true, u, use_true=use_true, sample=True, generator=generator, solver=c.train_solver)
        sq_err = (self.decoder(res.z_pred) - x[:, 1:]) ** 2  # (B, T-1, dx)
        recon = sq_err.mean()
        future = sq_err[:, n:].mean()
        autoencoder = ((self.decoder(z_true) - x) ** 2).mean()
        generation = recon.new_zeros(())
        if c.generation_weight > 0:
            z_gen = self.generate(
                res.h[:, n], z_true[:, n], u[:, n : total - 1], sample=True, generator=generator, solver=c.train_solver
            )
            generation = ((self.decoder(z_gen) - x[:, n + 1 :]) ** 2).mean()
        return dict(kl_steps=res.kl, recon=recon, future=future, autoencoder=autoencoder, generation=generation)
