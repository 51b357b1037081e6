"""An ensemble of VCNODE checkpoints stacked into one latent linear model (for latent MPC).

K checkpoints of the same system each identify their own latent system from the same
window; stacking their latents keeps the model linear, so MPC stays one convex QP::

    z = [z_1; …; z_K]                         (nz = nz_1 + … + nz_K)
    A_d = blockdiag(A_1, …, A_K),  B_d = [B_1; …; B_K],  o_d = [o_1; …; o_K]
    decode(z) = (1/K) Σ_k decode_k(z_k)       the members' decoded states averaged
    ∂decode/∂z = [J_1/K, …, J_K/K]

Each member keeps its own normalisation (raw units in and out, as :class:`Predictor`).
Members whose errors are partly independent predict better on average (the measured effect on
the swing-up: ``docs/experiments/2026-12-14-ensemble.md``).

On disk an ensemble is a folder with ``ensemble.json``::

    {"format": "vcnode-ensemble", "format_version": 1, "members": ["../a", "../b"]}

(member paths relative to that folder) and a ``card.json``. :func:`load_predictor` opens
either a checkpoint or such a folder.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vcnode.models.checkpoint import CheckpointError, load_checkpoint
from vcnode.models.predictor import Identified, Predictor

ENSEMBLE = "ensemble.json"
ENSEMBLE_FORMAT = "vcnode-ensemble"
ENSEMBLE_VERSION = 1


class EnsemblePredictor:
    """K :class:`Predictor` s as one stacked latent model (see the module docstring).

    ``identify(x_hist (B,N,dx), u_hist (B,N,du)) -> Identified`` with ``A_d (B,nz,nz)``
    block-diagonal, ``B_d (B,nz,du)``, ``o_d (B,nz)``, ``eigenvalues (B,nz)`` (all members',
    |λ| descending), ``d_mean, d_std`` of the first member; ``encode (…,dx) -> (…,nz)``,
    ``decode (…,nz) -> (…,dx)``, ``decoder_jacobian (…,nz) -> (…,dx,nz)``,
    ``decode_with_jacobian`` (both); raw units.
    """

    def __init__(self, members: list[Predictor]) -> None:
        if len(members) < 1:
            raise ValueError("an ensemble needs at least one member")
        first = members[0]
        for m in members[1:]:
            if m.loaded.system != first.loaded.system:
                raise ValueError(f"ensemble members must model one system, got {first.loaded.system} "
                                 f"and {m.loaded.system}")
            if (m.obs_dim, m.action_dim) != (first.obs_dim, first.action_dim) or abs(m.dt - first.dt) > 1e-12:
                raise ValueError("ensemble members must share observation size, action size and dt")
        if any(m.latent_dim <= 0 for m in members):
            raise ValueError("ensemble members must be latent models (vcnodeti)")
        self.members = list(members)
        self.obs_dim, self.action_dim, self.dt = first.obs_dim, first.action_dim, first.dt
        self.cuts = np.cumsum([0] + [m.latent_dim for m in members])
        self.latent_dim = int(self.cuts[-1])
        #: the shortest window every member reads (see :attr:`Predictor.min_context`)
        self.min_context = max(int(getattr(m, "min_context", 30)) for m in members)

    def _parts(self, z: np.ndarray) -> list[np.ndarray]:
        z = np.asarray(z, dtype=np.float32)
        if z.ndim < 1 or z.shape[-1] != self.latent_dim:
            raise ValueError(f"z must end with an axis of size {self.latent_dim}; got {z.shape}")
        return [z[..., a:b] for a, b in zip(self.cuts[:-1], self.cuts[1:])]

    #: an ensemble has no single embedding, so no calibration of it (see :mod:`vcnode.mpc.pendulum.embedding_shift`)
    embedding_calibration = None

    def identify(self, x_hist: np.ndarray, u_hist: np.ndarray, d_shift: np.ndarray | None = None) -> Identified:
        if d_shift is not None:
            raise ValueError("an ensemble's members have an embedding each: d_shift is not supported")
        ids = [m.identify(x_hist, u_hist) for m in self.members]
        batch = ids[0].A_d.shape[0]
        A = np.zeros((batch, self.latent_dim, self.latent_dim), dtype=np.float32)
        for a, b, ident in zip(self.cuts[:-1], self.cuts[1:], ids):
            A[:, a:b, a:b] = ident.A_d
        lam = np.concatenate([i.eigenvalues for i in ids], axis=1)
        lam = np.take_along_axis(lam, np.argsort(-np.abs(lam), axis=1, kind="stable"), axis=1)
        return Identified(
            A_d=A, B_d=np.concatenate([i.B_d for i in ids], axis=1), o_d=np.concatenate([i.o_d for i in ids], axis=1),
            eigenvalues=lam, d_mean=ids[0].d_mean, d_std=ids[0].d_std,
        )

    def encode(self, x: np.ndarray) -> np.ndarray:
        return np.concatenate([m.encode(x) for m in self.members], axis=-1)

    def decode(self, z: np.ndarray) -> np.ndarray:
        return np.mean([m.decode(p) for m, p in zip(self.members, self._parts(z))], axis=0).astype(np.float32)

    def decode_with_jacobian(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = len(self.members)
        parts = [m.decode_with_jacobian(p) for m, p in zip(self.members, self._parts(z))]
        x = np.mean([x for x, _ in parts], axis=0).astype(np.float32)
        return x, np.concatenate([j / k for _, j in parts], axis=-1)

    def decoder_jacobian(self, z: np.ndarray) -> np.ndarray:
        return self.decode_with_jacobian(z)[1]


def is_ensemble(directory: str | Path) -> bool:
    """Whether ``directory`` holds an ``ensemble.json``."""
    return (Path(directory) / ENSEMBLE).is_file()


def load_ensemble(directory: str | Path) -> EnsemblePredictor:
    """The ensemble described by ``directory/ensemble.json``; ``CheckpointError`` (one readable
    message) for a missing or malformed manifest or a bad member checkpoint."""
    directory = Path(directory)
    path = directory / ENSEMBLE
    try:
        spec = json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: not readable JSON ({exc})") from None
    if not isinstance(spec, dict) or spec.get("format") != ENSEMBLE_FORMAT:
        raise CheckpointError(f'{path}: not a vcnode ensemble (expected "format": "{ENSEMBLE_FORMAT}")')
    if spec.get("format_version") != ENSEMBLE_VERSION:
        raise CheckpointError(f"{path}: format_version {spec.get('format_version')!r} is not supported "
                              f"(this version reads {ENSEMBLE_VERSION})")
    members = spec.get("members")
    if not isinstance(members, list) or not members or not all(isinstance(m, str) for m in members):
        raise CheckpointError(f"{path}: members must be a non-empty list of checkpoint folders")
    predictors = [Predictor(load_checkpoint((directory / m).resolve())) for m in members]
    try:
        return EnsemblePredictor(predictors)
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from None


def load_predictor(directory: str | Path) -> Predictor | EnsemblePredictor:
    """A checkpoint folder as a :class:`Predictor`, or an ensemble folder as an
    :class:`EnsemblePredictor`; ``CheckpointError`` for either kind gone wrong."""
    return load_ensemble(directory) if is_ensemble(directory) else Predictor(load_checkpoint(directory))


__all__ = ["EnsemblePredictor", "is_ensemble", "load_ensemble", "load_predictor"]
