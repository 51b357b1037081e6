"""Baselines: CNODE-only (state-space neural ODE), CNODE-VAE (latent ODE) and the oracle.

Each: shapes, gradients through every part, what it does with the context, a few steps of
training on real pendulum windows lower its loss, and a checkpoint round-trip predicts the same.
"""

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
from vcnode.models.cnode import CNODE, CNODEConfig
from vcnode.models.cnode_vae import CNODEVAE, CNODEVAEConfig
from vcnode.models.latent import zoh_discretise
from vcnode.models.neural_field import linearise_field, ode_step
from vcnode.models.oracle import Oracle, OracleConfig
from vcnode.models.predictor import Predictor
from vcnode.models.registry import MODEL_KINDS, build_model
from vcnode.models.rollout_loss import rollout_masks
from vcnode.models.solvers import rollout

torch.set_num_threads(1)

NOMINAL = [10.0, 1.0, 1.0]
SCALE = [3.0, 0.3, 0.3]


@functools.lru_cache(maxsize=None)
def pendulum_windows(n_windows: int = 16, seed: int = 0):
    """Real normalised pendulum windows: ``x (W,61,3)``, ``u (W,61,1)``, raw ``params (W,3)``, norms.

    Cached: callers must not modify the returned tensors in place."""
    ds = generate_dataset(GenerateConfig("pendulum", episodes=8, steps=80, seed=seed))
    win = make_windows(ds.x, ds.u, stride=3)
    idx = np.random.default_rng(seed).choice(len(win), n_windows, replace=False)
    win = win.subset(idx)
    x_norm = MinMaxNormalizer.fit(ds.x)
    u_norm = MinMaxNormalizer.from_bounds([-2.0], [2.0])
    x = torch.tensor(x_norm.transform(win.x), dtype=torch.float32)
    u = torch.tensor(u_norm.transform(win.u), dtype=torch.float32)
    params = torch.tensor(ds.params[win.instance], dtype=torch.float32)
    return x, u, params, {"x": x_norm, "u": u_norm}


def make(kind: str, seed: int = 0, **kw):
    torch.manual_seed(seed)
    base = dict(obs_dim=3, action_dim=1, hidden=32, hidden_layers=2)
    if kind == "cnode":
        return CNODE(CNODEConfig(**{**base, **kw}))
    if kind == "cnode_vae":
        return CNODEVAE(CNODEVAEConfig(**{**base, "latent_dim": 6, "rnn_hidden": 8, **kw}))
    cfg = dict(latent_dim=6, embed_dim=4, param_center=NOMINAL, param_scale=SCALE)
    return Oracle(OracleConfig(**{**base, **cfg, **kw}))


def extra(kind: str, params: torch.Tensor) -> dict:
    """The keyword the oracle needs (see vcnode.models.oracle), nothing for the others."""
    return {"params": params} if kind == "oracle" else {}


KINDS = ["cnode", "cnode_vae", "oracle"]


def test_registered_and_default_sizes_are_the_papers():
    for kind, (cfg_cls, cls) in {"cnode": (CNODEConfig, CNODE), "cnode_vae": (CNODEVAEConfig, CNODEVAE),
                                 "oracle": (OracleConfig, Oracle)}.items():
        assert MODEL_KINDS[kind] == (cfg_cls, cls) and cls.kind == kind
        assert isinstance(build_model(kind, cfg_cls(obs_dim=3, action_dim=1)), cls)
    f = CNODE(CNODEConfig(3, 1)).field
    assert [l.out_features for l in f if isinstance(l, torch.nn.Linear)] == [128, 128, 128, 128, 3]
    assert f[0].in_features == 4  # (x, u)


