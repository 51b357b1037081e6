"""Training settings: one :class:`TrainConfig`, saved into every checkpoint's ``card.json``.

``default_config(system, model)`` gives sensible defaults per system family (spiral,
pendulum, mujoco-pendulum, cartpole); the CLI overrides single fields.

Schedules run on *progress* ``p ∈ [0, 1]``: the larger of the fraction of steps done
(``step / (epochs · steps_per_epoch)``) and the fraction of the time budget used
(``elapsed / (60 · minutes)``), so a time-limited run still anneals fully:

- teacher forcing probability ``tf(p) = tf_start + (tf_end − tf_start) · min(1, p / tf_decay)``
  (linear 0.5 → 0 over the first ``tf_decay`` of training, then 0);
- learning rate: linear warm-up over ``warmup_steps``, then cosine from ``lr`` to ``lr_final``;
- KL weight ``beta · min(1, p / kl_warmup)`` (the model's ``beta``; no ramp when 0).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

#: systems with tuned defaults (any registered system also works with the generic ones)
KNOWN_SYSTEMS = ("spiral", "pendulum", "mujoco-pendulum", "cartpole", "mujoco-cartpole")


@dataclass
class TrainConfig:
    """Everything that determines a training run besides the data files (see module docstring)."""

    system: str
    """System family of the data (``pendulum``, ``spiral``, ...); must match the dataset's."""
    model: str = "vcnodeti"
    """Model kind, a key of ``vcnode.models.registry.MODEL_KINDS``."""
    epochs: int = 40
    """Number of epochs; one epoch is ``steps_per_epoch`` optimiser steps, then validation."""
    steps_per_epoch: int = 400
    """Optimiser steps per epoch, each on ``batch_size`` windows drawn uniformly from all
    (training instance, start step) pairs."""
    batch_size: int = 256
    """Windows of 61 steps per optimiser step (the global batch, over all ranks together)."""
    batch_parts: int = 1
    """The batch is cut into this many equal parts, each of whose loss draws its randomness (input
    noise, embedding sample, rollout starts and teacher forcing) from its own generator seeded by
    (seed, step, part); a run on N ranks computes parts/N of them on each rank, so its losses and
    gradients do not depend on the number of ranks (``vcnode.train.distributed``). A new run on N
    ranks with the default 1 uses N; a resumed run keeps its own (re-cut when the new number of
    ranks does not divide it)."""
    lr: float = 1e-3
    """Peak Adam learning rate (after warm-up)."""
    lr_final: float = 5e-5
    """Learning rate at the end of the cosine schedule (progress 1)."""
    warmup_steps: int = 200
    """Steps of linear learning-rate warm-up from 0 to ``lr``."""
    weight_decay: float = 0.0
    """Adam L2 weight decay."""
    grad_clip: float = 1.0
    """Clip the global gradient norm to this value (0 = no clipping)."""
    tf_start: float = 0.5
    """Teacher-forcing probability at the start of training (per rolled-out step and window)."""
    tf_end: float = 0.0
    """Teacher-forcing probability once ``tf_decay`` of the training is done."""
    tf_decay: float = 0.6
    """Fraction of the training progress over which teacher forcing decays linearly."""
    kl_warmup: float = 0.0
    """Fraction of the progress over which the KL weight ramps linearly from 0 to the model's
    ``beta`` (0 = the full weight from the start)."""
    noise_std: float = 0.01
    """Std of the Gaussian noise added to the (normalised) input states; targets stay clean."""
    val_fraction: float = 0.2
    """Fraction of instances (episodes) held out for validation; split by instance, never window."""
    val_windows: int = 1024
    """Fixed validation windows (drawn once with ``seed``) scored after every epoch."""
    minutes: float | None = None
    """Wall-clock budget of the whole run in minutes (all resumed sessions together); when it is
    used up training stops after the current step, validates and saves. None = no budget."""
    keep_every: int = 0
    """Also save the model every ``keep_every`` epochs to ``OUT/epoch-NNN/`` (weights, config and
    card, no optimiser state), so a checkpoint can be chosen afterwards by a measure the training
    does not see (closed-loop control success); 0 = only ``best/`` and ``last/``."""
    seed: int = 0
    """Seed of every draw: torch and numpy global seeds, the split, batches, loss noise."""
    threads: int = 1
    """torch intra-op threads (capped at 2). 1 by default: on the shared, loaded 2-core machine two
    OpenMP threads made a step 5-10x slower than one."""
    model_overrides: dict[str, Any] = field(default_factory=dict)
    """Fields of the model's config dataclass to set (e.g. ``latent_dim``); obs_dim, action_dim
    and dt always come from the data."""
    random_context: bool = False
    """Identify from a window of random length: per batch part (one per batch with the default
    ``batch_parts`` 1) a K drawn uniformly from 1..30 by that part's loss generator, the loss's
    posterior reading only the last K steps of the window's 30-step context (the rollout and its
    terms as without it). For models that identify from any length (VCNODETI); False: every
    batch identifies from all 30 steps, as the paper."""
    init_from: str | None = None
    """Fine-tune: start from the weights of this checkpoint directory (same model kind) and
    normalise the data with *its* statistics, so the result stays interchangeable with it
    (``model_overrides`` are then ignored, the architecture being the checkpoint's, except
    ``loop.FINE_TUNE_OPTIONS``, which only add parts that start neutral). None = a fresh model."""

    @property
    def total_steps(self) -> int:
        return int(self.epochs) * int(self.steps_per_epoch)

    def validate(self) -> None:
        """Raise ``ValueError`` (one readable line) for settings that cannot train."""
        for name in ("epochs", "steps_per_epoch", "batch_size", "batch_parts", "val_windows", "threads"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.batch_size % self.batch_parts:
            raise ValueError(f"batch_size {self.batch_size} cannot be cut into {self.batch_parts} equal batch_parts")
        if self.threads > 2:
            raise ValueError(f"threads must be 1 or 2 on this shared machine, got {self.threads}")
        if not (isinstance(self.keep_every, int) and not isinstance(self.keep_every, bool) and self.keep_every >= 0):
            raise ValueError(f"keep_every must be a non-negative integer, got {self.keep_every!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if not (self.lr > 0 and self.lr_final >= 0):
            raise ValueError(f"lr must be > 0 and lr_final >= 0, got {self.lr} and {self.lr_final}")
        for name in ("tf_start", "tf_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be within [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.kl_warmup <= 1.0:
            raise ValueError(f"kl_warmup must be within [0, 1], got {self.kl_warmup}")
        if not 0.0 < self.tf_decay <= 1.0:
            raise ValueError(f"tf_decay must be within (0, 1], got {self.tf_decay}")
        if self.noise_std < 0 or self.grad_clip < 0 or self.weight_decay < 0 or self.warmup_steps < 0:
            raise ValueError("noise_std, grad_clip, weight_decay and warmup_steps must be non-negative")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be within (0, 1), got {self.val_fraction}")
        if not isinstance(self.random_context, bool):
            raise ValueError(f"random_context must be true or false, got {self.random_context!r}")
        if self.minutes is not None and not self.minutes > 0:
            raise ValueError(f"minutes must be positive, got {self.minutes}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"TrainConfig: unknown field(s) {unknown}")
        return cls(**data)


#: KL weight for the VCNODE models. The loss is a per-element MSE (~1e-3 once trained) plus
#: beta·KL (nats); with the model default 1e-3 encoding g, m, l (~10 nats) costs more than the whole
#: reconstruction error, and the posterior collapses to the prior. 1e-5 is a Gaussian likelihood
#: with σ ≈ 0.02 normalised units over 90 predicted values per window.
KL_BETA = 1e-5

#: per-system overrides of the TrainConfig defaults
_SYSTEM_DEFAULTS: dict[str, dict[str, Any]] = {
    # 2-D linear spirals: a 2-D latent keeps the identified pair comparable with eig(W). Short
    # teacher-forced rollouts never need W, so less forcing and a KL ramp keep the posterior open.
    # A few eccentric spirals set the min-max range, so a window moves only ~0.002 normalised units
    # per step: input noise below that, and context_standardize (the LSTM also sees the window
    # centred and scaled). Every spiral's equilibrium is x = 0: latent_offset=False (o ≡ 0). Δ head
    # at the paper's 0.01, and the paper's 4 × 128 MLPs (an affine encoder never fitted the
    # autoencoder). What each of these fixed: docs/experiments/2026-12-13-spiral.md.
    "spiral": dict(epochs=40, steps_per_epoch=200, batch_size=128, noise_std=0.0003, tf_start=0.2, tf_decay=0.3,
                   kl_warmup=0.3,
                   model_overrides=dict(latent_dim=2, embed_dim=8, beta=KL_BETA, phi_dynamics=False,
                                        delta_init_scale=0.01, context_standardize=True, latent_offset=False)),
    "pendulum": dict(epochs=60, steps_per_epoch=400, batch_size=128, noise_std=0.01,
                     model_overrides=dict(latent_dim=16, embed_dim=16, beta=KL_BETA)),
    "mujoco-pendulum": dict(epochs=60, steps_per_epoch=400, batch_size=128, noise_std=0.01,
                            model_overrides=dict(latent_dim=16, embed_dim=16, beta=KL_BETA)),
    # five observations, faster time scale (dt = 0.02 s): a larger latent; batch 128 as the
    # pendulum's, since on a CPU a time budget buys twice the updates
    "cartpole": dict(epochs=80, steps_per_epoch=400, batch_size=128, noise_std=0.01,
                     model_overrides=dict(latent_dim=24, embed_dim=24, beta=KL_BETA)),
}
_SYSTEM_DEFAULTS["mujoco-cartpole"] = _SYSTEM_DEFAULTS["cartpole"]


def default_config(system: str, model: str = "vcnodeti", **overrides: Any) -> TrainConfig:
    """The defaults for ``system`` (generic ones for an unlisted system), then ``overrides``
    (``None`` values are ignored, so CLI options left unset keep the defaults)."""
    values: dict[str, Any] = dict(_SYSTEM_DEFAULTS.get(system, {}))
    values["model_overrides"] = dict(values.get("model_overrides", {}))
    for key, value in overrides.items():
        if value is None:
            continue
        if key == "model_overrides":
            values["model_overrides"].update(value)
        else:
            values[key] = value
    return TrainConfig(system=system, model=model, **values)


__all__ = ["KNOWN_SYSTEMS", "TrainConfig", "default_config"]
