"""Excitation signals: Perlin actions are smooth (high lag-1 autocorrelation), uniform ones are
white, both stay within the control limits; mixed is half and half; everything seeded."""

import numpy as np
import pytest

from vcnode.data.excitation import make_actions, mixed_actions, perlin_actions, uniform_actions

LOW, HIGH = np.array([-2.0, 0.0]), np.array([2.0, 5.0])


def lag1(a: np.ndarray) -> np.ndarray:
    """Lag-1 autocorrelation of each series, a (E, T) -> (E,)."""
    a = a - a.mean(axis=1, keepdims=True)
    return (a[:, 1:] * a[:, :-1]).sum(1) / np.maximum((a * a).sum(1), 1e-12)


def test_shapes_and_limits():
    rng = np.random.default_rng(0)
    for f in (uniform_actions, perlin_actions, mixed_actions):
        a = f(rng, 300, 400, LOW, HIGH)
        assert a.shape == (300, 400, 2)
        assert np.all(a >= LOW) and np.all(a <= HIGH)
    p = perlin_actions(rng, 300, 400, LOW, HIGH)
    # Perlin actions use the range, not a sliver around its centre
    assert np.all(p.min((0, 1)) < LOW + 0.05 * (HIGH - LOW)) and np.all(p.max((0, 1)) > HIGH - 0.05 * (HIGH - LOW))
    assert uniform_actions(rng, 4, 6, np.zeros(0), np.zeros(0)).shape == (4, 6, 0)


def test_perlin_is_temporally_correlated_uniform_is_not():
    rng = np.random.default_rng(1)
    p = perlin_actions(rng, 200, 500, [-2.0], [2.0])[..., 0]
    u = uniform_actions(rng, 200, 500, [-2.0], [2.0])[..., 0]
    assert lag1(p).mean() > 0.9 and lag1(p).min() > 0.6
    assert abs(lag1(u).mean()) < 0.02
    # different episodes have different time scales: zero-crossing rates spread out
    crossings = (np.diff(np.sign(p), axis=1) != 0).sum(1)
    assert crossings.max() > 3 * max(crossings.min(), 1)


def test_mixed_is_half_perlin_half_uniform():
    a = mixed_actions(np.random.default_rng(2), 400, 300, [-1.0], [1.0])[..., 0]
    smooth = lag1(a) > 0.5
    assert 0.4 < smooth.mean() < 0.6
    assert np.all(np.abs(lag1(a[~smooth])) < 0.25)


def test_seeded_and_named():
    a = make_actions("perlin", np.random.default_rng(3), 5, 50, LOW, HIGH)
    assert np.array_equal(a, perlin_actions(np.random.default_rng(3), 5, 50, LOW, HIGH))
    assert not np.array_equal(a, perlin_actions(np.random.default_rng(4), 5, 50, LOW, HIGH))
    with pytest.raises(ValueError, match="unknown action kind"):
        make_actions("sine", np.random.default_rng(0), 1, 1, LOW, HIGH)
