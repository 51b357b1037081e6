"""VCNODETI: shapes, gradients through every part, the identified system, sampling, training."""

import numpy as np
import pytest
import torch

from vcnode.models.base import Identification
from vcnode.models.config import VCNODETIConfig
from vcnode.models.latent import zoh_discretise
from vcnode.models.registry import MODEL_KINDS, build_model
from vcnode.models.solvers import rollout
from vcnode.models.vcnodeti import VCNODETI

torch.set_num_threads(1)


def small_config(**kw) -> VCNODETIConfig:
    base = dict(obs_dim=3, action_dim=1, latent_dim=6, embed_dim=4, hidden=32, hidden_layers=2, lstm_hidden=8)
    return VCNODETIConfig(**{**base, **kw})


def make_model(seed: int = 0, **kw) -> VCNODETI:
    torch.manual_seed(seed)
    return VCNODETI(small_config(**kw))


def windows(batch: int, dx: int = 3, du: int = 1, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(batch, 61, dx, generator=g), torch.rand(batch, 61, du, generator=g)


def test_default_architecture_is_the_papers():
    m = VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1))
    linears = [l for l in m.encoder if isinstance(l, torch.nn.Linear)]
    assert [l.out_features for l in linears] == [128, 128, 128, 128, 16]
    assert sum(isinstance(l, torch.nn.ReLU) for l in m.decoder) == 4
    lstm = m.dynamics_encoder.lstm
    assert (lstm.num_layers, lstm.hidden_size, lstm.bidirectional) == (2, 32, True)
    assert isinstance(m.phi_dynamics, torch.nn.Sequential)
    assert MODEL_KINDS["vcnodeti"] == (VCNODETIConfig, VCNODETI)
    assert isinstance(build_model("vcnodeti", small_config()), VCNODETI)


def test_identify_shapes_and_zoh_consistency():
    m = make_model()
    x, u = windows(5)
    ident = m.identify(x[:, :30], u[:, :30])
    assert isinstance(ident, Identification)
    assert ident.d_mean.shape == ident.d_logvar.shape == (5, 4)
    assert ident.A_d.shape == (5, 6, 6) and ident.B_d.shape == (5, 6, 1) and ident.o_d.shape == (5, 6)
    assert ident.eigenvalues.shape == (5, 6) and ident.eigenvalues.is_complex()
    assert torch.allclose(ident.A_d, torch.linalg.matrix_exp(ident.delta), atol=1e-6)
    # A_d is the exact discretisation of F = Δ/dt: the predict rollout uses the same matrices
    z0 = m.encode(x[:, 30])
    z = z0
    for k in range(3):
        z = torch.einsum("bij,bj->bi", ident.A_d, z) + ident.B_d[:, :, 0] * u[:, 30 + k] + ident.o_d
    pred = m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:33])
    assert torch.allclose(pred[0, :, 2], m.decode(z), atol=1e-5)


def test_predict_shapes_mean_and_seeded_samples():
    m = make_model()
    x, u = windows(4)
    args = (x[:, :30], u[:, :30], x[:, 30], u[:, 30:60])
    mean = m.predict(*args, samples=0)
    assert mean.shape == (1, 4, 30, 3)
    assert torch.equal(mean, m.predict(*args, samples=0))
    s1 = m.predict(*args, samples=3, generator=torch.Generator().manual_seed(7))
    s2 = m.predict(*args, samples=3, generator=torch.Generator().manual_seed(7))
    s3 = m.predict(*args, samples=3, generator=torch.Generator().manual_seed(8))
    assert s1.shape == (3, 4, 30, 3) and torch.equal(s1, s2) and not torch.equal(s1, s3)
    assert not torch.allclose(s1[0], s1[1])  # draws differ from one another


@pytest.mark.parametrize("solver", ["euler", "rk4", "dopri5"])
def test_predict_solvers_agree_with_exact(solver):
    m = make_model(delta_init_scale=0.3)
    x, u = windows(2)
    args = (x[:, :30], u[:, :30], x[:, 30], u[:, 30:60])
    exact = m.predict(*args, solver="exact")
    other = m.predict(*args, solver=solver)
    tol = 5e-2 if solver == "euler" else 1e-4  # euler is only first-order: A = I + Δ vs e^Δ
    assert (other - exact).abs().max().item() < tol


def test_zero_action_dim_model_works():
    m = make_model(action_dim=0)
    x, u = windows(3, du=0)
    assert u.shape == (3, 61, 0)
    assert m.identify(x[:, :30], u[:, :30]).B_d.shape == (3, 6, 0)
    assert m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60], samples=2).shape == (2, 3, 30, 3)
    out = m.training_loss(x, u, teacher_forcing=0.3, generator=torch.Generator().manual_seed(0))
    out["loss"].backward()
    assert torch.isfinite(out["loss"])


@pytest.mark.parametrize("rank_one", [False, True])
@pytest.mark.parametrize("phi", [False, True])
def test_training_loss_gradients_reach_every_part(rank_one, phi):
    m = make_model(rank_one=rank_one, phi_dynamics=phi)
    x, u = windows(8)
    out = m.training_loss(x, u, teacher_forcing=0.5, generator=torch.Generator().manual_seed(0), noise_std=0.01)
    assert set(out) >= {"loss", "recon", "kl", "autoencoder"}
    assert all(v.ndim == 0 and torch.isfinite(v) for v in out.values())
    assert out["kl"] >= 0 and out["recon"] > 0
    out["loss"].backward()
    for name, p in m.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, f"no gradient reaches {name}"
    if rank_one:
        ident = m.identify(x[:, :30], u[:, :30])
        assert torch.linalg.matrix_rank(ident.delta).max() == 1