@pytest.mark.parametrize("kind", KINDS)
def test_shapes_and_gradients_reach_every_part(kind):
    x, u, p, _ = pendulum_windows(6)
    m = make(kind)
    ident = m.identify(x[:, :30], u[:, :30], **extra(kind, p))
    assert isinstance(ident, Identification)
    nz = 3 if kind == "cnode" else 6
    assert ident.A_d.shape == (6, nz, nz) and ident.B_d.shape == (6, nz, 1) and ident.o_d.shape == (6, nz)
    assert ident.eigenvalues.shape == (6, nz) and ident.eigenvalues.is_complex()
    assert torch.allclose(ident.A_d, torch.linalg.matrix_exp(ident.delta), atol=1e-5)
    pred = m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60], samples=2,
                     generator=torch.Generator().manual_seed(0), **extra(kind, p))
    assert pred.shape == (2, 6, 30, 3) and torch.isfinite(pred).all()
    out = m.training_loss(x, u, teacher_forcing=0.3, generator=torch.Generator().manual_seed(0),
                          noise_std=0.01, **extra(kind, p))
    assert {"loss", "recon", "kl"} <= set(out) and all(v.ndim == 0 for v in out.values())
    assert out["kl"] >= 0
    out["loss"].backward()
    for name, param in m.named_parameters():
        assert param.grad is not None and torch.isfinite(param.grad).all(), name
        assert param.grad.abs().sum() > 0, f"no gradient reaches {name}"


@pytest.mark.parametrize("kind", KINDS)
def test_a_few_optimisation_steps_lower_the_loss(kind):
    x, u, p, _ = pendulum_windows(16)
    m = make(kind)
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)

    def loss(seed: int) -> torch.Tensor:
        g = torch.Generator().manual_seed(seed)
        return m.training_loss(x, u, generator=g, **extra(kind, p))["loss"]

    with torch.no_grad():
        before = loss(123).item()
    for step in range(20):
        opt.zero_grad()
        loss(step).backward()
        opt.step()
    with torch.no_grad():
        after = loss(123).item()  # same seed: same rollout starts and draws as before
    assert after < 0.8 * before, (before, after)


@pytest.mark.parametrize("kind", KINDS)
def test_checkpoint_round_trip_predicts_identically(kind, tmp_path):
    x, u, p, norms = pendulum_windows(4)
    m = make(kind, seed=3)
    save_checkpoint(tmp_path / kind, m, norms, {"note": "test"}, system="pendulum")
    loaded = load_checkpoint(tmp_path / kind)
    assert loaded.kind == kind and type(loaded.model) is type(m)
    assert loaded.model.config == m.config
    args = (x[:, :30], u[:, :30], x[:, 30], u[:, 30:60])
    with torch.no_grad():
        for samples in (0, 3):
            a = m.predict(*args, samples=samples, generator=torch.Generator().manual_seed(5), **extra(kind, p))
            b = loaded.model.predict(*args, samples=samples, generator=torch.Generator().manual_seed(5), **extra(kind, p))
            assert torch.equal(a, b)
        ia = m.identify(x[:, :30], u[:, :30], **extra(kind, p))
        ib = loaded.model.identify(x[:, :30], u[:, :30], **extra(kind, p))
    assert torch.equal(ia.A_d, ib.A_d) and torch.equal(ia.B_d, ib.B_d)
    # the raw-units front end works on the loaded model (the oracle needs params it cannot pass)
    pred = Predictor(loaded)
    x_raw, u_raw = norms["x"].inverse(x.numpy()), norms["u"].inverse(u.numpy())
    if kind == "oracle":
        with pytest.raises(ValueError, match="needs params"):
            pred.identify(x_raw[:, :30], u_raw[:, :30])
        return
    ident = pred.identify(x_raw[:, :30], u_raw[:, :30])
    nz = 3 if kind == "cnode" else 6
    assert ident.A_d.shape == (4, nz, nz) and ident.eigenvalues.shape == (4, nz)
    raw = pred.predict(x_raw[:, :30], u_raw[:, :30], x_raw[:, 30], u_raw[:, 30:60])
    assert raw.shape == (1, 4, 30, 3)
    assert np.allclose(norms["x"].transform(raw), m.predict(*args)[0:1].detach().numpy(), atol=1e-5)


# --- CNODE-only ------------------------------------------------------------------------------
def test_cnode_euler_step_is_forward_euler_and_solvers_agree():
    x, u, _, _ = pendulum_windows(4)
    m = make("cnode", field_init_scale=3.0)
    f = m.vector_field
    with torch.no_grad():
        assert torch.allclose(ode_step(f, x[:, 30], u[:, 30], 0.05, "euler"), x[:, 30] + 0.05 * f(x[:, 30], u[:, 30]))
        args = (x[:, :30], u[:, :30], x[:, 30], u[:, 30:50])
        ref = m.predict(*args, solver="dopri5")
        assert torch.allclose(m.predict(*args, solver="rk4"), ref, atol=1e-4)
        assert torch.equal(m.predict(*args, solver="exact"), m.predict(*args, solver="rk4"))  # config default
        euler_err = (m.predict(*args, solver="euler") - ref).abs().max()
        assert 0 < euler_err < 0.1
    with pytest.raises(ValueError, match="unknown solver"):
        m.predict(*args, solver="rk45")


