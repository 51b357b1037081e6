"""VCNODET (time-variant): shapes, gradients through every part, the per-step KL, causal
filtering and generation, a few steps of training on real pendulum windows, checkpoint round-trip."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch

from vcnode.data.generate import GenerateConfig, generate_dataset
from vcnode.data.normalize import MinMaxNormalizer
from vcnode.data.windows import make_windows
from vcnode.models.base import Identification
from vcnode.models.checkpoint import load_checkpoint, save_checkpoint
from vcnode.models.latent import zoh_discretise
from vcnode.models.predictor import Predictor
from vcnode.models.registry import MODEL_KINDS, build_model
from vcnode.models.vcnodet import VCNODET, VCNODETConfig, gaussian_kl

torch.set_num_threads(1)


@functools.lru_cache(maxsize=None)
def pendulum_windows(n_windows: int = 8, seed: int = 0):
    """Real normalised pendulum windows ``x (W,61,3)``, ``u (W,61,1)`` and the normalisers (cached)."""
    ds = generate_dataset(GenerateConfig("pendulum", episodes=8, steps=80, seed=seed))
    win = make_windows(ds.x, ds.u, stride=3)
    win = win.subset(np.random.default_rng(seed).choice(len(win), n_windows, replace=False))
    x_norm, u_norm = MinMaxNormalizer.fit(ds.x), MinMaxNormalizer.from_bounds([-2.0], [2.0])
    x = torch.tensor(x_norm.transform(win.x), dtype=torch.float32)
    u = torch.tensor(u_norm.transform(win.u), dtype=torch.float32)
    return x, u, {"x": x_norm, "u": u_norm}


def make_model(seed: int = 0, **kw) -> VCNODET:
    torch.manual_seed(seed)
    base = dict(obs_dim=3, action_dim=1, latent_dim=6, embed_dim=4, hidden=32, hidden_layers=2,
                rnn_hidden=16, stat_hidden=16, stat_layers=1)
    return VCNODET(VCNODETConfig(**{**base, **kw}))


def test_registered_and_default_architecture():
    assert MODEL_KINDS["vcnodet"] == (VCNODETConfig, VCNODET)
    m = build_model("vcnodet", VCNODETConfig(obs_dim=3, action_dim=1))
    assert isinstance(m, VCNODET) and isinstance(m.cell, torch.nn.GRUCell)
    assert [l.out_features for l in m.encoder if isinstance(l, torch.nn.Linear)] == [128, 128, 128, 128, 16]
    assert m.cell.input_size == 16 + 1 + 16 and m.posterior_net[0].in_features == 64 + 16


def test_gaussian_kl_matches_torch_distributions_and_is_zero_for_equal_gaussians():
    g = torch.Generator().manual_seed(0)
    qm, qlv, pm, plv = (torch.randn(5, 4, generator=g) for _ in range(4))
    ref = torch.distributions.kl_divergence(
        torch.distributions.Normal(qm, torch.exp(0.5 * qlv)), torch.distributions.Normal(pm, torch.exp(0.5 * plv))
    ).sum(-1)
    assert torch.allclose(gaussian_kl(qm, qlv, pm, plv), ref, atol=1e-5)
    assert torch.allclose(gaussian_kl(qm, qlv, qm, qlv), torch.zeros(5), atol=1e-6)


def test_kl_is_per_step_non_negative_and_sums_to_the_reported_kl():
    x, u, _ = pendulum_windows()
    m = make_model()
    terms = m.window_terms(x, u, generator=torch.Generator().manual_seed(1))
    kl = terms["kl_steps"]
    assert kl.shape == (8, 60)  # one KL(q_t || p_t) per transition of the 61-step window
    assert (kl >= -1e-6).all() and (kl > 0).any()
    out = m.training_loss(x, u, generator=torch.Generator().manual_seed(1))
    assert torch.allclose(out["kl"], kl.sum(-1).mean())
    c = m.config
    expected = out["recon"] + c.beta * out["kl"] + c.autoencoder_weight * out["autoencoder"]
    assert torch.allclose(out["loss"], expected) and out["generation"] == 0


def test_gradients_reach_every_part():
    x, u, _ = pendulum_windows()
    m = make_model(generation_weight=1.0)
    out = m.training_loss(x, u, teacher_forcing=0.5, generator=torch.Generator().manual_seed(0), noise_std=0.01)
    assert all(v.ndim == 0 for v in out.values()) and out["generation"] > 0
    out["loss"].backward()
    for name, p in m.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, f"no gradient reaches {name}"


def test_teacher_forcing_only_acts_after_the_current_state():
    """Steps up to x_N always start from the observed state; later ones follow the option."""
    x, u, _ = pendulum_windows()
    m = make_model(delta_init_scale=0.3)
    a = m.window_terms(x, u, teacher_forcing=0.0, generator=torch.Generator().manual_seed(4))["kl_steps"]
    b = m.window_terms(x, u, teacher_forcing=1.0, generator=torch.Generator().manual_seed(4))["kl_steps"]
    n = m.config.context_len
    assert torch.equal(a[:, : n + 1], b[:, : n + 1])  # KL of steps 1..N+1 only sees h_0..h_N
    assert not torch.allclose(a[:, n + 1 :], b[:, n + 1 :])


def test_identify_returns_the_last_steps_system():
    x, u, _ = pendulum_windows()
    m = make_model()
    ident = m.identify(x[:, :30], u[:, :30])
    assert isinstance(ident, Identification)
    assert ident.d_mean.shape == ident.d_logvar.shape == (8, 4)
    assert ident.A_d.shape == (8, 6, 6) and ident.B_d.shape == (8, 6, 1) and ident.o_d.shape == (8, 6)
    assert ident.eigenvalues.shape == (8, 6) and ident.eigenvalues.is_complex()
    res = m.filter(m.encode(x[:, :30]), u[:, :30])
    assert res.post_mean.shape == (8, 29, 4)
    assert torch.allclose(ident.d_mean, res.post_mean[:, -1])
    ref = zoh_discretise(m.system(res.post_mean[:, -1]))
    assert torch.allclose(ident.A_d, ref.A_d) and torch.allclose(ident.B_d, ref.B_d)
    # re-identified every step: the embedding moves along the context
    assert not torch.allclose(res.post_mean[:, 0], res.post_mean[:, -1])
    # and the last step's system depends on the newest observation
    x2 = x[:, :30].clone()
    x2[:, -1] += 0.1
    assert not torch.allclose(m.identify(x2, u[:, :30]).A_d, ident.A_d)
    with pytest.raises(ValueError, match="at least 2 context steps"):
        m.identify(x[:, :1], u[:, :1])


def test_predict_is_causal_seeded_and_generates_from_the_prior():
    x, u, _ = pendulum_windows()
    m = make_model(delta_init_scale=0.3)
    args = (x[:, :30], u[:, :30], x[:, 30], u[:, 30:60])
    with torch.no_grad():
        mean = m.predict(*args)
        assert mean.shape == (1, 8, 30, 3) and torch.equal(mean, m.predict(*args))
        s1 = m.predict(*args, samples=3, generator=torch.Generator().manual_seed(7))
        s2 = m.predict(*args, samples=3, generator=torch.Generator().manual_seed(7))
        s3 = m.predict(*args, samples=3, generator=torch.Generator().manual_seed(8))
        assert s1.shape == (3, 8, 30, 3) and torch.equal(s1, s2) and not torch.equal(s1, s3)
        assert not torch.allclose(s1[0], s1[1])
        # a control change at step k leaves the states before it untouched
        u2 = u[:, 30:60].clone()
        u2[:, 10] += 0.5
        changed = m.predict(x[:, :30], u[:, :30], x[:, 30], u2)
        assert torch.allclose(changed[:, :, :10], mean[:, :, :10]) and not torch.allclose(changed[:, :, 10:], mean[:, :, 10:])
        # the mean prediction is the filter (context + x0) followed by the prior-mean rollout
        z_obs = m.encode(torch.cat([x[:, :30], x[:, 30:31]], 1))
        res = m.filter(z_obs, torch.cat([u[:, :30], u[:, 30:31]], 1))
        z = m.generate(res.h[:, -1], z_obs[:, -1], u[:, 30:60])
        assert torch.allclose(mean[0], m.decode(z), atol=1e-6)
        # per-step systems are linear: ZOH (exact) and rk4 agree
        assert torch.allclose(m.predict(*args, solver="rk4"), mean, atol=1e-4)


def test_a_few_optimisation_steps_lower_the_loss():
    x, u, _ = pendulum_windows(16)
    m = make_model()
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)

    def loss(seed: int) -> torch.Tensor:
        return m.training_loss(x, u, generator=torch.Generator().manual_seed(seed))["loss"]

    with torch.no_grad():
        before = loss(123).item()
    for step in range(20):
        opt.zero_grad()
        loss(step).backward()
        opt.step()
    with torch.no_grad():
        after = loss(123).item()
    assert after < 0.8 * before, (before, after)


def test_checkpoint_round_trip_predicts_identically(tmp_path):
    x, u, norms = pendulum_windows()
    m = make_model(seed=2, generation_weight=0.5)
    save_checkpoint(tmp_path / "t", m, norms, {"note": "test"}, system="pendulum")
    loaded = load_checkpoint(tmp_path / "t")
    assert loaded.kind == "vcnodet" and loaded.model.config == m.config
    args = (x[:, :30], u[:, :30], x[:, 30], u[:, 30:60])
    with torch.no_grad():
        for samples in (0, 2):
            a = m.predict(*args, samples=samples, generator=torch.Generator().manual_seed(3))
            b = loaded.model.predict(*args, samples=samples, generator=torch.Generator().manual_seed(3))
            assert torch.equal(a, b)
        assert torch.equal(m.identify(*args[:2]).A_d, loaded.model.identify(*args[:2]).A_d)
        mean = m.predict(*args)
    # and through the raw-units front end
    pred = Predictor(loaded)
    x_raw, u_raw = norms["x"].inverse(x.numpy()), norms["u"].inverse(u.numpy())
    ident = pred.identify(x_raw[:, :30], u_raw[:, :30])
    assert ident.A_d.shape == (8, 6, 6) and ident.d_std.shape == (8, 4) and (ident.d_std > 0).all()
    raw = pred.predict(x_raw[:, :30], u_raw[:, :30], x_raw[:, 30], u_raw[:, 30:60])
    assert np.allclose(norms["x"].transform(raw), mean.numpy(), atol=1e-5)


def test_bad_inputs_raise_one_clear_error():
    x, u, _ = pendulum_windows()
    m = make_model()
    with pytest.raises(ValueError, match="x_ctx must be"):
        m.identify(x[:, :30, :2], u[:, :30])
    with pytest.raises(ValueError, match="x0 must be"):
        m.predict(x[:, :30], u[:, :30], x[:, 30, :2], u[:, 30:60])
    with pytest.raises(ValueError, match="unknown solver"):
        m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60], solver="rk45")
    with pytest.raises(ValueError, match="x must be"):
        m.training_loss(x[:, :60], u[:, :60])
    with pytest.raises(ValueError, match="teacher_forcing"):
        m.training_loss(x, u, teacher_forcing=1.5)


def test_euler_training_steps_match_the_solver_module_and_train():
    """``train_solver="euler"`` computes (I + Δ) z + B u + o directly: the same as the solver module."""
    from vcnode.models.solvers import rollout

    x, u, _ = pendulum_windows()
    m = make_model(train_solver="euler", delta_init_scale=0.3)
    z, d = m.encode(x[:, 0]), torch.randn(8, 4, generator=torch.Generator().manual_seed(0))
    ref = rollout(m.system(d), z, u[:, :1], "euler")[:, 0]
    assert torch.allclose(m._step(z, u[:, 0], d, "euler"), ref, atol=1e-6)
    exact = m._step(z, u[:, 0], d, "exact")
    assert not torch.allclose(exact, ref, atol=1e-6) and torch.allclose(exact, ref, atol=0.05)
    out = m.training_loss(x, u, teacher_forcing=0.5, generator=torch.Generator().manual_seed(0))
    out["loss"].backward()
    assert torch.isfinite(out["loss"]) and m.heads.delta.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="unknown train_solver"):
        make_model(train_solver="midpoint")
