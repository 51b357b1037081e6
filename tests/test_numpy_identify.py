"""The numpy copy of VCNODETI's identification identifies what the torch model identifies.

Windows are real MuJoCo pendulum episodes (randomised g, m, l; Gymnasium's starts and hanging
down; Perlin and uniform torques, and pendulums left hanging still).

Tolerances, each relative to the output's largest entry over the windows compared:

- the default copy (``torch_kernels=True``: the window fit and the matrix exponential through
  the torch model's own float32 kernels) against the **torch float32** path: within
  ``TIGHT_RTOL`` = 2e-6 everywhere (measured: at most 5e-7);
- the all-numpy copy (``torch_kernels=False``: both in float64) against the same model in
  **float64** on the same float32 inputs: within ``FLOAT64_RTOL`` = 2e-6 everywhere (float32
  arithmetic to rounding), where torch's float32 path is not: the context fit (a 4 × 4 ridge
  solve) is ill-conditioned on windows that barely move, and there torch's float32 value is up
  to ~5e-5 off the float64 one (``test_the_float64_copy_is_closer_to_the_exact_model_than_torch``).
  Against torch it is then within ``TORCH_RTOL`` = 1e-4 everywhere and ``TIGHT_RTOL`` in the
  median window.

A model with ``context_standardize`` divides each window's latents by their spread plus 1e-4:
on a pendulum hanging still that spread is rounding noise, and the two paths' standardised
inputs are different noise (8e-5 apart in d); those windows are left out for such models.

``tests/test_realtime_plans.py`` checks the latent MPC's plans with the default copy (the
held pendulum's plans follow the last bits of the identified system; with the all-numpy copy
16 % of those steps move by more than 1e-5 N·m, which that test does not allow).
"""

from __future__ import annotations

import copy
import functools

import numpy as np
import pytest
import torch
from torch import nn

from vcnode.data.generate import GenerateConfig, generate_dataset
from vcnode.data.normalize import MinMaxNormalizer
from vcnode.data.windows import make_windows
from vcnode.models import predictor as predictor_module
from vcnode.models.checkpoint import load_checkpoint
from vcnode.models.config import VCNODETIConfig
from vcnode.models.numpy_identify import NumpyLSTM, numpy_identifier
from vcnode.models.predictor import Predictor
from vcnode.models.registry import MODEL_KINDS, build_model
from vcnode.models.vcnodeti import VCNODETI
from vcnode.systems import get_system

pytestmark = pytest.mark.unit

FLOAT64_RTOL = 2e-6
TORCH_RTOL = 1e-4
TIGHT_RTOL = 2e-6
#: the last 8 of pendulum_windows() hang still
STILL = 8
FIELDS = ("A_d", "B_d", "o_d", "d_mean", "d_std")


@functools.lru_cache(maxsize=None)
def pendulum_windows() -> tuple[np.ndarray, np.ndarray]:
    """Raw MuJoCo pendulum windows ``x (W, 61, 3)``, ``u (W, 61, 1)`` (W = 40): 32 from seeded
    randomised episodes (both start sets, mixed Perlin/uniform torques), 8 hanging still.
    Cached: callers must not modify them."""
    xs, us = [], []
    for seed, start in ((1, "gym"), (2, "down")):
        ds = generate_dataset(GenerateConfig("mujoco-pendulum", episodes=4, steps=100, seed=seed, actions="mixed",
                                             start=start))
        win = make_windows(ds.x, ds.u, stride=10)
        pick = np.random.default_rng(seed).choice(len(win), 16, replace=False)
        xs.append(win.x[pick])
        us.append(win.u[pick])
    system = get_system("mujoco-pendulum")
    rng = np.random.default_rng(3)
    params = np.column_stack([rng.uniform(7, 13, 8), rng.uniform(0.7, 1.3, 8), rng.uniform(0.7, 1.3, 8)])
    state = system.initial_state(rng, 8, "down")
    still = []
    for _ in range(61):
        still.append(system.observe(state))
        state = system.step(state, np.zeros((8, 1)), params)
    xs.append(np.stack(still, axis=1))
    us.append(np.zeros((8, 61, 1)))
    return np.concatenate(xs), np.concatenate(us)


