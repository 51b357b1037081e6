"""The spiral toy set is the paper's: W structure, 12000 x 400 trajectories on [0, 35] s,
an 80/20 split by trajectory, and trajectories equal to the matrix-exponential solution."""

import numpy as np
import pytest
import scipy.linalg

from vcnode.data.generate import GenerateConfig, generate_dataset
from vcnode.data.split import split_dataset
from vcnode.systems import get_system
from vcnode.systems.spiral import DT, Spiral, expm2


@pytest.fixture(scope="module")
def spiral_set():
    return generate_dataset(GenerateConfig("spiral", episodes=12_000, steps=400, seed=3))


def test_registered_and_interface():
    s = get_system("spiral")
    assert isinstance(s, Spiral)
    assert s.action_dim == 0 and s.state_dim == 2 and s.obs_dim == 2
    assert s.param_names == ("W11", "W12", "W21", "W22")
    assert DT == pytest.approx(35.0 / 399)
    x0 = s.initial_state(np.random.default_rng(0), 5)
    assert s.step(x0, np.zeros((5, 0)), s.sample_params(np.random.default_rng(1), 5)).shape == (5, 2)
    with pytest.raises(ValueError, match="unknown start mode"):
        s.initial_state(np.random.default_rng(0), 1, "nowhere")


def test_w_signs_and_scales_follow_the_paper():
    W = Spiral().sample_params(np.random.default_rng(0), 100_000)
    diag, off = W[:, [0, 3]], W[:, [1, 2]]
    # diagonal: -0.1 * N(0, 0.5) - 0.05  ->  mean -0.05, std 0.05
    assert np.allclose(diag.mean(0), -0.05, atol=1e-3)
    assert np.allclose(diag.std(0), 0.05, rtol=0.02)
    # off-diagonal: opposite signs always, |w| half-normal of std 0.5, W12 or W21 negated with p = 1/2
    assert np.all(W[:, 1] * W[:, 2] < 0)
    assert np.allclose(np.abs(off).mean(0), 0.5 * np.sqrt(2 / np.pi), rtol=0.02)
    assert np.allclose(np.abs(off).std(0), 0.5 * np.sqrt(1 - 2 / np.pi), rtol=0.02)
    assert np.mean(W[:, 2] < 0) == pytest.approx(0.5, abs=0.01)
    # and so almost every system spirals (complex eigenvalues)
    ev = np.linalg.eigvals(W.reshape(-1, 2, 2))
    assert np.mean(np.abs(ev.imag[:, 0]) > 0) > 0.95


def test_sampler_is_seeded():
    s = Spiral()
    a = s.sample_params(np.random.default_rng(7), 10)
    assert np.array_equal(a, s.sample_params(np.random.default_rng(7), 10))
    assert not np.array_equal(a, s.sample_params(np.random.default_rng(8), 10))


def test_closed_form_expm_matches_scipy():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(500, 2, 2))
    M[:3] *= 1e-9  # near-zero delta branch
    M[3] = [[0.3, 1.0], [0.0, 0.3]]  # defective (delta = 0)
    ref = np.stack([scipy.linalg.expm(m) for m in M])
    assert np.abs(expm2(M) - ref).max() < 1e-10


def test_dataset_shapes_and_split(spiral_set):
    ds = spiral_set
    assert ds.x.shape == (12_000, 400, 2) and ds.u.shape == (12_000, 400, 0) and ds.params.shape == (12_000, 4)
    assert ds.dt == pytest.approx(35.0 / 399)
    train, test = split_dataset(ds, 0.2, seed=0)
    assert train.n_episodes == 9_600 and test.n_episodes == 2_400
    train_rows = {r.tobytes() for r in train.params}
    assert not any(r.tobytes() in train_rows for r in test.params)  # split by trajectory


def test_trajectories_are_the_expm_solution(spiral_set):
    ds = spiral_set
    t = np.linspace(0.0, 35.0, 400)
    for e in (0, 1, 4321, 11_999):
        W = ds.params[e].reshape(2, 2)
        ref = np.stack([scipy.linalg.expm(W * tk) @ ds.x[e, 0] for tk in t])
        assert np.allclose(ds.x[e], ref, rtol=1e-9, atol=1e-9)
    r0 = np.linalg.norm(ds.x[:, 0], axis=1)
    assert r0.min() >= 0.5 and r0.max() <= 1.5  # the annulus start
