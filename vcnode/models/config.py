"""Model configuration dataclasses: every field is saved in each checkpoint's ``config.json``.

A config fully determines the architecture, so ``checkpoint.load_checkpoint`` can rebuild the
model from ``config.json`` alone, and the training-loss weights, so a result can be traced to
the settings that made it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, TypeVar

T = TypeVar("T")


@dataclass
class VCNODETIConfig:
    """Architecture and loss settings of :class:`vcnode.models.vcnodeti.VCNODETI`."""

    obs_dim: int
    """dx: size of one (normalised) observation, e.g. 3 for the pendulum (cos θ, sin θ, θ̇)."""
    action_dim: int
    """du: size of one (normalised) action; 0 for uncontrolled systems (the spiral)."""
    dt: float = 0.05
    """Control / sample period in seconds. The continuous generator is F = Δ/dt."""
    latent_dim: int = 16
    """nz: size of the encoded state z, where the dynamics are linear."""
    embed_dim: int = 16
    """Size of the dynamics embedding d inferred by the LSTM (prior N(0, I))."""
    hidden: int = 128
    """Width of every hidden layer of the encoder, decoder and phi_dynamics MLPs."""
    hidden_layers: int = 4
    """Number of hidden layers of those MLPs (the paper: 4 of 128, ReLU)."""
    lstm_hidden: int = 32
    """Hidden size per direction of the bidirectional LSTM dynamics encoder."""
    lstm_layers: int = 2
    """Number of stacked bidirectional LSTM layers."""
    rank_one: bool = False
    """If true, Δ = r vᵀ (heads predict r, v ∈ R^nz), so the Euler matrix is A = I + r vᵀ."""
    phi_dynamics: bool = True
    """If true, the sampled d passes through an MLP (hidden_layers × hidden) before the heads."""
    delta_init_scale: float = 0.01
    """Initial weight scale of the Δ head, so that A ≈ I (a stable start) before training."""
    context_len: int = 30
    """N: observed (x, u) pairs that identify the system (window steps 0..N-1)."""
    horizon: int = 30
    """H: predicted steps after the current state x[N] (window length = N + H + 1)."""
    beta: float = 1e-5
    """Weight of KL(q(d|context) ‖ N(0, I)) (nats, summed over d) against the per-element MSE.

    ``recon`` is a mean over n ≈ 45·dx predicted elements per window, so ``beta = 2σ²/n`` is the
    ELBO with a Gaussian likelihood of std σ (normalised units): 1e-5 ↔ σ ≈ 0.026; 1e-3 ↔
    σ ≈ 0.26, which over-weights the prior and lets the posterior collapse."""
    autoencoder_weight: float = 1.0
    """Weight of the autoencoding term MSE(dec(enc(x)), x) over all 61 window states."""
    latent_weight: float = 0.0
    """Weight of MSE(predicted z_t, enc(x_t)) on the rolled-out steps (0 = off); enc(x_t) is
    detached, so this pulls predicted latents onto the encodings (what latent MPC assumes)."""
    context_standardize: bool = False
    """If true, the dynamics encoder also sees the context latents standardised per window:
    ``(z_t − mean_t z) / rms_t |z − mean z|`` (one scalar scale per window, so the shape of the
    trajectory and its timing, which determine Δ, are kept), beside the raw ``z_t``. For data whose
    windows move little in normalised units (the spiral: ~0.002 per step) the raw latents barely
    change the LSTM's output and the posterior collapses. False = the paper's input (z_t, u_t)."""
    latent_offset: bool = True
    """If false, the offset head is left out and ``o ≡ 0``: ``dz/dt = F z + G u``, whose equilibrium
    for u = 0 is z = 0, where the encoder has to put the data's equilibrium. Right for systems whose
    equilibrium is the same for every instance (the spiral: x = 0); with a free offset the random
    initial heads put each window's equilibrium elsewhere and training settled on a fast decay
    (|λ_d| ≈ 0.7) instead of the rotation. True = the paper's heads (Δ, B, o)."""
    state_inclusive: bool = False
    """If true, the latent state contains the normalised observation itself, ``z = [x, ψ(x)]``
    (ψ the encoder MLP, ``latent_dim − obs_dim`` features), and the decoder is exact on those
    coordinates (the first ``obs_dim`` entries of z, a frozen linear layer): no reconstruction
    floor, and a linear decoder for the MPC. False = the paper's MLP encoder and decoder."""
    context_lsq: bool = False
    """If true, the dynamics encoder also reads the window's closed-form least-squares fit of its
    one-step changes (:func:`vcnode.models.window_fit.window_fit` of the *clean* observations and
    controls) through an MLP (2 × 64, ReLU) whose output is added to the posterior's mean and
    log-variance. Its last layer starts at zero, so switching it on in a fine-tune starts from the
    same model. False = the paper's dynamics encoder (the LSTM alone)."""
    param_weight: float = 0.0
    """Weight of the *privileged-parameter* term (training only; 0 = off, the paper's loss): a linear
    head reads the sampled embedding d and is scored by its MSE against the window's true physical
    parameters, normalised as ``(p − param_center) / param_scale``. It makes d carry what the
    window says about g, m, l (a supervision the simulator gives for free, as in RMA's privileged
    training); at run time nothing but the window is used. The head exists only when > 0."""
    param_dim: int = 0
    """P: number of physical parameters scored by that term (pendulum: g, m, l); 0 when off."""
    param_center: list[float] = field(default_factory=list)
    """Subtracted from the raw parameters before scoring (the system's nominal values)."""
    param_scale: list[float] = field(default_factory=list)
    """Divides the centred parameters (0.3 · nominal, the randomisation's std)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls: type[T], data: dict[str, Any]) -> T:
        """Inverse of :meth:`to_dict`. Unknown keys raise ``ValueError`` naming them."""
        return config_from_dict(cls, data)


def config_from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Build dataclass ``cls`` from ``data``; unknown or missing required keys raise ``ValueError``."""
    if not isinstance(data, dict):
        raise ValueError(f"{cls.__name__}: expected a JSON object, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {unknown}")
    try:
        return cls(**data)
    except TypeError as exc:
        raise ValueError(f"{cls.__name__}: {exc}") from None
