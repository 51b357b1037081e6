"""Datasets (.npz) -> normalised torch episodes split by instance, and window sampling.

:func:`load_training_data` reads one or more dataset files of the same system (same dt and
episode length), concatenates their episodes, splits them **by instance** into training and
validation episodes (``vcnode.data.split.split_instances``), fits the observation
:class:`~vcnode.data.normalize.MinMaxNormalizer` on the *training* episodes only and
normalises actions by the system's control limits. Everything is kept as whole episodes
(float32): ``x (E, T, dx)``, ``u (E, T, du)`` in [0, 1]; windows of 61 steps are gathered on
the fly (:func:`sample_windows`), so every (instance, start) pair is a possible window
without materialising them all.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from vcnode.data.generate import Dataset, DatasetError, load_dataset
from vcnode.data.normalize import MinMaxNormalizer
from vcnode.data.split import split_instances
from vcnode.data.windows import WINDOW


@dataclass
class TrainData:
    """Normalised episodes of one system, split by instance (see module docstring).

    ``x_train (E_tr, T, dx)``, ``u_train (E_tr, T, du)``, ``x_val``, ``u_val`` likewise, float32
    in normalised units; ``p_train (E_tr, P)``, ``p_val`` the raw physical parameters per episode
    (for the oracle); ``train_idx``/``val_idx`` index the concatenated episodes of the files.
    """

    x_train: torch.Tensor
    u_train: torch.Tensor
    x_val: torch.Tensor
    u_val: torch.Tensor
    p_train: torch.Tensor
    p_val: torch.Tensor
    x_norm: MinMaxNormalizer
    u_norm: MinMaxNormalizer
    system: str
    dt: float
    train_idx: np.ndarray
    val_idx: np.ndarray
    sources: list[dict[str, Any]] = field(default_factory=list)
    """per file: path, episodes, steps, seed and the generation config (for the model card)"""

    @property
    def obs_dim(self) -> int:
        return int(self.x_train.shape[-1])

    @property
    def action_dim(self) -> int:
        return int(self.u_train.shape[-1])

    def normalizer(self) -> dict[str, dict]:
        """The checkpoint's ``{"x": ..., "u": ...}`` normaliser description."""
        return {"x": self.x_norm.to_dict(), "u": self.u_norm.to_dict()}


def action_normalizer(system_name: str, action_dim: int) -> MinMaxNormalizer:
    """Actions are normalised by the control limits of the system (not by the data)."""
    from vcnode.systems import get_system

    try:
        system = get_system(system_name)
    except (ValueError, ModuleNotFoundError) as exc:
        raise DatasetError(f"cannot normalise actions of system {system_name!r}: {exc}") from None
    low, high = np.asarray(system.action_low, float), np.asarray(system.action_high, float)
    if low.size != action_dim:
        raise DatasetError(f"dataset has {action_dim} action features, system {system_name!r} has {low.size}")
    return MinMaxNormalizer.from_bounds(low, high)


