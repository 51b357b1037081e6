"""The window's least-squares fit (``vcnode.models.window_fit``) and VCNODETI's ``context_lsq`` option."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vcnode.models.config import VCNODETIConfig
from vcnode.models.vcnodeti import VCNODETI
from vcnode.models.window_fit import no_information, window_fit, window_fit_dim
from vcnode.systems import get_system

torch.set_num_threads(1)
SMALL = dict(latent_dim=4, embed_dim=4, hidden=32, hidden_layers=2, lstm_hidden=16, lstm_layers=1)


def test_it_recovers_a_linear_systems_rates_exactly():
    g = torch.Generator().manual_seed(0)
    F = torch.tensor([[-0.3, 1.2], [-0.8, -0.1]], dtype=torch.float64)
    G = torch.tensor([[0.0], [0.7]], dtype=torch.float64)
    c = torch.tensor([0.05, -0.2], dtype=torch.float64)
    dt, n = 0.05, 30
    x = torch.zeros(2, n, 2, dtype=torch.float64)
    x[:, 0] = torch.randn(2, 2, generator=g, dtype=torch.float64)
    u = torch.randn(2, n, 1, generator=g, dtype=torch.float64)
    for t in range(n - 1):
        x[:, t + 1] = x[:, t] + dt * (x[:, t] @ F.T + u[:, t] @ G.T + c)
    f = window_fit(x, u, dt)
    assert f.shape == (2, window_fit_dim(2, 1)) == (2, 2 * 3 + 2 + 3)
    theta = f[:, :6].reshape(2, 3, 2)  # rows: regressors x1, x2, u; columns: the changed feature
    assert torch.allclose(theta, torch.cat([F, G], dim=1).T.expand(2, 3, 2), atol=5e-4)  # the ridge's bias
    # the mean rate is that of the mean regressor
    r = torch.cat([x[:, :-1], u[:, :-1]], dim=-1).mean(dim=1)
    assert torch.allclose(f[:, 6:8], r[:, :2] @ F.T + r[:, 2:] @ G.T + c, atol=1e-6)
    assert torch.all(torch.isfinite(f[:, 8:]))


def test_on_a_pendulum_window_it_holds_both_rates_of_the_true_dynamics():
    system = get_system("pendulum")
    rng = np.random.default_rng(3)
    params = np.array([[10.0, 1.0, 1.0], [6.0, 1.4, 0.7], [14.0, 0.6, 1.3]])
    state = system.initial_state(rng, 3, "gym")
    xs, us = [], []
    for _ in range(30):
        u = rng.uniform(-2, 2, size=(3, 1))
        xs.append(system.observe(state))
        us.append(u)
        state = system.step(state, u, params)
    x, u = torch.tensor(np.stack(xs, 1)), torch.tensor(np.stack(us, 1))
    assert torch.all(x[..., 2].abs() < 8)  # no speed clipping in this window: the θ̇ update is linear
    theta = window_fit(x, u, 0.05)[:, :12].reshape(3, 4, 3)  # regressors cos, sin, θ̇, u -> changes of cos, sin, θ̇
    g, m, l = params.T
    np.testing.assert_allclose(theta[:, 1, 2].numpy(), 3 * g / (2 * l), rtol=1e-3)  # ∂θ̈/∂ sin θ
    np.testing.assert_allclose(theta[:, 3, 2].numpy(), 3 / (m * l ** 2), rtol=1e-3)  # ∂θ̈/∂τ
    np.testing.assert_allclose(theta[:, 2, 2].numpy(), 0.0, atol=1e-3)


def test_a_window_that_does_not_move_gives_finite_features_that_say_so():
    x = torch.full((1, 30, 3), 0.5)
    u = torch.zeros(1, 30, 1)
    f = window_fit(x, u, 0.05)
    assert torch.all(torch.isfinite(f)) and torch.allclose(f[:, :15], torch.zeros(1, 15))
    assert torch.all(f[:, 15:] < np.log(2e-6))  # log-variances at the ridge
    assert torch.equal(window_fit(x[:, :1], u[:, :1], 0.05), no_information(1, 3, 1, like=x))
    with pytest.raises(ValueError, match="at least 1 step"):
        window_fit(x[:, :0], u[:, :0], 0.05)


def test_the_option_starts_neutral_and_learns_through_its_own_path():
    torch.manual_seed(0)
    plain = VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1, **SMALL))
    fitted = VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1, context_lsq=True, **SMALL))
    missing, unexpected = fitted.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and all(k.startswith("fit_net.") for k in missing)
    g = torch.Generator().manual_seed(1)
    x, u = torch.rand(5, 61, 3, generator=g), torch.rand(5, 61, 1, generator=g)
    with torch.no_grad():
        assert torch.allclose(plain.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60]),
                              fitted.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60]))
    fitted.training_loss(x, u, generator=torch.Generator().manual_seed(0))["loss"].backward()
    assert fitted.fit_net[-1].weight.grad.abs().sum() > 0
