"""Datasets (.npz files or one sharded folder) -> normalised episodes split by instance, and window sampling.

:func:`load_training_data` reads one or more dataset files of the same system (same dt and
episode length), concatenates their episodes, splits them **by instance** into training and
validation episodes (``vcnode.data.split.split_instances``), fits the observation
:class:`~vcnode.data.normalize.MinMaxNormalizer` on the *training* episodes only and
normalises actions by the system's control limits. Everything is kept as whole episodes
(float32): ``x (E, T, dx)``, ``u (E, T, du)`` in [0, 1]; windows of 61 steps are gathered on
the fly (:func:`sample_windows`), so every (instance, start) pair is a possible window
without materialising them all.

A sharded dataset (a folder, :mod:`vcnode.data.shards`) is not loaded: its episodes stay in
memory-mapped shards (:class:`~vcnode.data.stream.ShardedEpisodes`) and each batch's windows are
read and normalised when drawn (:class:`StreamedEpisodes`), so memory stays bounded by a batch.
The split, the statistics (one streamed pass over the training episodes) and, for the same
``(instance, start)`` draws, the windows are the same as for the ``.npz`` of the same config.
Both kinds of episodes are an :class:`EpisodeSource`: ``gather(instance, start, length)``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, Sequence

import numpy as np
import torch

from vcnode.data.generate import Dataset, DatasetError, load_dataset
from vcnode.data.normalize import MinMaxNormalizer
from vcnode.data.shards import is_sharded
from vcnode.data.split import split_instances
from vcnode.data.stream import ShardedEpisodes
from vcnode.data.windows import WINDOW


class EpisodeSource(Protocol):
    """Normalised episodes that windows are cut from: ``n_episodes`` E, ``n_steps`` T, ``obs_dim``,
    ``action_dim`` and ``gather(instance (B,), start (B,), length) -> (x (B, length, dx),
    u (B, length, du))`` float32 tensors in normalised units."""

    n_episodes: int
    n_steps: int
    obs_dim: int
    action_dim: int

    def gather(self, instance: torch.Tensor, start: torch.Tensor,
               length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor]: ...


@dataclass
class InMemoryEpisodes:
    """Episodes held as tensors ``x (E, T, dx)``, ``u (E, T, du)`` (float32, normalised)."""

    x: torch.Tensor
    u: torch.Tensor

    @property
    def n_episodes(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.x.shape[1])

    @property
    def obs_dim(self) -> int:
        return int(self.x.shape[-1])

    @property
    def action_dim(self) -> int:
        return int(self.u.shape[-1])

    def gather(self, instance: torch.Tensor, start: torch.Tensor,
               length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor]:
        return gather(self.x, self.u, instance, start, length)


@dataclass
class StreamedEpisodes:
    """The episodes ``index (E,)`` (global indices) of a sharded dataset, normalised when read."""

    episodes: ShardedEpisodes
    index: np.ndarray
    x_norm: MinMaxNormalizer
    u_norm: MinMaxNormalizer

    @property
    def n_episodes(self) -> int:
        return int(self.index.size)

    @property
    def n_steps(self) -> int:
        return int(self.episodes.n_steps)

    @property
    def obs_dim(self) -> int:
        return int(self.episodes.obs_dim)

    @property
    def action_dim(self) -> int:
        return int(self.episodes.action_dim)

    def gather(self, instance: torch.Tensor, start: torch.Tensor,
               length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor]:
        x, u = self.episodes.gather(self.index[np.asarray(instance, dtype=np.int64)], np.asarray(start), length)
        return _tensor(self.x_norm.transform(x)), _tensor(self.u_norm.transform(u))


def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))


@dataclass
class TrainData:
    """Normalised episodes of one system, split by instance (see module docstring).

    ``train``/``val``: the training and validation episodes (:class:`EpisodeSource`; in memory
    for ``.npz`` files, streamed for a sharded folder); ``p_train (E_tr, P)``, ``p_val`` the raw
    physical parameters per episode (for the oracle); ``train_idx``/``val_idx`` index the
    concatenated episodes of the files. ``x_train (E_tr, T, dx)``, ``u_train``, ``x_val``,
    ``u_val``: the in-memory tensors (float32, normalised units; in-memory data only).
    """

    train: EpisodeSource
    val: EpisodeSource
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
    def streamed(self) -> bool:
        """True when the episodes are read from shards as they are drawn."""
        return not isinstance(self.train, InMemoryEpisodes)

    def _memory(self, source: EpisodeSource) -> InMemoryEpisodes:
        if not isinstance(source, InMemoryEpisodes):
            raise TypeError("streamed data has no in-memory episodes; draw windows with gather()")
        return source

    @property
    def x_train(self) -> torch.Tensor:
        return self._memory(self.train).x

    @property
    def u_train(self) -> torch.Tensor:
        return self._memory(self.train).u

    @property
    def x_val(self) -> torch.Tensor:
        return self._memory(self.val).x

    @property
    def u_val(self) -> torch.Tensor:
        return self._memory(self.val).u

    @property
    def obs_dim(self) -> int:
        return int(self.train.obs_dim)

    @property
    def action_dim(self) -> int:
        return int(self.train.action_dim)

    @property
    def n_steps(self) -> int:
        """Observations per episode T."""
        return int(self.train.n_steps)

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
    verify: bool = True,
) -> TrainData:
    """Load, concatenate, split by instance and normalise (see the module docstring); with
    ``x_norm`` the observations use those statistics instead of the training instances' own
    (fine-tuning a checkpoint keeps its normalisation). A folder is a sharded dataset, streamed
    (it must be the only path; ``verify`` checks every shard's sha256 first).

    Raises :class:`DatasetError` (one readable message) for unreadable files, mismatched files,
    a ``system`` other than the data's, episodes shorter than a window, or too few episodes."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [str(p) for p in paths]
    if not paths:
        raise DatasetError("no dataset file given")
    if any(is_sharded(p) for p in paths):
        if len(paths) > 1:
            raise DatasetError(f"a sharded dataset is streamed on its own; give only it, not also "
                               f"{', '.join(p for p in paths if not is_sharded(p)) or 'another folder'}")
        return _load_sharded(paths[0], val_fraction, seed, system, x_norm, verify)
    datasets = [load_dataset(p) for p in paths]
    first = datasets[0]
    _check_episodes(paths[0], first.system, first.n_steps, system)
    x, u, params = _concat(datasets, paths)
    n = x.shape[0]
    train_idx, val_idx = _split(n, val_fraction, seed)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise DatasetError(f"{', '.join(paths)}: the data holds NaN or infinite values")
    if x_norm is None:
        x_norm = MinMaxNormalizer.fit(x[train_idx])
    _check_norm(x_norm, x.shape[-1])
    u_norm = action_normalizer(first.system, u.shape[-1])
    sources = [dict(path=str(Path(p)), episodes=d.n_episodes, steps=d.n_steps, seed=d.seed, config=d.config)
               for p, d in zip(paths, datasets)]
    return TrainData(
        train=InMemoryEpisodes(_tensor(x_norm.transform(x[train_idx])), _tensor(u_norm.transform(u[train_idx]))),
        val=InMemoryEpisodes(_tensor(x_norm.transform(x[val_idx])), _tensor(u_norm.transform(u[val_idx]))),
        p_train=_tensor(params[train_idx]), p_val=_tensor(params[val_idx]),
        x_norm=x_norm, u_norm=u_norm, system=first.system, dt=float(first.dt),
        train_idx=train_idx, val_idx=val_idx, sources=sources,
    )


def _check_episodes(path: str, data_system: str, n_steps: int, system: str | None) -> None:
    if system is not None and data_system != system:
        raise DatasetError(f"{path} holds system {data_system!r}, not {system!r}")
    if n_steps < WINDOW:
        raise DatasetError(f"{path}: episodes of {n_steps} steps are shorter than a window ({WINDOW})")


def _split(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    train_idx, val_idx = split_instances(n, val_fraction, seed)
    if len(train_idx) == 0 or len(val_idx) == 0:
        raise DatasetError(f"{n} episodes cannot be split into training and validation instances "
                           f"(val_fraction {val_fraction}); generate more episodes")
    return train_idx, val_idx


def _check_norm(x_norm: MinMaxNormalizer, obs_dim: int) -> None:
    if x_norm.min.shape[-1] != obs_dim:
        raise DatasetError(f"the data has {obs_dim} observation features, the given normalisation "
                           f"{x_norm.min.shape[-1]}")


def _load_sharded(path: str, val_fraction: float, seed: int, system: str | None,
                  x_norm: MinMaxNormalizer | None, verify: bool) -> TrainData:
    """:func:`load_training_data` of one sharded folder: one streamed pass for the finiteness check
    and the training episodes' statistics, then windows read as drawn."""
    episodes = ShardedEpisodes(path, verify=verify)
    _check_episodes(path, episodes.system, episodes.n_steps, system)
    train_idx, val_idx = _split(episodes.n_episodes, val_fraction, seed)
    is_train = np.zeros(episodes.n_episodes, dtype=bool)
    is_train[train_idx] = True
    lo = np.full(episodes.obs_dim, np.inf)
    hi = np.full(episodes.obs_dim, -np.inf)
    done = 0
    for x, u in episodes.blocks():
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise DatasetError(f"{path}: the data holds NaN or infinite values")
        mine = x[is_train[done:done + x.shape[0]]]
        done += x.shape[0]
        if mine.size:
            lo = np.minimum(lo, mine.reshape(-1, episodes.obs_dim).min(axis=0))
            hi = np.maximum(hi, mine.reshape(-1, episodes.obs_dim).max(axis=0))
    if x_norm is None:
        x_norm = MinMaxNormalizer(lo, hi)  # min and max are exact: the same as fitting in memory
    _check_norm(x_norm, episodes.obs_dim)
    u_norm = action_normalizer(episodes.system, episodes.action_dim)
    sources = [dict(path=str(Path(path)), episodes=episodes.n_episodes, steps=episodes.n_steps, seed=episodes.seed,
                    config=episodes.config, shards=len(episodes.manifest.shards),
                    shard_episodes=episodes.manifest.shard_episodes)]
    return TrainData(
        train=StreamedEpisodes(episodes, train_idx, x_norm, u_norm),
        val=StreamedEpisodes(episodes, val_idx, x_norm, u_norm),
        p_train=_tensor(episodes.params[train_idx]), p_val=_tensor(episodes.params[val_idx]),
        x_norm=x_norm, u_norm=u_norm, system=episodes.system, dt=float(episodes.dt),
        train_idx=train_idx, val_idx=val_idx, sources=sources,
    )


def gather(x: torch.Tensor, u: torch.Tensor, instance: torch.Tensor, start: torch.Tensor,
           length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor]:
    """Windows ``(x (B, length, dx), u (B, length, du))`` at ``(instance (B,), start (B,))``."""
    steps = start.unsqueeze(1) + torch.arange(length).unsqueeze(0)
    inst = instance.unsqueeze(1)
    return x[inst, steps], u[inst, steps]


def draw_windows(n_episodes: int, n_steps: int, batch: int, generator: torch.Generator,
                 length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor]:
    """``(instance (B,), start (B,))`` of ``batch`` windows drawn uniformly over (episode, start):
    ``randint`` of the episodes, then of the starts, from ``generator``."""
    instance = torch.randint(0, n_episodes, (batch,), generator=generator)
    start = torch.randint(0, n_steps - length + 1, (batch,), generator=generator)
    return instance, start


def sample_windows(x: torch.Tensor, u: torch.Tensor, batch: int, generator: torch.Generator,
                   length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``batch`` windows drawn uniformly over (episode, start) of episodes ``x (E, T, dx)``:
    ``(x (B, length, dx), u (B, length, du), instance (B,))``."""
    instance, start = draw_windows(x.shape[0], x.shape[1], batch, generator, length)
    xw, uw = gather(x, u, instance, start, length)
    return xw, uw, instance


def sample_from(source: EpisodeSource, batch: int, generator: torch.Generator,
                length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`sample_windows` of any :class:`EpisodeSource` (the same draws, the same windows)."""
    instance, start = draw_windows(source.n_episodes, source.n_steps, batch, generator, length)
    xw, uw = source.gather(instance, start, length)
    return xw, uw, instance


def fixed_windows(x: torch.Tensor | EpisodeSource, u: torch.Tensor | None, n: int, seed: int,
                  length: int = WINDOW) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``n`` windows drawn once with ``seed`` (the same every epoch), for validation; as
    :func:`sample_windows`, of episodes ``x``, ``u`` or of an :class:`EpisodeSource` ``x`` (``u``
    None)."""
    generator = torch.Generator().manual_seed(int(seed) + 7919)
    if u is None:
        return sample_from(x, n, generator, length)
    return sample_windows(x, u, n, generator, length)


__all__ = ["EpisodeSource", "InMemoryEpisodes", "StreamedEpisodes", "TrainData", "action_normalizer", "draw_windows",
           "fixed_windows", "gather", "load_training_data", "sample_from", "sample_windows"]