def _concat(datasets: Sequence[Dataset], paths: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    first = datasets[0]
    for ds, path in zip(datasets[1:], paths[1:]):
        if ds.system != first.system or abs(ds.dt - first.dt) > 1e-12:
            raise DatasetError(f"{path}: system {ds.system!r} dt {ds.dt} differs from {paths[0]}: "
                               f"{first.system!r} dt {first.dt}")
        if ds.x.shape[1:] != first.x.shape[1:] or ds.u.shape[1:] != first.u.shape[1:]:
            raise DatasetError(f"{path}: episodes {ds.x.shape[1:]} differ from {paths[0]}: {first.x.shape[1:]}; "
                               "generate every file with the same --steps")
        if ds.param_names != first.param_names:
            raise DatasetError(f"{path}: parameters {ds.param_names} differ from {paths[0]}: {first.param_names}")
    return (np.concatenate([d.x for d in datasets], axis=0), np.concatenate([d.u for d in datasets], axis=0),
            np.concatenate([d.params for d in datasets], axis=0))


def load_training_data(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    val_fraction: float = 0.2,
    seed: int = 0,
    system: str | None = None,
    x_norm: MinMaxNormalizer | None = None,
) -> TrainData:
    """Load, concatenate, split by instance and normalise (see the module docstring); with
    ``x_norm`` the observations use those statistics instead of the training instances' own
    (fine-tuning a checkpoint keeps its normalisation).

    Raises :class:`DatasetError` (one readable message) for unreadable files, mismatched files,
    a ``system`` other than the data's, episodes shorter than a window, or too few episodes."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [str(p) for p in paths]
    if not paths:
        raise DatasetError("no dataset file given")
    datasets = [load_dataset(p) for p in paths]
    first = datasets[0]
    if system is not None and first.system != system:
        raise DatasetError(f"{paths[0]} holds system {first.system!r}, not {system!r}")
    if first.n_steps < WINDOW:
        raise DatasetError(f"{paths[0]}: episodes of {first.n_steps} steps are shorter than a window ({WINDOW})")
    x, u, params = _concat(datasets, paths)
    n = x.shape[0]
    train_idx, val_idx = split_instances(n, val_fraction, seed)
    if len(train_idx) == 0 or len(val_idx) == 0:
        raise DatasetError(f"{n} episodes cannot be split into training and validation instances "
                           f"(val_fraction {val_fraction}); generate more episodes")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise DatasetError(f"{', '.join(paths)}: the data holds NaN or infinite values")
    if x_norm is None:
        x_norm = MinMaxNormalizer.fit(x[train_idx])
    elif x_norm.min.shape[-1] != x.shape[-1]:
        raise DatasetError(f"the data has {x.shape[-1]} observation features, the given normalisation "
                           f"{x_norm.min.shape[-1]}")
    u_norm = action_normalizer(first.system, u.shape[-1])

    def tensor(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))

    sources = [dict(path=str(Path(p)), episodes=d.n_episodes, steps=d.n_steps, seed=d.seed, config=d.config)
               for p, d in zip(paths, datasets)]
    return TrainData(
        x_train=tensor(x_norm.transform(x[train_idx])), u_train=tensor(u_norm.transform(u[train_idx])),
        x_val=tensor(x_norm.transform(x[val_idx])), u_val=tensor(u_norm.transform(u[val_idx])),
        p_train=tensor(params[train_idx]), p_val=tensor(params[val_idx]),
        x_norm=x_norm, u_norm=u_norm, system=first.system, dt=float(first.dt),
        train_idx=train_idx, val_idx=val_idx, sources=sources,
    )


def gather(x: torch.Tensor, u: torch.Tensor, instance: torch.Tensor, start: torch.Tensor,
           length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor]:
    """Windows ``(x (B, length, dx), u (B, length, du))`` at ``(instance (B,), start (B,))``."""
    steps = start.unsqueeze(1) + torch.arange(length).unsqueeze(0)
    inst = instance.unsqueeze(1)
    return x[inst, steps], u[inst, steps]


def sample_windows(x: torch.Tensor, u: torch.Tensor, batch: int, generator: torch.Generator,
                   length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``batch`` windows drawn uniformly over (episode, start) of episodes ``x (E, T, dx)``:
    ``(x (B, length, dx), u (B, length, du), instance (B,))``."""
    E, T = x.shape[:2]
    instance = torch.randint(0, E, (batch,), generator=generator)
    start = torch.randint(0, T - length + 1, (batch,), generator=generator)
    xw, uw = gather(x, u, instance, start, length)
    return xw, uw, instance


def fixed_windows(x: torch.Tensor, u: torch.Tensor, n: int, seed: int,
                  length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``n`` windows drawn once with ``seed`` (the same every epoch), for validation; as
    :func:`sample_windows`."""
    return sample_windows(x, u, n, torch.Generator().manual_seed(int(seed) + 7919), length)


__all__ = ["TrainData", "action_normalizer", "fixed_windows", "gather", "load_training_data", "sample_windows"]
