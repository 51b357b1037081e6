"""The state-inclusive latent z = [x, ψ(x)]: an exact round trip, a frozen linear decoder, a
true encoder Jacobian, training that moves only what it should, and the option's errors."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from vcnode.models.config import VCNODETIConfig
from vcnode.models.layers import StateInclusiveEncoder
from vcnode.models.vcnodeti import VCNODETI

REPO = Path(__file__).resolve().parents[1]


def model(**kw) -> VCNODETI:
    torch.manual_seed(0)
    return VCNODETI(VCNODETIConfig(obs_dim=5, action_dim=1, dt=0.02, latent_dim=12, embed_dim=8, hidden=32,
                                   hidden_layers=2, state_inclusive=True, **kw))


def test_round_trip_is_exact_and_the_first_coordinates_are_the_observation():
    m = model()
    x = torch.randn(50, 5) * 3
    z = m.encode(x)
    assert z.shape == (50, 12)
    torch.testing.assert_close(z[:, :5], x, rtol=0, atol=0)
    torch.testing.assert_close(m.decode(z), x, rtol=0, atol=0)
    # the paper's MLP decoder is not exact: the option is what removes the floor
    plain = VCNODETI(VCNODETIConfig(obs_dim=5, action_dim=1, dt=0.02, latent_dim=12, embed_dim=8, hidden=32,
                                    hidden_layers=2))
    assert (plain.decode(plain.encode(x)) - x).abs().max() > 0.1


def test_encoder_jacobian_is_autograds():
    m = model()
    x = torch.randn(4, 5)
    y, jac = m.encoder.value_and_jacobian(x)
    torch.testing.assert_close(y, m.encode(x))
    for i in range(4):
        auto = torch.autograd.functional.jacobian(lambda v: m.encoder(v[None])[0], x[i])
        torch.testing.assert_close(jac[i], auto, rtol=1e-5, atol=1e-6)


def test_training_moves_the_features_and_the_dynamics_but_never_the_decoder():
    m = model(context_lsq=True)
    before = {k: v.clone() for k, v in m.state_dict().items()}
    opt = torch.optim.Adam([p for p in m.parameters() if p.requires_grad], lr=1e-3)
    g = torch.Generator().manual_seed(0)
    x, u = torch.randn(16, 61, 5, generator=g), torch.randn(16, 61, 1, generator=g)
    for _ in range(3):
        out = m.training_loss(x, u, teacher_forcing=0.0, generator=torch.Generator().manual_seed(1))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    after = m.state_dict()
    assert torch.equal(after["decoder.0.weight"], before["decoder.0.weight"])
    assert not torch.equal(after["encoder.0.weight"], before["encoder.0.weight"])
    assert float(out["autoencoder"].detach()) == 0.0 and torch.isfinite(out["loss"].detach())


def test_a_latent_no_larger_than_the_observation_is_refused():
    with pytest.raises(ValueError, match="more dimensions"):
        StateInclusiveEncoder(5, 5)


def test_the_option_is_refused_for_a_model_without_it(tmp_path):
    r = subprocess.run([sys.executable, "-m", "app.cli", "train", "--system", "cartpole", "--model", "cnode",
                        "--state-inclusive", "--data", str(tmp_path / "none.npz"), "--out", str(tmp_path / "run")],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "state-inclusive" in lines[0], r.stderr
    assert not (tmp_path / "run").exists()


def test_the_predictor_uses_exact_numpy_copies_of_a_state_inclusive_model(tmp_path):
    from vcnode.data.normalize import MinMaxNormalizer
    from vcnode.models.checkpoint import save_checkpoint
    from vcnode.models.predictor import Predictor

    m = model(context_lsq=True)
    norm = {"x": MinMaxNormalizer([-2.4, -5, -1, -1, -10], [2.4, 5, 1, 1, 10]), "u": MinMaxNormalizer([-10], [10])}
    path = save_checkpoint(tmp_path / "ckpt", m, norm, {"system": "cartpole"}, system="cartpole")
    fast, slow = Predictor.load(path), Predictor.load(path, numpy_identify=False)
    assert fast._encoder_np is not None and fast._identify_np is not None  # numpy copies, checked when loaded
    rng = np.random.default_rng(0)
    x = rng.uniform(-2, 2, (6, 5))
    np.testing.assert_allclose(fast.decode(fast.encode(x)), x, atol=1e-5)  # exact but for float32
    xh, uh = rng.uniform(-1, 1, (2, 30, 5)), rng.uniform(-10, 10, (2, 30, 1))
    a, b = fast.identify(xh, uh), slow.identify(xh, uh)
    np.testing.assert_allclose(a.A_d, b.A_d, atol=1e-5)
    _, jac = fast.decode_with_jacobian(fast.encode(x))
    np.testing.assert_allclose(jac, np.broadcast_to(jac[0], jac.shape), atol=1e-6)  # a linear decoder
