"""The contract every model honours (VCNODETI, VCNODET, baselines, the oracle).

A model works in *normalised* units (see ``vcnode.data.normalize``); ``Predictor`` converts.
Subclasses set ``kind`` (their ``registry.MODEL_KINDS`` key), keep their config dataclass in
``self.config`` (it is saved in the checkpoint and must rebuild the model: ``cls(config)``),
and implement ``identify``, ``predict`` and ``training_loss``. Every config has at least
``obs_dim``, ``action_dim`` and ``dt`` fields and ``to_dict()``/``from_dict()`` (checkpoints and
``Predictor`` read them). Latent models also implement
``encode``/``decode`` (used by MPC and ``Predictor``).

Shared by the models: :class:`SavedConfig` (``to_dict``/``from_dict`` of a config dataclass),
the input checks :func:`check_window_inputs`, :func:`check_context_steps`, :func:`check_future_inputs`, :func:`check_window`,
:func:`identification_of`, :func:`sample_embedding`, :func:`add_input_noise` and
:func:`standard_normal_kl`.

Window convention (``vcnode.data.windows``): ``x (B, 61, dx)``, ``u (B, 61, du)``; context
``x[:, :30], u[:, :30]``, current state ``x[:, 30]``, future controls ``u[:, 30:60]``, targets
``x[:, 31:61]``; ``u[:, t]`` is applied at ``x[:, t]`` and produces ``x[:, t+1]``.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import torch
from torch import nn

from vcnode.models.config import config_from_dict
from vcnode.models.latent import LatentSystem, eigenvalues, zoh_discretise

T = TypeVar("T")


@dataclass
class Identification:
    """What a model identified from a context window (for the posterior-mean embedding).

    ``d_mean, d_logvar (B, E)``: posterior of the dynamics embedding (E may be 0 for models
    without one); ``A_d (B, nz, nz)``, ``B_d (B, nz, du)``, ``o_d (B, nz)``: the zero-order-hold
    discrete latent system ``z_{k+1} = A_d z_k + B_d u_k + o_d`` in normalised units;
    ``eigenvalues (B, nz)`` complex, of ``A_d``; ``delta, b, o``: the raw head outputs
    (Euler: ``A = I + delta``), same shapes as ``A_d, B_d, o_d``.
    """

    d_mean: torch.Tensor
    d_logvar: torch.Tensor
    A_d: torch.Tensor
    B_d: torch.Tensor
    o_d: torch.Tensor
    eigenvalues: torch.Tensor
    delta: torch.Tensor | None = None
    b: torch.Tensor | None = None
    o: torch.Tensor | None = None


class SavedConfig:
    """Mixin for a model's config dataclass: ``to_dict``/``from_dict`` as checkpoints use them."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of every field."""
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls: type[T], data: dict[str, Any]) -> T:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        return config_from_dict(cls, data)


