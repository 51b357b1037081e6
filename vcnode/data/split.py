"""Train/test split by instance (episode), never by window: every window of an instance
lands on the same side, so test windows come from systems the model never saw."""

from __future__ import annotations

import numpy as np

from vcnode.data.generate import Dataset


def split_instances(n_instances: int, test_fraction: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Shuffle ``range(n_instances)`` with ``seed`` and cut it: ``(train_idx, test_idx)``,
    both sorted, disjoint, covering everything; ``round(test_fraction · n)`` test instances."""
    if n_instances < 0:
        raise ValueError(f"n_instances must be non-negative, got {n_instances}")
    if not 0.0 <= test_fraction <= 1.0:
        raise ValueError(f"test_fraction must be within [0, 1], got {test_fraction}")
    perm = np.random.default_rng(seed).permutation(n_instances)
    n_test = int(round(test_fraction * n_instances))
    return np.sort(perm[n_test:]), np.sort(perm[:n_test])


def split_dataset(ds: Dataset, test_fraction: float = 0.2, seed: int = 0) -> tuple[Dataset, Dataset]:
    """``(train, test)`` datasets of whole episodes (see :func:`split_instances`)."""
    train, test = split_instances(ds.n_episodes, test_fraction, seed)
    return ds.subset(train), ds.subset(test)


__all__ = ["split_dataset", "split_instances"]
