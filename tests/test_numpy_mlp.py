"""The numpy inference copy of an MLP computes what the torch MLP computes."""

import numpy as np
import pytest
import torch

from vcnode.models.layers import MLP
from vcnode.models.numpy_mlp import NumpyMLP, numpy_copy

pytestmark = pytest.mark.unit


@pytest.fixture
def mlp():
    torch.manual_seed(0)
    return MLP(16, 3, hidden=64, hidden_layers=3).eval()


def test_value_and_jacobian_equal_torch_to_float32_rounding(mlp):
    x = np.random.default_rng(1).standard_normal((24, 16)).astype(np.float32)
    y, jac = NumpyMLP(mlp).value_and_jacobian(x)
    with torch.no_grad():
        y_ref, jac_ref = mlp.value_and_jacobian(torch.as_tensor(x))
    np.testing.assert_allclose(y, y_ref.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(jac, jac_ref.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(NumpyMLP(mlp)(x), y, rtol=0, atol=0)
    # and the Jacobian is the derivative: a central difference along a random direction
    d = np.random.default_rng(2).standard_normal(16).astype(np.float64)
    f = NumpyMLP(mlp)  # float64 inputs are computed in float64: a small step stays clear of the ReLU kinks
    h = 1e-5
    fd = (f(x + h * d) - f(x - h * d)) / (2 * h)
    np.testing.assert_allclose(fd, jac @ d, rtol=1e-4, atol=1e-5)


def test_a_copy_is_refused_when_it_does_not_reproduce_the_function(mlp):
    assert numpy_copy(mlp) is not None
    assert numpy_copy(mlp, of=lambda x: mlp(x) + 1.0) is None  # e.g. a model whose decode is more than its MLP
    assert numpy_copy(torch.nn.Linear(16, 3)) is None


def test_the_shipped_predictor_decodes_as_its_torch_model(shipped_predictor):
    p = shipped_predictor
    assert p._decoder_np is not None and p._encoder_np is not None
    z = np.random.default_rng(3).standard_normal((2, 24, p.latent_dim)).astype(np.float32)
    x, jac = p.decode_with_jacobian(z)
    with torch.no_grad():
        ref = p.model.decode(torch.as_tensor(z)).numpy().astype(np.float64)
    np.testing.assert_allclose(x, p.x_norm.inverse(ref), rtol=1e-5, atol=1e-5)
    assert jac.shape == (2, 24, p.obs_dim, p.latent_dim)
    obs = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 3.0]])
    with torch.no_grad():
        z_ref = p.model.encode(torch.as_tensor(p.x_norm.transform(obs), dtype=torch.float32)).numpy()
    np.testing.assert_allclose(p.encode(obs), z_ref, rtol=1e-5, atol=1e-5)
