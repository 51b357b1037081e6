"""Min-max normalisation: [0, 1] per feature, exact round trip, JSON-safe statistics, zero range."""

import json

import numpy as np
import pytest
import torch

from vcnode.data.normalize import MinMaxNormalizer


def test_fit_transform_round_trip():
    rng = np.random.default_rng(0)
    x = rng.normal([0.0, 5.0, -3.0], [1.0, 10.0, 0.1], size=(50, 20, 3))
    n = MinMaxNormalizer.fit(x)
    y = n.transform(x)
    assert np.allclose(y.reshape(-1, 3).min(0), 0.0) and np.allclose(y.reshape(-1, 3).max(0), 1.0)
    assert np.allclose(n.inverse(y), x, atol=1e-12)
    t = torch.as_tensor(x, dtype=torch.float32)
    yt = n.transform(t)
    assert yt.dtype == torch.float32 and torch.allclose(n.inverse(yt), t, atol=1e-5)


def test_json_round_trip():
    n = MinMaxNormalizer.fit(np.random.default_rng(1).normal(size=(100, 4)))
    m = MinMaxNormalizer.from_dict(json.loads(json.dumps(n.to_dict())))
    assert np.array_equal(m.min, n.min) and np.array_equal(m.max, n.max)
    for bad in ({}, {"min": [0.0], "max": [-1.0]}, {"min": [0.0, 1.0], "max": [1.0]}, {"kind": "zscore", "min": [0], "max": [1]}):
        with pytest.raises(ValueError):
            MinMaxNormalizer.from_dict(bad)


def test_zero_range_and_bounds():
    x = np.stack([np.full(10, 3.0), np.linspace(-1, 1, 10)], axis=1)
    n = MinMaxNormalizer.fit(x)
    y = n.transform(x)
    assert np.all(np.isfinite(y)) and np.all(y[:, 0] == 0.0)
    assert np.allclose(n.inverse(y), x)
    a = MinMaxNormalizer.from_bounds([-2.0], [2.0])
    assert np.allclose(a.transform(np.array([[-2.0], [0.0], [2.0]]))[:, 0], [0.0, 0.5, 1.0])
    assert MinMaxNormalizer.from_bounds(np.zeros(0), np.zeros(0)).transform(np.zeros((3, 0))).shape == (3, 0)
    with pytest.raises(ValueError):
        MinMaxNormalizer.fit(np.zeros((0, 2)))
