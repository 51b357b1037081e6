"""Domain randomisation: N(nominal, 0.3 nominal) truncated to [0.4, 1.6] nominal, or uniform over
that interval; seeded."""

import numpy as np
import pytest
from scipy import stats

from vcnode.data.randomize import sample_params, truncated_normal_around, uniform_around
from vcnode.systems import get_system


def test_truncation_mean_and_std():
    pend = get_system("pendulum")
    p = sample_params(pend, 200_000, np.random.default_rng(0))
    nominal = np.array([10.0, 1.0, 1.0])
    assert p.shape == (200_000, 3)
    assert np.all(p >= 0.4 * nominal) and np.all(p <= 1.6 * nominal)
    # the truncation is really exercised: values reach close to both bounds
    assert np.all(p.min(0) < 0.42 * nominal) and np.all(p.max(0) > 1.58 * nominal)
    ref_std = stats.truncnorm(-2, 2, loc=0, scale=0.3).std()  # ±0.6 = ±2σ
    assert np.allclose(p.mean(0), nominal, rtol=0.005)
    assert np.allclose(p.std(0) / nominal, ref_std, rtol=0.01)
    # independent parameters
    c = np.corrcoef(p.T)
    assert np.abs(c[np.triu_indices(3, 1)]).max() < 0.01


def test_seeded():
    pend = get_system("pendulum")
    a = sample_params(pend, 50, np.random.default_rng(5))
    assert np.array_equal(a, sample_params(pend, 50, np.random.default_rng(5)))
    assert not np.array_equal(a, sample_params(pend, 50, np.random.default_rng(6)))


def test_negative_nominal_and_spiral_uses_its_own_sampler():
    p = truncated_normal_around(np.array([-2.0, 0.0]), 10_000, np.random.default_rng(0))
    assert np.all((p[:, 0] >= -3.2) & (p[:, 0] <= -0.8)) and np.all(p[:, 1] == 0.0)
    spiral = get_system("spiral")
    w = sample_params(spiral, 1000, np.random.default_rng(0))
    assert np.array_equal(w, spiral.sample_params(np.random.default_rng(0), 1000))
    assert np.all(w[:, 1] * w[:, 2] < 0)
    with pytest.raises(ValueError):
        truncated_normal_around(np.ones(2), -1, np.random.default_rng(0))


def test_uniform_fills_the_interval_evenly_and_puts_more_at_the_ends():
    pend = get_system("pendulum")
    nominal = np.array([10.0, 1.0, 1.0])
    u = sample_params(pend, 100_000, np.random.default_rng(1), "uniform")
    assert u.shape == (100_000, 3)
    assert np.all(u >= 0.4 * nominal) and np.all(u <= 1.6 * nominal)
    for j in range(3):  # each parameter uniform over [0.4, 1.6] x nominal
        assert stats.kstest(u[:, j] / nominal[j], stats.uniform(0.4, 1.2).cdf).pvalue > 1e-3
    n = sample_params(pend, 100_000, np.random.default_rng(1))
    assert stats.kstest(n[:, 0] / 10.0, stats.uniform(0.4, 1.2).cdf).pvalue < 1e-6
    ratio = lambda p: p[:, 0] / p[:, 2]  # g/l: how fast the pendulum swings
    assert np.mean(ratio(u) < 5) > 2 * np.mean(ratio(n) < 5)
    assert np.mean(ratio(u) > 20) > 2 * np.mean(ratio(n) > 20)
    assert np.array_equal(u, sample_params(pend, 100_000, np.random.default_rng(1), "uniform"))
    neg = uniform_around(np.array([-2.0]), 1000, np.random.default_rng(0))
    assert np.all((neg >= -3.2) & (neg <= -0.8))


def test_unknown_distribution_and_own_sampler_refuse_clearly():
    with pytest.raises(ValueError, match="unknown parameter distribution 'wide'"):
        sample_params(get_system("pendulum"), 3, np.random.default_rng(0), "wide")
    with pytest.raises(ValueError, match="its own way"):
        sample_params(get_system("spiral"), 3, np.random.default_rng(0), "uniform")
