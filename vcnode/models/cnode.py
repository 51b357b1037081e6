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

:func:`ode_step`, :func:`rollout_field`, :func:`linearise_field` and the input checks below are
shared with the CNODE-VAE baseline, the oracle and VCNODET.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import torch
from torch.func import jacrev, vmap
from torchdiffeq import odeint

from vcnode.models.base import Identification, Model, check_window_inputs
from vcnode.models.config import config_from_dict
from vcnode.models.latent import LatentSystem, eigenvalues, zoh_discretise
from vcnode.models.layers import MLP
from vcnode.models.solvers import DOPRI5_ATOL, DOPRI5_RTOL

#: solvers for nonlinear fields (``"exact"`` maps to the config's default)
FIELD_SOLVERS = ("euler", "rk4", "dopri5")

Field = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""A controlled vector field ``f(state (B, n), u (B, du)) -> d state/dt (B, n)``."""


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


def check_future_inputs(x0: torch.Tensor, u_future: torch.Tensor, batch: int, obs_dim: int, action_dim: int) -> None:
    """Raise ``ValueError`` with the shapes when ``x0``/``u_future`` do not fit the context batch."""
    if x0.shape != (batch, obs_dim):
        raise ValueError(f"x0 must be ({batch}, {obs_dim}); got {tuple(x0.shape)}")
    if u_future.ndim != 3 or u_future.shape[0] != batch or u_future.shape[-1] != action_dim:
        raise ValueError(f"u_future must be ({batch}, H, {action_dim}); got {tuple(u_future.shape)}")


def check_window(
    x: torch.Tensor, u: torch.Tensor, total: int, obs_dim: int, action_dim: int, teacher_forcing: float
) -> None:
    """Raise ``ValueError`` when training windows do not have the configured shape."""
    if x.ndim != 3 or x.shape[1] != total or x.shape[2] != obs_dim:
        raise ValueError(f"x must be (B, {total}, {obs_dim}); got {tuple(x.shape)}")
    if u.shape != (x.shape[0], total, action_dim):
        raise ValueError(f"u must be ({x.shape[0]}, {total}, {action_dim}); got {tuple(u.shape)}")
    if not 0.0 <= teacher_forcing <= 1.0:
        raise ValueError(f"teacher_forcing must be in [0, 1], got {teacher_forcing}")


def identification_of(system: LatentSystem, d_mean: torch.Tensor, d_logvar: torch.Tensor) -> Identification:
    """The contract's ``Identification`` of a latent system: ZOH matrices, eigenvalues, raw heads."""
    disc = zoh_discretise(system)
    return Identification(
        d_mean, d_logvar, disc.A_d, disc.B_d, disc.o_d, eigenvalues(disc.A_d), system.delta, system.b, system.o
    )


def rollout_masks(
    batch: int, context_len: int, total: int, teacher_forcing: float, generator: torch.Generator | None,
    device: torch.device,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The random start and teacher-forcing masks used by VCNODETI's loss, for ``total`` steps.

    Per window a start ``s ~ U{0..context_len}``; returns ``predicted (B, total-1)`` (step t+1 lies
    inside the rollout, t+1 > s) and ``use_true (B, total-1)`` (the next step starts from the
    true state: before the start, or teacher-forced with probability ``teacher_forcing``).
    """
    start = torch.randint(0, context_len + 1, (batch,), generator=generator, device=device)
    steps = torch.arange(1, total, device=device)
    predicted = steps.unsqueeze(0) > start.unsqueeze(1)
    forced = torch.rand((batch, total - 1), generator=generator, device=device) < teacher_forcing
    return predicted, (~predicted) | forced


@dataclass
class CNODEConfig:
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

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "CNODEConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        return config_from_dict(cls, data)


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
        self.field = MLP(c.obs_dim + c.action_dim, c.obs_dim, c.hidden, c.hidden_layers)
        with torch.no_grad():
            self.field[-1].weight.mul_(c.field_init_scale)
            self.field[-1].bias.zero_()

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
        x_in = x
        if noise_std > 0:
            x_in = x + noise_std * torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
        predicted, use_true = rollout_masks(batch, c.context_len, total, teacher_forcing, generator, x.device)
        pred = rollout_field(
            self.vector_field, x_in[:, 0], u[:, : total - 1], c.dt, c.solver, true_next=x_in[:, 1:], use_true=use_true
        )
        w = predicted.to(x.dtype).unsqueeze(-1)
        recon = (((pred - x[:, 1:]) ** 2) * w).sum() / (w.sum() * c.obs_dim)
        zero = recon.new_zeros(())
        return dict(loss=recon, recon=recon, kl=zero)
