"""Train/test split by instance: disjoint, complete, seeded; windows follow their instance."""

import numpy as np
import pytest

from vcnode.data.generate import GenerateConfig, generate_dataset
from vcnode.data.split import split_dataset, split_instances
from vcnode.data.windows import make_windows


def test_split_instances():
    train, test = split_instances(1000, 0.2, seed=0)
    assert len(train) == 800 and len(test) == 200
    assert not set(train) & set(test) and set(train) | set(test) == set(range(1000))
    again = split_instances(1000, 0.2, seed=0)
    assert np.array_equal(again[1], test)
    assert not np.array_equal(split_instances(1000, 0.2, seed=1)[1], test)
    assert not np.array_equal(test, np.arange(800, 1000))  # shuffled, not the tail
    with pytest.raises(ValueError):
        split_instances(10, 1.5)


def test_split_dataset_keeps_whole_instances():
    ds = generate_dataset(GenerateConfig("pendulum", episodes=50, steps=80, seed=2))
    train, test = split_dataset(ds, 0.2, seed=4)
    assert train.n_episodes == 40 and test.n_episodes == 10
    # no instance (identified by its parameter vector) is on both sides
    train_p = {p.tobytes() for p in train.params}
    assert not any(p.tobytes() in train_p for p in test.params)
    # windows cut from the test set come only from test instances of the original dataset
    train_idx, test_idx = split_instances(50, 0.2, seed=4)
    w = make_windows(test.x, test.u, stride=5)
    source = test_idx[w.instance]
    assert set(source.tolist()) == set(test_idx.tolist()) and not set(source.tolist()) & set(train_idx.tolist())
    for k in range(0, len(w), 7):
        assert np.array_equal(w.x[k], ds.x[source[k], w.start[k]:w.start[k] + 61])