def test_cnode_ignores_the_context():
    x, u, _, _ = pendulum_windows(4)
    m = make("cnode")
    with torch.no_grad():
        a = m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60])
        b = m.predict(torch.rand_like(x[:, :30]), torch.rand_like(u[:, :30]), x[:, 30], u[:, 30:60])
        c = m.predict(x[:, :30], u[:, :30], x[:, 31], u[:, 30:60])
    assert torch.equal(a, b) and not torch.allclose(a, c)


def test_cnode_identify_is_the_jacobian_linearisation_at_the_last_context_pair():
    x, u, _, _ = pendulum_windows(3)
    m = make("cnode", field_init_scale=3.0)
    with torch.no_grad():
        ident = m.identify(x[:, :30], u[:, :30])
    xs, us = x[:, 29].double(), u[:, 29].double()
    m = m.double()
    eps = 1e-6
    for j in range(3):  # central finite differences of f against F = Δ/dt
        e = torch.zeros(3, dtype=torch.float64)
        e[j] = eps
        fd = (m.vector_field(xs + e, us) - m.vector_field(xs - e, us)) / (2 * eps)
        assert torch.allclose(ident.delta[:, :, j].double() / 0.05, fd, atol=1e-4)
    fd_u = (m.vector_field(xs, us + eps) - m.vector_field(xs, us - eps)) / (2 * eps)
    assert torch.allclose(ident.b[:, :, 0].double() / 0.05, fd_u, atol=1e-4)
    # affine model reproduces f at the linearisation point
    lin = (ident.delta.double() @ xs.unsqueeze(-1)).squeeze(-1) + ident.b[:, :, 0].double() * us + ident.o.double()
    assert torch.allclose(lin / 0.05, m.vector_field(xs, us), atol=1e-5)
    # and its ZOH step from there is the nonlinear step to first order
    z1 = (ident.A_d.double() @ xs.unsqueeze(-1)).squeeze(-1) + ident.B_d[:, :, 0].double() * us + ident.o_d.double()
    assert torch.allclose(z1, ode_step(m.vector_field, xs, us, 0.05, "dopri5"), atol=2e-3)
    assert torch.equal(m.encode(xs), xs) and m.config.latent_dim == 3


def test_cnode_full_teacher_forcing_scores_one_step_predictions():
    x, u, _, _ = pendulum_windows(5)
    m = make("cnode")
    out = m.training_loss(x, u, teacher_forcing=1.0, generator=torch.Generator().manual_seed(9))
    predicted, _ = rollout_masks(5, 30, 61, 1.0, torch.Generator().manual_seed(9), x.device)
    one_step = torch.stack([ode_step(m.vector_field, x[:, t], u[:, t], 0.05, "rk4") for t in range(60)], 1)
    err = ((one_step - x[:, 1:]) ** 2).mean(-1)
    assert torch.allclose(out["recon"], (err * predicted).sum() / predicted.sum(), rtol=1e-5)
    assert out["kl"] == 0


# --- CNODE-VAE -------------------------------------------------------------------------------
def test_cnode_vae_prediction_continues_the_latent_trajectory_of_the_context():
    x, u, _, _ = pendulum_windows(4)
    m = make("cnode_vae", field_init_scale=3.0)
    with torch.no_grad():
        mean, _ = m.posterior(x[:, :30], u[:, :30])
        from vcnode.models.neural_field import rollout_field

        z = rollout_field(m.vector_field, mean, torch.cat([u[:, :30], u[:, 30:40]], 1), 0.05, "rk4")
        pred = m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:40])
        assert torch.allclose(pred[0], m.decode(z[:, 30:]), atol=1e-6)
        # x0 is checked, not used (a latent ODE has no state encoder)
        assert torch.equal(pred, m.predict(x[:, :30], u[:, :30], x[:, 35], u[:, 30:40]))
        # the encoder does read the context
        assert not torch.allclose(pred, m.predict(x[:, 1:31], u[:, 1:31], x[:, 30], u[:, 30:40]))
        s1 = m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:40], samples=3, generator=torch.Generator().manual_seed(1))
        s2 = m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:40], samples=3, generator=torch.Generator().manual_seed(1))
    assert torch.equal(s1, s2) and not torch.allclose(s1[0], s1[1])
    with pytest.raises(NotImplementedError):
        m.encode(x[:, 0])


