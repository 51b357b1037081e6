"""The faster training step computes the same loss and gradients as the plain-autograd one.

The reference below is VCNODETI's training loss as it was before the speed-up (commit 3fcc567):
the encoder over every state, ``sample_embedding``, ``torch.linalg.matrix_exp``, the step-by-step
autograd recurrence and the decoder called as a module. It runs on the shipped pendulum model
(the architecture the benchmark trains) and real windows of MuJoCo pendulum episodes: in float64
(the restructuring: the draws moved first, the encodings that no gradient reaches computed
without autograd, the Taylor exponential, the written-out backward of the recurrence) and in
float32 (with the oneDNN layers). ``benchmarks/bench_train.py`` measures the speed.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from vcnode.data.generate import GenerateConfig, generate_dataset
from vcnode.data.windows import WINDOW
from vcnode.models.base import add_input_noise, sample_embedding, standard_normal_kl
from vcnode.models.checkpoint import load_checkpoint, normalizers_from_dict
from vcnode.models.latent import LatentSystem, expm_taylor, zoh_discretise, zoh_discretise_taylor
from vcnode.models.layers import MLP, StateInclusiveEncoder, onednn_usable, train_forward
from vcnode.models.rollout_loss import forced_recurrence, forced_recurrence_fused, rollout_masks
from vcnode.models.vcnodeti import VCNODETI
from vcnode.train.allocator import keep_freed_memory
from vcnode.train.data import action_normalizer, gather

BATCH = 48


def reference_loss(model: VCNODETI, x, u, *, teacher_forcing, generator, noise_std, params):
    """VCNODETI.training_loss at 3fcc567 (latent_rollout_loss inlined)."""
    c = model.config
    n, total = c.context_len, c.context_len + c.horizon + 1
    z_true = model.encoder(add_input_noise(x, noise_std, generator))
    mean, logvar = model._posterior_from_latents(z_true[:, :n], u[:, :n], x[:, :n])
    d = sample_embedding(mean, logvar, 1, generator)[0]
    disc = zoh_discretise(model.system(d))
    batch, _, obs_dim = x.shape
    predicted, use_true = rollout_masks(batch, n, total, teacher_forcing, generator, x.device)
    z_pred = forced_recurrence(disc, z_true, u[:, : total - 1], use_true)
    mask = predicted.unsqueeze(-1)
    z_dec = torch.cat([z_true[:, :1], torch.where(mask, z_pred, z_true[:, 1:])], dim=1)
    sq_err = (model.decoder(z_dec) - x) ** 2
    w_pred = torch.cat([predicted.new_zeros(batch, 1), predicted], dim=1).to(x.dtype).unsqueeze(-1)
    recon = (sq_err * w_pred).sum() / (w_pred.sum() * obs_dim)
    autoencoder = (sq_err * (1.0 - w_pred)).sum() / ((1.0 - w_pred).sum() * obs_dim)
    weight = predicted.to(x.dtype).unsqueeze(-1)
    latent = ((z_pred - z_true[:, 1:].detach()) ** 2 * weight).sum() / (weight.sum() * z_true.shape[-1])
    kl = standard_normal_kl(mean, logvar)
    loss = recon + c.beta * kl + c.autoencoder_weight * autoencoder + c.latent_weight * latent
    out = dict(loss=loss, recon=recon, kl=kl, autoencoder=autoencoder, latent=latent)
    out["param"] = model.param_error(d, params)
    out["loss"] = loss + c.param_weight * out["param"]
    return out


@pytest.fixture(scope="module")
def real_batch(shipped_model_dir):
    """The shipped model and ``BATCH`` windows (normalised with its statistics) of 6 MuJoCo
    pendulum episodes (Gymnasium's starts, mixed excitation), with their true parameters."""
    loaded = load_checkpoint(shipped_model_dir)
    ds = generate_dataset(GenerateConfig("mujoco-pendulum", episodes=6, steps=120, seed=5, actions="mixed",
                                         start="gym"))
    x_norm, _ = normalizers_from_dict(loaded.normalizer, 3, 1)
    u_norm = action_normalizer("mujoco-pendulum", 1)
    x = torch.from_numpy(x_norm.transform(ds.x).astype(np.float32))
    u = torch.from_numpy(u_norm.transform(ds.u).astype(np.float32))
    gen = torch.Generator().manual_seed(3)
    instance = torch.randint(0, ds.x.shape[0], (BATCH,), generator=gen)
    start = torch.randint(0, ds.x.shape[1] - WINDOW + 1, (BATCH,), generator=gen)
    xw, uw = gather(x, u, instance, start)
    return loaded.model, xw, uw, torch.from_numpy(ds.params[instance.numpy()]).float()


def _loss_and_grads(fn, model, x, u, params, tf, seed):
    model.zero_grad(set_to_none=True)
    out = fn(model, x, u, teacher_forcing=tf, generator=torch.Generator().manual_seed(seed), noise_std=0.01,
             params=params)
    out["loss"].backward()
    grads = {name: p.grad.clone() for name, p in model.named_parameters() if p.grad is not None}
    return {k: v.detach() for k, v in out.items()}, grads


def _compare(model, x, u, params, tf, seed):
    new = _loss_and_grads(lambda m, *a, **k: m.training_loss(*a, **k), model, x, u, params, tf, seed)
    ref = _loss_and_grads(reference_loss, model, x, u, params, tf, seed)
    return new, ref


#: a few parameters from every part the loss trains: encoder, LSTM, window fit, heads, decoder
CHECKED = ("encoder.0.weight", "encoder.8.bias", "dynamics_encoder.lstm.weight_hh_l0", "fit_net.0.weight",
           "phi_dynamics.0.weight", "heads.delta.weight", "heads.b.bias", "decoder.0.weight", "decoder.8.weight",
           "param_head.weight")


@pytest.mark.parametrize("tf", [0.0, 0.5])
def test_float64_loss_and_gradients_equal_the_reference(real_batch, tf):
    model, x, u, params = real_batch
    model = copy.deepcopy(model).double().train()
    (new_out, new_g), (ref_out, ref_g) = _compare(model, x.double(), u.double(), params.double(), tf, seed=7)
    assert set(new_out) == set(ref_out)
    for key in ref_out:
        torch.testing.assert_close(new_out[key], ref_out[key], rtol=1e-10, atol=0)
    assert set(new_g) == set(ref_g)  # the same parameters receive gradients
    for name in ref_g:
        torch.testing.assert_close(new_g[name], ref_g[name], rtol=1e-8, atol=1e-12 * ref_g[name].abs().max().item())
    assert ref_out["recon"] > 1e-5 and ref_g["encoder.0.weight"].abs().max() > 0  # a real loss, real gradients


@pytest.fixture
def float32_draws(monkeypatch):
    """``torch.randn`` draws float32 numbers whatever dtype it is asked for (then casts), so a
    float64 run sees the float32 run's noise and embedding sample: the float64 loss is then the
    exact value the float32 ones approximate."""
    randn = torch.randn

    def draw(*shape, generator=None, dtype=None, device=None):
        return randn(*shape, generator=generator, dtype=torch.float32, device=device).to(dtype or torch.float32)

    monkeypatch.setattr(torch, "randn", draw)


@pytest.mark.parametrize("tf", [0.0, 0.5])
def test_float32_is_as_close_to_float64_as_the_reference(real_batch, tf, float32_draws):
    """With the oneDNN layers, against the float64 loss of the same draws: loss terms within 2e-5
    relative and every gradient within 2e-4 of its largest entry, as the reference (measured, new
    and reference: loss 4e-7 and 8e-6, worst gradient 6e-5 and 8e-5); new and reference within
    3e-5 and 2e-4 of each other."""
    model, x, u, params = real_batch
    exact, exact_g = _loss_and_grads(reference_loss, copy.deepcopy(model).double().train(), x.double(), u.double(),
                                     params.double(), tf, 8)
    (new_out, new_g), (ref_out, ref_g) = _compare(copy.deepcopy(model).float().train(), x, u, params, tf, 8)
    for key in exact:
        for out in (new_out, ref_out):
            torch.testing.assert_close(out[key].double(), exact[key], rtol=2e-5, atol=1e-9)
        torch.testing.assert_close(new_out[key], ref_out[key], rtol=3e-5, atol=1e-9)
    for name in exact_g:
        scale = exact_g[name].abs().max().item()
        for grads in (new_g, ref_g):
            torch.testing.assert_close(grads[name].double(), exact_g[name], rtol=0, atol=2e-4 * scale)
        torch.testing.assert_close(new_g[name], ref_g[name], rtol=0, atol=2e-4 * scale)
    assert set(CHECKED) <= set(new_g)


def test_another_seed_gives_another_loss(real_batch):
    """Negative control: the comparisons above could fail (the draws matter at this tolerance)."""
    model, x, u, params = real_batch
    model = copy.deepcopy(model).double().train()
    a = _loss_and_grads(lambda m, *a, **k: m.training_loss(*a, **k), model, x.double(), u.double(), params.double(),
                        0.5, 7)[0]
    b = _loss_and_grads(reference_loss, model, x.double(), u.double(), params.double(), 0.5, 8)[0]
    assert abs(float(a["loss"] - b["loss"])) > 1e-6 * abs(float(b["loss"]))


def test_taylor_exponential_equals_matrix_exp_on_the_models_blocks(real_batch):
    model, x, u, _ = real_batch
    with torch.no_grad():
        mean, _ = model.posterior(x[:, :30], u[:, :30])
        system = model.system(mean + 0.5 * torch.randn(mean.shape, generator=torch.Generator().manual_seed(1)))
    for dtype, rtol in ((torch.float64, 1e-13), (torch.float32, 2e-6)):
        s = LatentSystem(system.delta.to(dtype), system.b.to(dtype), system.o.to(dtype), system.dt)
        truth = zoh_discretise(LatentSystem(*(t.double() for t in (s.delta, s.b, s.o)), s.dt))
        fast = zoh_discretise_taylor(s)
        for name in ("A_d", "B_d", "o_d"):
            exact = getattr(truth, name)
            err = (getattr(fast, name).double() - exact).abs().max() / exact.abs().max()
            assert err < rtol, (dtype, name, float(err))
    X = (torch.randn(5, 6, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(2)) * 3).requires_grad_()
    G = torch.randn(5, 6, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    (g_ref,) = torch.autograd.grad((torch.linalg.matrix_exp(X) * G).sum(), X)
    (g_new,) = torch.autograd.grad((expm_taylor(X) * G).sum(), X)  # a norm > θ: with squarings
    torch.testing.assert_close(g_new, g_ref, rtol=1e-10, atol=1e-12)
    assert torch.isnan(expm_taylor(torch.full((1, 2, 2), float("nan")))).all()


def test_fused_recurrence_has_autograds_gradients():
    gen = torch.Generator().manual_seed(4)
    B, T, nz = 7, 12, 5
    A = (torch.eye(nz) + 0.1 * torch.randn(B, nz, nz, generator=gen)).double().requires_grad_()
    Bd = torch.randn(B, nz, 2, generator=gen).double().requires_grad_()
    od = torch.randn(B, nz, generator=gen).double().requires_grad_()
    z_true = torch.randn(B, T, nz, generator=gen).double().requires_grad_()
    u = torch.randn(B, T - 1, 2, generator=gen).double()
    _, use_true = rollout_masks(B, 4, T, 0.4, gen, torch.device("cpu"))
    weight = torch.randn(B, T - 1, nz, generator=gen).double()
    from vcnode.models.latent import DiscreteSystem

    results = []
    for fn in (forced_recurrence, forced_recurrence_fused):
        out = fn(DiscreteSystem(A, Bd, od), z_true, u, use_true)
        results.append((out, torch.autograd.grad((out * weight).sum(), (A, Bd, od, z_true))))
    torch.testing.assert_close(results[1][0], results[0][0], rtol=1e-14, atol=0)
    for new, ref in zip(results[1][1], results[0][1]):
        torch.testing.assert_close(new, ref, rtol=1e-12, atol=1e-14)
    assert use_true.any() and (~use_true).any()


@pytest.mark.parametrize("module", [MLP(3, 16), StateInclusiveEncoder(3, 16)])
def test_train_forward_matches_the_module(module):
    x = torch.rand(40, 61, 3, generator=torch.Generator().manual_seed(5))
    assert onednn_usable(x) == torch.backends.mkldnn.is_available()
    outs = []
    for fn in (module, lambda v: train_forward(module, v)):
        module.zero_grad(set_to_none=True)
        xi = x.clone().requires_grad_()
        y = fn(xi)
        (y ** 2).sum().backward()
        outs.append((y.detach(), xi.grad, [p.grad.clone() for p in module.parameters()]))
    (y0, gx0, gp0), (y1, gx1, gp1) = outs
    torch.testing.assert_close(y1, y0, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(gx1, gx0, rtol=1e-4, atol=1e-5 * gx0.abs().max().item())
    for a, b in zip(gp1, gp0):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-5 * b.abs().max().item())
    small = x[:2].double()
    assert torch.equal(train_forward(module.double(), small), module(small))  # elsewhere: the module itself


def test_keeping_freed_memory_is_allowed_twice():
    first = keep_freed_memory()
    assert keep_freed_memory() == first
