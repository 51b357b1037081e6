"""Checkpoints (safetensors + JSON, no pickle) and the raw-units Predictor."""

import copy
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from vcnode.data.normalize import MinMaxNormalizer
from vcnode.models.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from vcnode.models.config import VCNODETIConfig
from vcnode.models.predictor import Predictor
from vcnode.models.vcnodeti import VCNODETI

torch.set_num_threads(1)

NORM = {"x": MinMaxNormalizer([-1.0, -1.0, -8.0], [1.0, 1.0, 8.0]), "u": MinMaxNormalizer.from_bounds([-2.0], [2.0])}
CARD = {"command": "vcnode train --steps 1", "seed": 0, "metrics": {"rmse": 0.1}}


def make_model(seed: int = 0, **kw) -> VCNODETI:
    torch.manual_seed(seed)
    cfg = dict(obs_dim=3, action_dim=1, latent_dim=6, embed_dim=4, hidden=32, hidden_layers=2, lstm_hidden=8)
    return VCNODETI(VCNODETIConfig(**{**cfg, **kw}))


def raw_window(batch: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    th = rng.uniform(-np.pi, np.pi, (batch, 61))
    x = np.stack([np.cos(th), np.sin(th), rng.uniform(-8, 8, (batch, 61))], -1)
    u = rng.uniform(-2, 2, (batch, 61, 1))
    return x, u


@pytest.fixture
def saved(tmp_path):
    model = make_model(delta_init_scale=0.2)
    save_checkpoint(tmp_path / "ckpt", model, NORM, CARD, system="pendulum")
    return model, tmp_path / "ckpt"


def test_round_trip_gives_identical_outputs_without_pickle(saved, monkeypatch):
    model, path = saved
    assert sorted(p.name for p in path.iterdir()) == ["card.json", "config.json", "weights.safetensors"]
    monkeypatch.setattr(torch, "load", lambda *a, **k: pytest.fail("torch.load (pickle) was called"))
    loaded = load_checkpoint(path)
    assert loaded.kind == "vcnodeti" and loaded.system == "pendulum" and loaded.dt == 0.05
    assert loaded.card == CARD
    assert loaded.normalizer["x"] == NORM["x"].to_dict()
    assert loaded.model.config == model.config
    x, u = (torch.tensor(a, dtype=torch.float32) for a in raw_window())
    args = (x[:, :30], u[:, :30], x[:, 30], u[:, 30:60])
    with torch.no_grad():
        for solver in ("exact", "rk4"):
            assert torch.equal(model.predict(*args, solver=solver), loaded.model.predict(*args, solver=solver))
        g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
        assert torch.equal(model.predict(*args, samples=4, generator=g1), loaded.model.predict(*args, samples=4, generator=g2))


def test_config_json_holds_architecture_normalisation_and_system(saved):
    _, path = saved
    cfg = json.loads((path / "config.json").read_text())
    assert cfg["model_kind"] == "vcnodeti" and cfg["format_version"] == 1
    assert cfg["model_config"]["latent_dim"] == 6 and cfg["system"] == "pendulum" and cfg["dt"] == 0.05
    assert cfg["normalizer"]["u"]["max"] == [2.0]
    assert set(load_file(str(path / "weights.safetensors"))) == set(make_model().state_dict())


def _error(path) -> str:
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(path)
    return str(info.value)


def test_corrupt_weights_give_checkpoint_error(saved):
    _, path = saved
    raw = bytearray((path / "weights.safetensors").read_bytes())
    raw[-10:] = b"\xff" * 10
    (path / "weights.safetensors").write_bytes(bytes(raw))
    assert "corrupt" in _error(path)
    # without the recorded digest the safetensors parser still rejects a truncated file
    cfg = json.loads((path / "config.json").read_text())
    del cfg["weights_sha256"], cfg["config_sha256"]  # both digests: reach the check behind them
    (path / "config.json").write_text(json.dumps(cfg))
    (path / "weights.safetensors").write_bytes(bytes(raw[: len(raw) // 2]))
    msg = _error(path)
    assert "weights.safetensors" in msg and "corrupt or unreadable" in msg


def test_corrupt_json_and_missing_files_give_checkpoint_error(saved, tmp_path):
    _, path = saved
    (path / "card.json").write_text("{not json")
    assert "card.json: not valid JSON" in _error(path)
    (path / "card.json").unlink()
    assert "card.json: file missing" in _error(path)
    assert "not found" in _error(tmp_path / "nowhere")


def test_checkpoint_of_another_architecture_gives_checkpoint_error(saved, tmp_path):
    _, path = saved
    other = tmp_path / "other"
    save_checkpoint(other, make_model(latent_dim=8), NORM, CARD)
    (path / "weights.safetensors").write_bytes((other / "weights.safetensors").read_bytes())
    cfg = json.loads((path / "config.json").read_text())
    del cfg["weights_sha256"], cfg["config_sha256"]  # both digests: reach the check behind them
    (path / "config.json").write_text(json.dumps(cfg))
    msg = _error(path)
    assert "shape mismatch" in msg and "another model or config" in msg


def test_missing_keys_and_bad_config_give_checkpoint_error(saved):
    _, path = saved
    tensors = load_file(str(path / "weights.safetensors"))
    tensors.pop("decoder.0.weight")
    save_file(tensors, str(path / "weights.safetensors"))
    cfg = json.loads((path / "config.json").read_text())
    del cfg["weights_sha256"], cfg["config_sha256"]  # both digests: reach the check behind them
    (path / "config.json").write_text(json.dumps(cfg))
    assert "missing keys [decoder.0.weight]" in _error(path)
    cfg["model_config"]["wings"] = 2
    (path / "config.json").write_text(json.dumps(cfg))
    assert "unknown field(s) ['wings']" in _error(path)
    cfg["model_kind"] = "transformer"
    (path / "config.json").write_text(json.dumps(cfg))
    assert "unknown model kind 'transformer'" in _error(path)


def test_save_rejects_a_normalizer_that_does_not_fit(tmp_path):
    with pytest.raises(CheckpointError, match="1 action features"):
        save_checkpoint(tmp_path / "c", make_model(action_dim=2), NORM, CARD)
    assert not (tmp_path / "c").exists()


def test_predictor_works_in_raw_units(saved):
    model, path = saved
    pred = Predictor.load(path)
    x, u = raw_window()
    out = pred.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60])
    assert out.shape == (1, 3, 30, 3) and out.dtype == np.float32
    xn = lambda a: torch.tensor(NORM["x"].transform(a), dtype=torch.float32)
    un = lambda a: torch.tensor(NORM["u"].transform(a), dtype=torch.float32)
    with torch.no_grad():
        ref = model.predict(xn(x[:, :30]), un(u[:, :30]), xn(x[:, 30]), un(u[:, 30:60]))
    np.testing.assert_allclose(out, NORM["x"].inverse(ref.numpy()), atol=1e-5)
    assert pred.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60], samples=5, seed=1).shape == (5, 3, 30, 3)