def _scale_error(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Per window (first axis), the largest |got − want| over the scale of ``want`` (all windows)."""
    scale = np.abs(want).max() + 1e-30
    return np.abs(got - want).reshape(len(want), -1).max(axis=1) / scale


@pytest.fixture(scope="module")
def shipped(shipped_model_dir):
    """(default numpy-path Predictor, torch-path Predictor, all-numpy Predictor) of the shipped VCNODETI."""
    return (Predictor.load(shipped_model_dir), Predictor.load(shipped_model_dir, numpy_identify=False),
            Predictor.load(shipped_model_dir, torch_kernels=False))


def _one_by_one(p: Predictor, x: np.ndarray, u: np.ndarray, d_shift=None) -> dict[str, np.ndarray]:
    """Identify each window alone (batch 1, the control step's size): field -> (W, ...)."""
    rows = [p.identify(x[i:i + 1], u[i:i + 1], None if d_shift is None else d_shift[i:i + 1]) for i in range(len(x))]
    return {f: np.concatenate([getattr(r, f) for r in rows]) for f in (*FIELDS, "eigenvalues")}


def _sorted_eigs(lam: np.ndarray) -> np.ndarray:
    """Eigenvalues ordered by (|λ| descending, imaginary part): conjugates tie on |λ|."""
    order = np.lexsort((lam.imag, -np.round(np.abs(lam), 5)), axis=-1)
    return np.take_along_axis(lam, order, axis=-1)


def test_the_shipped_model_identifies_as_its_torch_model(shipped):
    ours_p, torch_p, numpy_p = shipped
    assert ours_p._identify_np is not None and torch_p._identify_np is None
    assert ours_p._identify_np.torch_kernels and not numpy_p._identify_np.torch_kernels
    x, u = pendulum_windows()
    ref = _one_by_one(torch_p, x[:, :30], u[:, :30])
    for p, most, median in ((ours_p, TIGHT_RTOL, TIGHT_RTOL), (numpy_p, TORCH_RTOL, TIGHT_RTOL)):
        ours = _one_by_one(p, x[:, :30], u[:, :30])
        for f in FIELDS:
            err = _scale_error(ours[f], ref[f])
            assert err.max() <= most, f"{f}: {err.max():.1e}"
            assert np.median(err) <= median, f"{f}: median {np.median(err):.1e}"
        lam_err = np.abs(_sorted_eigs(ours["eigenvalues"]) - _sorted_eigs(ref["eigenvalues"])).max()
        assert lam_err <= 1e-4
        assert ours["eigenvalues"].dtype == np.complex64 and ours["A_d"].dtype == np.float32
        assert np.all(np.diff(np.abs(ours["eigenvalues"]), axis=-1) <= 1e-7)  # |λ| descending


def test_the_float64_copy_is_closer_to_the_exact_model_than_torch(shipped):
    """Both against the model in float64 on the same float32 inputs: the all-numpy copy is within
    FLOAT64_RTOL everywhere, torch's float32 path is not (the ill-conditioned window fits)."""
    _, torch_p, ours_p = shipped
    x, u = pendulum_windows()
    xn = torch.as_tensor(ours_p._x(x[:, :30], "x", 3)).double()
    un = torch.as_tensor(ours_p._u(u[:, :30], "u", len(x))).double()
    with torch.no_grad():
        exact = copy.deepcopy(torch_p.model).double().identify(xn, un)
    ours = _one_by_one(ours_p, x[:, :30], u[:, :30])
    ref = _one_by_one(torch_p, x[:, :30], u[:, :30])
    want = exact.d_mean.numpy()
    assert _scale_error(ours["d_mean"], want).max() <= FLOAT64_RTOL
    assert _scale_error(ref["d_mean"], want).max() > 5 * FLOAT64_RTOL  # the negative control: the test can fail
    a_ours = _scale_error(ours["A_d"], exact.A_d.numpy())
    assert a_ours.max() <= FLOAT64_RTOL


def test_embedding_shift_and_prediction_match_torch(shipped):
    ours_p, torch_p, _ = shipped
    x, u = pendulum_windows()
    sel = np.arange(0, len(x), 5)
    shift = np.random.default_rng(4).standard_normal((len(sel), ours_p._identify_np.config.embed_dim))
    ours = _one_by_one(ours_p, x[sel, :30], u[sel, :30], shift.astype(np.float32))
    ref = _one_by_one(torch_p, x[sel, :30], u[sel, :30], shift.astype(np.float32))
    for f in ("A_d", "B_d", "o_d", "d_mean"):
        assert _scale_error(ours[f], ref[f]).max() <= TIGHT_RTOL, f
    for samples in (0, 3):
        for i in sel[:4]:
            args = (x[i:i + 1, :30], u[i:i + 1, :30], x[i:i + 1, 30], u[i:i + 1, 30:60])
            got = ours_p.predict(*args, samples=samples, seed=7)
            want = torch_p.predict(*args, samples=samples, seed=7)
            assert got.shape == want.shape == (max(samples, 1), 1, 30, 3)
            # raw units: |θ̇| ≤ 8 rad/s; a 30-step rollout compounds the systems' float32 rounding
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-3)
    # the window read by identify is reused by predict: the same answer as a fresh Predictor's
    i = sel[1]
    args = (x[i:i + 1, :30], u[i:i + 1, :30], x[i:i + 1, 30], u[i:i + 1, 30:60])
    ours_p.identify(*args[:2])
    np.testing.assert_array_equal(ours_p.predict(*args), Predictor(ours_p.loaded).predict(*args))


def test_batches_above_the_crossover_take_torch_and_agree(shipped):
    ours_p, torch_p, _ = shipped
    x, u = pendulum_windows()
    n = predictor_module.NUMPY_MAX_BATCH + 1
    batch = ours_p.identify(x[:n, :30], u[:n, :30])
    ref = torch_p.identify(x[:n, :30], u[:n, :30])
    np.testing.assert_array_equal(batch.A_d, ref.A_d)  # the same torch computation
    alone = _one_by_one(ours_p, x[:n, :30], u[:n, :30])
    assert _scale_error(alone["A_d"], batch.A_d).max() <= TORCH_RTOL


def test_bad_input_is_refused_on_the_numpy_path(shipped):
    ours_p = shipped[0]
    x, u = pendulum_windows()
    with pytest.raises(ValueError, match="d_shift must be"):
        ours_p.identify(x[:1, :30], u[:1, :30], d_shift=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="NaN"):
        ours_p.identify(np.full((1, 30, 3), np.nan), u[:1, :30])
    with pytest.raises(ValueError, match="x0 must be"):
        ours_p.predict(x[:1, :30], u[:1, :30], x[:2, 30], u[:1, 30:60])


# --- randomly initialised models of every VCNODETI variant --------------------------------------
VARIANTS = {
    "paper": {},
    "context_lsq": dict(context_lsq=True),
    "standardize_rank_one": dict(context_standardize=True, rank_one=True),
    "no_offset_no_phi": dict(latent_offset=False, phi_dynamics=False),
    "one_lstm_layer": dict(lstm_layers=1, lstm_hidden=8),
    "three_lstm_layers": dict(lstm_layers=3, lstm_hidden=12, latent_dim=5, embed_dim=3),
}


def _normalised_windows(still: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Normalised float32 contexts of :func:`pendulum_windows` (without the still ones: ``still=False``)."""
    x, u = pendulum_windows()
    xn = MinMaxNormalizer.fit(x).transform(x)
    un = MinMaxNormalizer.from_bounds([-2.0], [2.0]).transform(u)
    keep = slice(None) if still else slice(0, len(x) - STILL)
    return xn[keep, :30].astype(np.float32), un[keep, :30].astype(np.float32)


@pytest.mark.parametrize("torch_kernels", [True, False])
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_a_random_model_of_each_variant_identifies_as_torch(variant, torch_kernels):
    torch.manual_seed(11)
    cfg = dict(obs_dim=3, action_dim=1, hidden=64, hidden_layers=3)
    model = VCNODETI(VCNODETIConfig(**{**cfg, **VARIANTS[variant]})).eval()
    if model.config.context_lsq:  # the fit's last layer starts at zero: give it weights to copy
        with torch.no_grad():
            model.fit_net[-1].weight.normal_(0.0, 0.1)
    copy_ = numpy_identifier(model, torch_kernels=torch_kernels)
    assert copy_ is not None
    x, u = _normalised_windows(still=not model.config.context_standardize)
    ours = copy_.identify(x, u)
    with torch.no_grad():
        ref = model.identify(torch.as_tensor(x), torch.as_tensor(u))
    for f, want in (("A_d", ref.A_d), ("B_d", ref.B_d), ("o_d", ref.o_d), ("d_mean", ref.d_mean),
                    ("d_logvar", ref.d_logvar)):
        err = _scale_error(getattr(ours, f), want.numpy())
        assert err.max() <= (TIGHT_RTOL if torch_kernels else TORCH_RTOL), f"{f}: {err.max():.1e}"
        assert np.median(err) <= TIGHT_RTOL, f"{f}: median {np.median(err):.1e}"


def test_the_shipped_spiral_model_without_inputs(shipped_model_dir):
    spiral = shipped_model_dir.parent / "spiral-vcnodeti"
    ours_p, torch_p = Predictor.load(spiral), Predictor.load(spiral, numpy_identify=False)
    assert ours_p._identify_np is not None and ours_p.action_dim == 0
    system = get_system("spiral")
    rng = np.random.default_rng(5)
    params, state = system.sample_params(rng, 6), system.initial_state(rng, 6)
    xs = []
    for _ in range(30):
        xs.append(system.observe(state))
        state = system.step(state, np.zeros((6, 0)), params)
    x, u = np.stack(xs, axis=1), np.zeros((6, 30, 0))
    ours, ref = _one_by_one(ours_p, x, u), _one_by_one(torch_p, x, u)
    for f in ("A_d", "o_d", "d_mean", "d_std"):
        assert _scale_error(ours[f], ref[f]).max() <= TIGHT_RTOL, f
    assert ours["B_d"].shape == (6, 2, 0)


def test_lstm_copy_equals_torch_lstm_and_refuses_what_it_does_not_copy():
    torch.manual_seed(2)
    for layers, hidden in ((1, 4), (2, 32), (3, 7)):
        lstm = nn.LSTM(5, hidden, num_layers=layers, batch_first=True, bidirectional=True)
        seq = torch.randn(3, 30, 5, generator=torch.Generator().manual_seed(layers))
        with torch.no_grad():
            _, (h_n, _) = lstm(seq)
        want = torch.cat([h_n[-2], h_n[-1]], dim=-1).numpy()
        np.testing.assert_allclose(NumpyLSTM(lstm).final_hidden(seq.numpy()), want, rtol=0, atol=2e-6)
    with pytest.raises(ValueError, match="bidirectional"):
        NumpyLSTM(nn.LSTM(5, 4, batch_first=True))


def test_other_kinds_and_copies_that_disagree_fall_back_to_torch(shipped_model_dir):
    torch.manual_seed(0)
    for kind, (cfg_cls, _) in MODEL_KINDS.items():
        if kind == "vcnodeti":
            continue
        kw = dict(obs_dim=3, action_dim=1, hidden=16, hidden_layers=1)
        assert numpy_identifier(build_model(kind, cfg_cls(**kw))) is None, kind
    # a model whose torch identify is not what its parts compute (the copy would be wrong): refused
    model = VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1, hidden=16, hidden_layers=1)).eval()
    assert numpy_identifier(model) is not None
    plain = model.identify

    def shifted(x, u):
        out = plain(x, u)
        out.A_d = out.A_d + 1e-3
        return out

    model.identify = shifted
    assert numpy_identifier(model) is None
    # a Predictor of another kind keeps torch and still identifies
    cnode = Predictor(load_checkpoint(shipped_model_dir.parent / "mujoco-pendulum-cnode"))
    assert cnode._identify_np is None
    x, u = pendulum_windows()
    assert cnode.identify(x[:1, :30], u[:1, :30]).A_d.shape == (1, 3, 3)