def test_cnode_vae_identify_linearises_at_the_current_latent():
    x, u, _, _ = pendulum_windows(3)
    m = make("cnode_vae", field_init_scale=3.0)
    with torch.no_grad():
        ident = m.identify(x[:, :30], u[:, :30])
        from vcnode.models.neural_field import rollout_field

        z_now = rollout_field(m.vector_field, ident.d_mean, u[:, :30], 0.05, "rk4")[:, -1]
        ref = zoh_discretise(linearise_field(m.vector_field, z_now, u[:, 29], 0.05))
    assert ident.d_mean.shape == ident.d_logvar.shape == (3, 6)
    assert torch.allclose(ident.A_d, ref.A_d) and torch.allclose(ident.o_d, ref.o_d)
    assert not torch.allclose(ident.A_d, torch.eye(6).expand(3, 6, 6), atol=1e-4)


def test_cnode_vae_kl_is_the_gaussian_kl_to_the_standard_normal():
    x, u, _, _ = pendulum_windows(4)
    m = make("cnode_vae")
    out = m.training_loss(x, u, generator=torch.Generator().manual_seed(0))
    mean, logvar = m.posterior(x[:, :30], u[:, :30])
    q = torch.distributions.Normal(mean, torch.exp(0.5 * logvar))
    ref = torch.distributions.kl_divergence(q, torch.distributions.Normal(0.0, 1.0)).sum(-1).mean()
    assert torch.allclose(out["kl"], ref, rtol=1e-5)
    assert torch.allclose(out["loss"], out["recon"] + m.config.beta * out["kl"])


# --- Oracle ----------------------------------------------------------------------------------
def test_oracle_needs_params_and_uses_only_them():
    x, u, p, _ = pendulum_windows(4)
    m = make("oracle")
    with pytest.raises(ValueError, match="needs params"):
        m.identify(x[:, :30], u[:, :30])
    with pytest.raises(ValueError, match="needs params"):
        m.training_loss(x, u)
    with pytest.raises(ValueError, match=r"params must be \(4, 3\)"):
        m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60], params=p[:, :2])
    with torch.no_grad():
        a = m.identify(x[:, :30], u[:, :30], params=p)
        b = m.identify(torch.rand_like(x[:, :30]), torch.rand_like(u[:, :30]), params=p)
        c = m.identify(x[:, :30], u[:, :30], params=p * 1.2)
    assert torch.equal(a.A_d, b.A_d) and not torch.allclose(a.A_d, c.A_d)
    assert torch.isinf(a.d_logvar).all() and torch.exp(0.5 * a.d_logvar).eq(0).all()


def test_oracle_normalises_params_and_predicts_with_the_identified_system():
    x, u, p, _ = pendulum_windows(4)
    m = make("oracle", delta_init_scale=0.3)
    raw = make("oracle", delta_init_scale=0.3, param_center=[], param_scale=[])  # same weights
    p_n = (p - torch.tensor(NOMINAL)) / torch.tensor(SCALE)
    with torch.no_grad():
        ident = m.identify(x[:, :30], u[:, :30], params=p)
        assert torch.allclose(ident.A_d, raw.identify(x[:, :30], u[:, :30], params=p_n).A_d)
        pred = m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:40], params=p)
        z = rollout(m.system(ident.d_mean), m.encode(x[:, 30]), u[:, 30:40], "exact")
        assert torch.allclose(pred[0], m.decode(z), atol=1e-6)
        rk4 = m.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:40], solver="rk4", params=p)
        assert torch.allclose(rk4, pred, atol=1e-4)
    with pytest.raises(ValueError, match="param_center has 2 entries"):
        Oracle(OracleConfig(3, 1, param_center=[1.0, 2.0], param_scale=[1.0, 1.0]))
