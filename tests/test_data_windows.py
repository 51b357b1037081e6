"""Windows: 61 steps = 30 context pairs + current state + 30 future, never across instances."""

import numpy as np
import pytest

from vcnode.data.generate import GenerateConfig, generate_dataset
from vcnode.data.windows import CONTEXT, HORIZON, WINDOW, make_windows, window_index, window_starts


def coded(E: int, T: int):
    """x[e, t] = (1000 e + t, -t), u[e, t] = 1000 e + t + 0.5: every entry says where it is from."""
    e, t = np.meshgrid(np.arange(E), np.arange(T), indexing="ij")
    x = np.stack([1000.0 * e + t, -t.astype(float)], axis=-1)
    return x, (1000.0 * e + t + 0.5)[..., None]


def test_layout():
    assert (CONTEXT, HORIZON, WINDOW) == (30, 30, 61)
    x, u = coded(4, 200)
    w = make_windows(x, u, stride=7)
    n_per = len(range(0, 200 - 61 + 1, 7))
    assert w.x.shape == (4 * n_per, 61, 2) and w.u.shape == (4 * n_per, 61, 1) and len(w) == 4 * n_per
    for k in range(len(w)):
        e, s = w.instance[k], w.start[k]
        assert np.array_equal(w.x[k, :, 0], 1000 * e + s + np.arange(61))  # one instance, consecutive
        assert np.array_equal(w.u[k, :, 0], 1000 * e + s + np.arange(61) + 0.5)
    # context pairs, current state, future controls and targets sit where the contract says
    k = 5
    s = w.start[k]
    assert np.array_equal(w.x[k, :CONTEXT, 1], -(s + np.arange(30)))
    assert w.x[k, CONTEXT, 1] == -(s + 30)
    assert np.array_equal(w.u[k, CONTEXT:CONTEXT + HORIZON, 0] % 1000, (s + 30 + np.arange(30)) % 1000 + 0.5)
    assert np.array_equal(w.x[k, CONTEXT + 1:, 1], -(s + 31 + np.arange(30)))


def test_never_straddles_and_covers_the_last_window():
    x, u = coded(3, 61 + 9)
    w = make_windows(x, u, stride=3)
    assert np.array_equal(np.unique(w.start), [0, 3, 6, 9])
    assert np.all((w.x[:, :, 0] // 1000) == w.instance[:, None])
    assert len(make_windows(*coded(2, 60))) == 0  # too short for one window
    assert np.array_equal(window_starts(61), [0])


def test_episode_subset_and_real_data_convention():
    ds = generate_dataset(GenerateConfig("pendulum", episodes=6, steps=120, seed=1))
    w = make_windows(ds.x, ds.u, stride=20, episodes=np.array([1, 4]))
    assert set(w.instance.tolist()) == {1, 4}
    inst, start = window_index(6, 120, stride=20, episodes=np.array([1, 4]))
    assert np.array_equal(inst, w.instance) and np.array_equal(start, w.start)
    for k in range(len(w)):
        assert np.array_equal(w.x[k], ds.x[w.instance[k], w.start[k]:w.start[k] + 61])
    with pytest.raises(ValueError):
        make_windows(ds.x, ds.u[:, :-1])