def test_training_loss_is_seeded_and_uses_its_options():
    m = make_model()
    x, u = windows(8)

    def loss(seed, **kw):
        return m.training_loss(x, u, generator=torch.Generator().manual_seed(seed), **kw)["loss"].item()

    assert loss(0) == loss(0)
    assert loss(0) != loss(1)  # start points and the reparameterised draw depend on the seed
    assert loss(0, noise_std=0.1) != loss(0)
    assert loss(0, teacher_forcing=1.0) != loss(0, teacher_forcing=0.0)
    with pytest.raises(ValueError, match="teacher_forcing"):
        loss(0, teacher_forcing=1.5)
    with pytest.raises(ValueError, match=r"x must be \(B, 61, 3\)"):
        m.training_loss(x[:, :60], u[:, :60])


def test_full_teacher_forcing_scores_one_step_predictions():
    """With p = 1 every input is the encoded true state, so recon equals the mean one-step error."""
    m = make_model(beta=0.0, autoencoder_weight=0.0)
    x, u = windows(6)
    d = m.posterior(x[:, :30], u[:, :30])[0]
    # posterior mean instead of a draw: make the variance vanish
    with torch.no_grad():
        m.dynamics_encoder.to_stats.bias[4:] = -60.0
        m.dynamics_encoder.to_stats.weight[4:] = 0.0
    out = m.training_loss(x, u, teacher_forcing=1.0, generator=torch.Generator().manual_seed(3))
    disc = zoh_discretise(m.system(m.posterior(x[:, :30], u[:, :30])[0]))
    z = m.encode(x[:, :60])
    z_next = torch.einsum("bij,btj->bti", disc.A_d, z) + torch.einsum("bij,btj->bti", disc.B_d, u[:, :60])
    err = ((m.decode(z_next + disc.o_d[:, None]) - x[:, 1:]) ** 2).mean(-1)  # (B, 60)
    g = torch.Generator().manual_seed(3)  # replay the loss's draws: the embedding noise, then starts
    torch.randn((1, 6, 4), generator=g)
    start = torch.randint(0, 31, (6,), generator=g)
    mask = torch.arange(1, 61)[None] > start[:, None]
    expected = (err * mask).sum() / mask.sum()
    assert torch.allclose(out["recon"], expected, rtol=1e-4), (out["recon"], expected)
    assert d.shape == (6, 4)


def test_a_few_steps_of_training_fit_a_linear_system():
    """A real fit: windows of a damped oscillator with input; the loss falls by more than half."""
    rng = np.random.default_rng(0)
    A = np.array([[0.98, 0.1], [-0.1, 0.98]])
    x = np.zeros((64, 61, 2))
    x[:, 0] = rng.uniform(-1, 1, (64, 2))
    u = rng.uniform(-1, 1, (64, 61, 1))
    for t in range(60):
        x[:, t + 1] = x[:, t] @ A.T + 0.1 * u[:, t] * np.array([0.0, 1.0])
    x, u = torch.tensor(x, dtype=torch.float32), torch.tensor(u, dtype=torch.float32)
    m = make_model(obs_dim=2)
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(60):
        out = m.training_loss(x, u, teacher_forcing=0.2, generator=g)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(out["recon"].item())
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_bad_inputs_raise_one_clear_error():
    m = make_model()
    x, u = windows(2)
    with pytest.raises(ValueError, match="x_ctx must be"):
        m.identify(x[:, :30, :2], u[:, :30])
    with pytest.raises(ValueError, match="u_ctx must be"):
        m.identify(x[:, :30], u[:1, :30])
    with pytest.raises(ValueError, match="x0 must be"):
        m.predict(x[:, :30], u[:, :30], x[:, 30, :2], u[:, 30:60])
    with pytest.raises(ValueError, match="samples must be"):
        m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60], samples=-1)
    with pytest.raises(ValueError, match="unknown solver"):
        m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60], solver="rk45")


def test_predict_rollout_matches_solver_module():
    m = make_model()
    x, u = windows(3)
    mean = m.posterior(x[:, :30], u[:, :30])[0]
    z = rollout(m.system(mean), m.encode(x[:, 30]), u[:, 30:40], "rk4")
    assert torch.allclose(m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:40], solver="rk4")[0], m.decode(z))


def test_opt_in_spiral_options_no_offset_and_standardised_context():
    """``latent_offset=False`` removes the o head (o ≡ 0 for every window); ``context_standardize``
    feeds the LSTM the window shifted and scaled too, which leaves q(d) unchanged when the
    whole context is shifted and scaled in latent space (the standardised half is invariant)."""
    x, u = windows(4)
    plain = make_model()
    no_offset = make_model(latent_offset=False)
    assert no_offset.heads.o is None and plain.heads.o is not None
    ident = no_offset.identify(x[:, :30], u[:, :30])
    assert torch.count_nonzero(ident.o) == 0 and torch.count_nonzero(ident.o_d) == 0
    std = make_model(context_standardize=True)
    nz = std.config.latent_dim
    z = torch.randn(4, 30, nz, generator=torch.Generator().manual_seed(3))
    u_ctx = u[:, :30]
    from vcnode.models.vcnodeti import standardize_context

    moved = 2.5 * z + 0.7
    torch.testing.assert_close(standardize_context(moved), standardize_context(z), atol=1e-4, rtol=1e-4)
    # the LSTM sees [z, standardised z, u]: its input is wider by nz
    assert std.dynamics_encoder.lstm.input_size == plain.dynamics_encoder.lstm.input_size + nz
    mean, logvar = std._posterior_from_latents(z, u_ctx)
    assert mean.shape == (4, std.config.embed_dim) and torch.all(torch.isfinite(logvar))