def test_predictor_system_acts_on_raw_torque(saved):
    _, path = saved
    pred = Predictor(load_checkpoint(path))
    x, u = raw_window()
    ident = pred.identify(x[:, :30], u[:, :30])
    assert ident.A_d.shape == (3, 6, 6) and ident.B_d.shape == (3, 6, 1) and ident.o_d.shape == (3, 6)
    assert ident.eigenvalues.dtype == np.complex64 and ident.d_std.shape == (3, 4) and (ident.d_std > 0).all()
    z = pred.encode(x[:, 30])
    for k in range(30):
        z = np.einsum("bij,bj->bi", ident.A_d, z) + np.einsum("bij,bj->bi", ident.B_d, u[:, 30 + k]) + ident.o_d
    out = pred.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60])
    np.testing.assert_allclose(pred.decode(z), out[0, :, -1], atol=1e-4)
    np.testing.assert_allclose(pred.eigenvalues(x[:, :30], u[:, :30]), ident.eigenvalues)


def test_decoder_jacobian_matches_finite_differences(saved):
    _, path = saved
    loaded = load_checkpoint(path)
    pred = Predictor(loaded)
    z = pred.encode(raw_window()[0][:2, :2])  # (2, 2, nz)
    jac = pred.decoder_jacobian(z)
    assert jac.shape == (2, 2, 3, 6)
    decoder = copy.deepcopy(loaded.model.decoder).double()  # float64 central differences, raw units

    def decode_raw(zz):
        with torch.no_grad():
            return NORM["x"].inverse(decoder(torch.tensor(zz, dtype=torch.float64)).numpy())

    eps = 1e-6
    for i in range(6):
        dz = np.zeros(6)
        dz[i] = eps
        fd = (decode_raw(z + dz) - decode_raw(z - dz)) / (2 * eps)
        np.testing.assert_allclose(jac[..., i], fd, rtol=1e-3, atol=1e-4)
    x, jac2 = pred.decode_with_jacobian(z)  # one pass gives both, identical to the separate calls
    np.testing.assert_array_equal(jac2, jac)
    np.testing.assert_array_equal(x, pred.decode(z))


def test_mlp_jacobian_equals_autograd():
    """MLP.value_and_jacobian (masks and reverse products) against torch.func.jacrev."""
    from torch.func import jacrev, vmap

    from vcnode.models.layers import MLP

    torch.manual_seed(3)
    mlp = MLP(6, 3, hidden=32, hidden_layers=4).double()
    x = torch.randn(50, 6, dtype=torch.float64)
    with torch.no_grad():
        y, jac = mlp.value_and_jacobian(x)
        assert jac.shape == (50, 3, 6)
        torch.testing.assert_close(y, mlp(x), rtol=0, atol=1e-12)
        torch.testing.assert_close(jac, vmap(jacrev(mlp))(x), rtol=0, atol=1e-12)


def test_predictor_rejects_bad_shapes(saved):
    _, path = saved
    pred = Predictor(load_checkpoint(path))
    x, u = raw_window()
    with pytest.raises(ValueError, match="x_hist must have 3 axes"):
        pred.identify(x[0, :30], u[:, :30])
    with pytest.raises(ValueError, match=r"u_future must be \(3, T, 1\)"):
        pred.predict(x[:, :30], u[:, :30], x[:, 30], u[:2, 30:60])
    with pytest.raises(ValueError, match="z must end"):
        pred.decode(np.zeros((2, 5)))


def test_predictor_rejects_non_finite_input_with_a_clear_error(tmp_path) -> None:
    """NaN in the history must be a ValueError, not a LAPACK abort inside the eigenvalue call."""
    import numpy as np
    import pytest

    from vcnode.models.predictor import Predictor

    from pathlib import Path

    pred = Predictor.load(Path(__file__).resolve().parents[1] / "assets/models/mujoco-pendulum-vcnodeti")
    x = np.zeros((1, 30, 3))
    x[..., 0] = 1.0
    u = np.zeros((1, 30, 1))
    pred.identify(x, u)  # finite input works
    x[0, 5, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        pred.identify(x, u)
    u[0, 3, 0] = np.inf
    x[0, 5, 2] = 0.0
    with pytest.raises(ValueError, match="NaN or infinite"):
        pred.identify(x, u)