class Model(nn.Module, ABC):
    """Abstract base of all models; see the module docstring for the contract."""

    kind: ClassVar[str]
    #: whether ``predict`` starts from its ``x0`` (a one-step prediction from a true state needs it)
    predicts_from_x0: ClassVar[bool] = True
    config: Any

    @abstractmethod
    def identify(self, x_ctx: torch.Tensor, u_ctx: torch.Tensor) -> Identification:
        """Identify the system from ``x_ctx (B, N, dx)``, ``u_ctx (B, N, du)``."""

    @abstractmethod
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
        """States after each future control, ``(K, B, H, dx)``, x0 excluded.

        ``x0 (B, dx)`` is the current state, ``u_future (B, H, du)`` the controls applied from
        it. ``samples=K > 0`` draws K embeddings from the posterior (seeded by ``generator``);
        ``samples=0`` uses the posterior mean and returns K = 1.
        """

    @abstractmethod
    def training_loss(
        self,
        x: torch.Tensor,
        u: torch.Tensor,
        *,
        teacher_forcing: float = 0.0,
        generator: torch.Generator | None = None,
        noise_std: float = 0.0,
    ) -> dict[str, torch.Tensor]:
        """Loss on windows ``x (B, 61, dx)``, ``u (B, 61, du)``: dict with at least
        ``loss`` (to minimise), ``recon`` and ``kl`` (scalars)."""

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """States ``(..., dx)`` -> latents ``(..., nz)``."""
        raise NotImplementedError(f"model kind {self.kind!r} has no state encoder")

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latents ``(..., nz)`` -> states ``(..., dx)``."""
        raise NotImplementedError(f"model kind {self.kind!r} has no state decoder")


def check_window_inputs(x_ctx: torch.Tensor, u_ctx: torch.Tensor, obs_dim: int, action_dim: int,
                        max_steps: int | None = None) -> None:
    """Raise ``ValueError`` with the shapes when a context does not fit the model; with
    ``max_steps`` also unless its length K = N is within ``1..max_steps`` (:func:`check_context_steps`).
    Works on torch tensors and numpy arrays alike (shapes only)."""
    if x_ctx.ndim != 3 or x_ctx.shape[-1] != obs_dim:
        raise ValueError(f"x_ctx must be (B, N, {obs_dim}); got {tuple(x_ctx.shape)}")
    if u_ctx.ndim != 3 or u_ctx.shape[:2] != x_ctx.shape[:2] or u_ctx.shape[-1] != action_dim:
        raise ValueError(
            f"u_ctx must be (B, N, {action_dim}) matching x_ctx {tuple(x_ctx.shape)}; got {tuple(u_ctx.shape)}"
        )
    if max_steps is not None:
        check_context_steps(int(x_ctx.shape[1]), max_steps)


def check_context_steps(steps: int, max_steps: int) -> None:
    """Raise ``ValueError`` naming K unless a context of K = ``steps`` (x, u) pairs is within
    ``1..max_steps`` (a model's ``context_len``)."""
    if not 1 <= steps <= max_steps:
        raise ValueError(f"context length K = {steps} is out of range: this model identifies from 1 to "
                         f"{max_steps} steps")


def sample_embedding(
    mean: torch.Tensor, logvar: torch.Tensor, samples: int, generator: torch.Generator | None
) -> torch.Tensor:
    """Reparameterised draws ``(K, B, E)``; ``samples=0`` returns the mean as ``(1, B, E)``."""
    if samples < 0:
        raise ValueError(f"samples must be >= 0, got {samples}")
    if samples == 0:
        return mean.unsqueeze(0)
    eps = torch.randn((samples, *mean.shape), generator=generator, dtype=mean.dtype, device=mean.device)
    return mean + torch.exp(0.5 * logvar) * eps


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


def add_input_noise(x: torch.Tensor, noise_std: float, generator: torch.Generator | None) -> torch.Tensor:
    """``x`` plus N(0, noise_std²) noise of its shape (training augmentation); ``x`` itself if std <= 0."""
    if noise_std > 0:
        return x + noise_std * torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
    return x


def standard_normal_kl(mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, e^logvar) ‖ N(0, I)) for ``(B, E)`` posteriors: summed over E, mean over B (nats)."""
    return (0.5 * (mean**2 + logvar.exp() - 1.0 - logvar)).sum(-1).mean()


def check_param_normalisation(param_dim: int, center: list[float], scale: list[float]) -> None:
    """Raise ``ValueError`` unless ``center`` and ``scale`` (the raw parameters' normalisation
    ``(p − center) / scale``) are both empty or both of length ``param_dim``, with no zero scale."""
    for name, values in (("param_center", center), ("param_scale", scale)):
        if values and len(values) != param_dim:
            raise ValueError(f"{name} has {len(values)} entries; param_dim is {param_dim}")
    if bool(center) != bool(scale):
        raise ValueError("give both param_center and param_scale, or neither")
    if any(s == 0 for s in scale):
        raise ValueError(f"param_scale must be non-zero, got {list(scale)}")

