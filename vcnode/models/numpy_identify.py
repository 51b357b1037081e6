"""A numpy inference copy of VCNODETI's identification (window -> ``A_d, B_d, o_d``).

At the batch sizes of one control step (one window, or a few) identification in torch costs
about 2 ms, most of it per-operation dispatch around little arithmetic: the encoder MLP over
the 30 context states, the 2-layer bidirectional LSTM, the window fit, ``φ_dynamics``, the heads
and one matrix exponential. Here the same float32 arithmetic runs in numpy:

- :class:`NumpyLSTM`: ``nn.LSTM(batch_first=True, bidirectional=True)`` with PyTorch's gate
  order (i, f, g, o) and both biases; the two directions of a layer advance together in one
  product per step (their recurrent weights side by side), with the gates laid out so that a
  step is eight numpy calls (``scipy.special.expit`` for the sigmoid gates).
- :class:`NumpyIdentifier`: the posterior ``(mean, logvar)`` of the embedding, the heads'
  ``Δ, B, o`` and the zero-order hold ``expm([[Δ, B, o], [0, 0, 0]])``. The window fit
  (``context_lsq``) and the exponential run, by default, on the torch model's own float32
  kernels (``torch_kernels=True``): the held pendulum's plans follow the last bits of the
  identified system, and with both in float64 numpy (:func:`window_fit_np`, :func:`zoh_np`:
  closer to the model's exact value, since the fit's ridge solve is ill-conditioned on windows
  that barely move, where torch's float32 result is up to ~5e-5 off) the plans drift from the
  recorded ones by more than ``tests/test_realtime_plans.py`` allows.

Results equal torch's to float32 rounding (summation orders differ): within 5e-7 of each
output's scale on pendulum windows with the torch kernels, within 2e-6 of the float64 model
without them (``tests/test_numpy_identify.py``). :func:`numpy_identifier` checks a copy on
seeded probe windows before it hands it out, and covers only ``VCNODETI`` (any other model kind
gets None: the caller keeps torch). :func:`one_blas_thread` keeps BLAS on one thread around it.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.special import expit
from threadpoolctl import ThreadpoolController
import torch
from torch import nn

from vcnode.models.base import check_window_inputs
from vcnode.models.latent import LatentSystem, zoh_discretise
from vcnode.models.layers import MLP
from vcnode.models.numpy_mlp import NumpyMLP, copy_mlp
from vcnode.models.vcnodeti import VCNODETI
from vcnode.models.window_fit import RIDGE, window_fit

#: PyTorch's gate blocks in an LSTM weight: input, forget, cell (g), output
_I, _F, _G, _O = range(4)
#: our column order of the gates: forget and input (side by side, so that ``[f, i] * [c, g]`` is one
#: product), output, then the tanh gate
_ORDER = (_F, _I, _O, _G)


class NumpyLSTM:
    """Inference copy of a bidirectional ``nn.LSTM`` (batch first, any number of layers).

    ``final_hidden(seq (B, N, in)) -> (B, 2H)``: the last layer's final hidden states,
    ``[forward after step N-1, backward after step 0]`` (``torch.cat([h_n[-2], h_n[-1]], -1)``).
    """

    def __init__(self, lstm: nn.LSTM) -> None:
        if not (lstm.bidirectional and lstm.batch_first and lstm.bias and lstm.proj_size == 0):
            raise ValueError("NumpyLSTM copies a batch-first bidirectional LSTM with biases and no projection")
        H = self.hidden = lstm.hidden_size
        self.layers: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for k in range(lstm.num_layers):
            w_in, bias, w_rec = [], [], np.zeros((2 * H, 4, 2, H), dtype=np.float32)
            for j, sfx in enumerate(("", "_reverse")):
                w_ih = _param(lstm, f"weight_ih_l{k}{sfx}").reshape(4, H, -1)  # (gate, H, in)
                w_hh = _param(lstm, f"weight_hh_l{k}{sfx}").reshape(4, H, H)
                b = (_param(lstm, f"bias_ih_l{k}{sfx}") + _param(lstm, f"bias_hh_l{k}{sfx}")).reshape(4, H)
                w_in.append(np.concatenate([w_ih[g].T for g in _ORDER], axis=1))
                bias.append(np.concatenate([b[g] for g in _ORDER]))
                for n, g in enumerate(_ORDER):
                    w_rec[j * H:(j + 1) * H, n, j] = w_hh[g].T
            #: per layer: input weights (in, 2·4H) [forward gates | backward gates], summed biases (2·4H,),
            #: recurrent weights (2H, 8H) mapping [h_f, h_b] to the gates laid out (gate, direction, H)
            self.layers.append((np.concatenate(w_in, axis=1), np.concatenate(bias), w_rec.reshape(2 * H, 8 * H)))

    def final_hidden(self, seq: np.ndarray) -> np.ndarray:
        """``seq (B, N, in)`` float32 -> ``(B, 2H)``; see the class docstring."""
        B, N = seq.shape[:2]
        H = self.hidden
        x = np.ascontiguousarray(seq.transpose(1, 0, 2))  # time-major (N, B, in)
        dot, tanh, mul, add = np.dot, np.tanh, np.multiply, np.add
        hs = np.zeros((N + 1, B, 2 * H), dtype=np.float32)
        for li, (w_in, bias, w_rec) in enumerate(self.layers):
            proj = x @ w_in + bias  # (N, B, 8H): [forward gates at t | backward gates at t]
            # step k reads the forward gates at t = k and the backward gates at t = N-1-k, interleaved per gate
            gates_in = np.stack([proj[:, :, :4 * H].reshape(N, B, 4, H),
                                 proj[::-1, :, 4 * H:].reshape(N, B, 4, H)], axis=3).reshape(N, B, 8 * H)
            # hs[k]: hidden state [h_f(t=k), h_b(t=N-1-k)] after step k; hs[N]: the zero start
            hs = np.zeros((N + 1, B, 2 * H), dtype=np.float32)
            cg = np.zeros((B, 4 * H), dtype=np.float32)  # [cell state c, tanh gate g]
            c, g_out = cg[:, :2 * H], cg[:, 2 * H:]
            gates = np.empty((B, 8 * H), dtype=np.float32)  # [f, i, o, g], each (direction, H)
            sig, fi, o_g, g_in = gates[:, :6 * H], gates[:, :4 * H], gates[:, 4 * H:6 * H], gates[:, 6 * H:]
            prod = np.empty((B, 4 * H), dtype=np.float32)
            fc, ig = prod[:, :2 * H], prod[:, 2 * H:]
            tc = np.empty((B, 2 * H), dtype=np.float32)
            h = hs[N]
            for k in range(N):
                dot(h, w_rec, out=gates)
                add(gates, gates_in[k], out=gates)
                expit(sig, out=sig)
                tanh(g_in, out=g_out)
                mul(fi, cg, out=prod)  # [f·c, i·g]
                add(fc, ig, out=c)
                tanh(c, out=tc)
                h = hs[k]
                mul(o_g, tc, out=h)
            # next layer's input at t: [h_f(t), h_b(t)]; h_b(t) was made at step N-1-t
            x = np.concatenate([hs[:N, :, :H], hs[N - 1::-1, :, H:]], axis=-1)
        return hs[N - 1]


def window_fit_np(x_ctx: np.ndarray, u_ctx: np.ndarray, dt: float, ridge: float = RIDGE) -> np.ndarray:
    """:func:`vcnode.models.window_fit.window_fit` in numpy: ``x_ctx (B, N, dx)``, ``u_ctx (B, N, du)``
    -> ``(B, window_fit_dim)`` in their dtype (the same ridge least-squares rates, means, log-variances;
    the regressors' and the steps' covariances come from one product); N = 1 gives the same
    "no information" features as the torch function."""
    B, N, dx = x_ctx.shape
    r = dx + u_ctx.shape[-1]
    if N < 1:
        raise ValueError(f"window_fit needs at least 1 step, got {N}")
    if N == 1:  # no transition: window_fit's "no information" features (window_fit.no_information)
        out = np.zeros((B, dx * r + dx + r), dtype=x_ctx.dtype)
        out[:, dx * r + dx:] = np.log(ridge)
        return out
    both = np.concatenate([x_ctx[:, :-1], u_ctx[:, :-1], x_ctx[:, 1:] - x_ctx[:, :-1]], axis=-1)  # (B, N-1, r+dx)
    mean = both.mean(axis=1)
    centred = both - mean[:, None]
    cov = centred[:, :, :r].transpose(0, 2, 1) @ centred / (N - 1)  # (B, r, r+dx): [cov(reg), cov(reg, step)]
    var = np.diagonal(cov[:, :, :r], axis1=-2, axis2=-1)
    ridge_eye = np.eye(r, dtype=cov.dtype) * cov.dtype.type(ridge)
    theta = np.linalg.solve(cov[:, :, :r] + ridge_eye, cov[:, :, r:])  # (B, r, dx)
    return np.concatenate([theta.reshape(B, -1) / dt, mean[:, r:] / dt, np.log(var + cov.dtype.type(ridge))], axis=-1)


@dataclass
class NumpyIdentification:
    """Numpy float32 identification of B windows in normalised units: ``d_mean, d_logvar (B, E)``,
    ``A_d (B, nz, nz)``, ``B_d (B, nz, du)`` (on the normalised action), ``o_d (B, nz)``."""

    d_mean: np.ndarray
    d_logvar: np.ndarray
    A_d: np.ndarray
    B_d: np.ndarray
    o_d: np.ndarray


class NumpyIdentifier:
    """VCNODETI's ``posterior``, ``system`` and zero-order hold in numpy (see the module docstring).

    Inputs are normalised float32 windows ``x (B, K, dx)``, ``u (B, K, du)`` (K in ``1..context_len``); build one with
    :func:`numpy_identifier`, which checks it against the torch model.

    ``torch_kernels=True`` computes the two steps whose last bits the latent MPC's plans follow
    most, the window fit and the matrix exponential, with the torch model's own float32 kernels
    (``window_fit``, ``zoh_discretise``; their cost beside the all-numpy copy's is in
    ``benchmarks/bench_solvers.py``); ``False`` evaluates both in float64 numpy/scipy, which is
    closer to the model's exact value but moves the plans of 16 % of the steps near upright by
    more than 1e-5 N·m from the recorded ones (``tests/test_realtime_plans.py`` allows 10 %)."""

    def __init__(self, model: VCNODETI, torch_kernels: bool = True) -> None:
        if type(model) is not VCNODETI:
            raise TypeError(f"NumpyIdentifier copies a VCNODETI, not {type(model).__name__}")
        self.torch_kernels = torch_kernels
        c = self.config = model.config
        self.encoder = copy_mlp(model.encoder)
        enc = model.dynamics_encoder
        self.lstm = NumpyLSTM(enc.lstm)
        self.to_stats = (_param(enc.to_stats, "weight").T.copy(), _param(enc.to_stats, "bias"))
        self.fit_net = NumpyMLP(model.fit_net) if c.context_lsq else None
        self.phi = NumpyMLP(model.phi_dynamics) if isinstance(model.phi_dynamics, MLP) else None
        heads = model.heads
        self.delta = (_param(heads.delta, "weight").T.copy(), _param(heads.delta, "bias"))
        self.b = None if heads.b is None else (_param(heads.b, "weight").T.copy(), _param(heads.b, "bias"))
        self.o = None if heads.o is None else (_param(heads.o, "weight").T.copy(), _param(heads.o, "bias"))

    def posterior(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """q(d | window): ``(mean (B, E), logvar (B, E))`` from ``x (B, K, dx)``, ``u (B, K, du)``, any K in
        ``1..context_len`` (else ``ValueError`` naming K, as the torch model)."""
        c = self.config
        check_window_inputs(x, u, c.obs_dim, c.action_dim, max_steps=c.context_len)
        B, N = x.shape[:2]
        z = self.encoder(x.reshape(B * N, -1)).reshape(B, N, -1)
        parts = [z]
        if c.context_standardize:
            centred = z - z.mean(axis=1, keepdims=True)
            scale = np.sqrt((centred ** 2).sum(axis=-1).mean(axis=1) + 1e-4 ** 2)  # as standardize_context
            parts.append(centred / scale[:, None, None])
        w, b = self.to_stats
        stats = self.lstm.final_hidden(np.concatenate([*parts, u], axis=-1)) @ w + b
        if self.fit_net is not None:  # its 4 × 4 solve is ill-conditioned on a window that barely moves
            if self.torch_kernels:
                with torch.no_grad():
                    fit = window_fit(torch.from_numpy(x), torch.from_numpy(u), c.dt).numpy()
            else:
                fit = window_fit_np(x.astype(np.float64), u.astype(np.float64), c.dt).astype(np.float32)
            stats = stats + self.fit_net(fit)
        E = c.embed_dim
        return stats[:, :E], stats[:, E:]

    def system(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Embeddings ``d (B, E)`` -> the heads' ``delta (B, nz, nz)``, ``b (B, nz, du)``, ``o (B, nz)``."""
        c = self.config
        B, nz, du = len(d), c.latent_dim, c.action_dim
        h = self.phi(d) if self.phi is not None else d
        raw = h @ self.delta[0] + self.delta[1]
        if c.rank_one:
            delta = raw[:, :nz, None] * raw[:, None, nz:]
        else:
            delta = raw.reshape(B, nz, nz)
        b = (h @ self.b[0] + self.b[1]).reshape(B, nz, du) if self.b is not None else np.zeros((B, nz, 0), np.float32)
        o = h @ self.o[0] + self.o[1] if self.o is not None else np.zeros((B, nz), np.float32)
        return delta, b, o

    def discretise(self, delta: np.ndarray, b: np.ndarray, o: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Zero-order hold of the heads' output: float32 ``A_d (B, nz, nz)``, ``B_d (B, nz, du)``,
        ``o_d (B, nz)`` (torch's ``zoh_discretise`` or :func:`zoh_np`, see ``torch_kernels``)."""
        if not self.torch_kernels:
            return zoh_np(delta, b, o)
        with torch.no_grad():
            disc = zoh_discretise(LatentSystem(torch.from_numpy(delta), torch.from_numpy(b), torch.from_numpy(o),
                                               self.config.dt))
        return disc.A_d.numpy(), disc.B_d.numpy(), disc.o_d.numpy()

    def identify(self, x: np.ndarray, u: np.ndarray, d_shift: np.ndarray | None = None) -> NumpyIdentification:
        """The system of the posterior mean (plus ``d_shift (B, E)`` if given) of each window."""
        mean, logvar = self.posterior(x, u)
        if d_shift is not None:
            mean = mean + d_shift
        A_d, B_d, o_d = self.discretise(*self.system(mean))
        return NumpyIdentification(mean, logvar, A_d, B_d, o_d)


def zoh_np(delta: np.ndarray, b: np.ndarray, o: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``[A_d B_d o_d] = expm([[Δ, B, o], [0, 0, 0]])`` (:func:`vcnode.models.latent.zoh_discretise`):
    ``delta (B, nz, nz)``, ``b (B, nz, du)``, ``o (B, nz)`` -> float32 ``A_d, B_d, o_d``, the
    exponential evaluated in float64 by ``scipy.linalg.expm`` on one BLAS thread."""
    batch, nz, du = b.shape
    size = nz + du + 1
    block = np.zeros((batch, size, size))
    block[:, :nz, :nz], block[:, :nz, nz:nz + du], block[:, :nz, nz + du] = delta, b, o
    with one_blas_thread():
        e = scipy.linalg.expm(block[0])[None] if batch == 1 else scipy.linalg.expm(block)
    e = e.astype(np.float32)
    return e[:, :nz, :nz], e[:, :nz, nz:nz + du], e[:, :nz, nz + du]


#: the BLAS libraries loaded with numpy and scipy (threadpoolctl), found on first use
_BLAS: list | None = None


@contextmanager
def one_blas_thread():
    """Numpy's and scipy's BLAS on one thread inside (restored after): OpenBLAS splits even an
    18 × 18 product or a 2-row LSTM step over its threads, and on a busy machine the second
    thread waits for a core (an ``expm`` took 8 ms instead of 0.03 ms). About 1 µs when the
    caller already limited them (``LatentMPC`` does), so it is cheap to nest."""
    global _BLAS
    if _BLAS is None:
        _BLAS = ThreadpoolController().select(user_api="blas").lib_controllers
    changed = [(lib, n) for lib in _BLAS if (n := lib.get_num_threads()) != 1]
    for lib, _ in changed:
        lib.set_num_threads(1)
    try:
        yield
    finally:
        for lib, n in changed:
            lib.set_num_threads(n)


def numpy_identifier(model: object, seed: int = 0, rtol: float = 1e-5,
                     torch_kernels: bool = True) -> NumpyIdentifier | None:
    """A :class:`NumpyIdentifier` of ``model`` if it is a ``VCNODETI`` whose copy reproduces
    ``model.identify`` (``d_mean, d_logvar, A_d, B_d, o_d``) on 8 seeded probe windows (uniform
    in [0, 1], the normalised range) to ``rtol`` of each output's scale; otherwise None (the
    caller keeps the torch path)."""
    if type(model) is not VCNODETI:
        return None
    c = model.config
    copy = NumpyIdentifier(model, torch_kernels)
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.0, (8, c.context_len, c.obs_dim)).astype(np.float32)
    u = rng.uniform(0.0, 1.0, (8, c.context_len, c.action_dim)).astype(np.float32)
    with torch.no_grad():
        ref = model.identify(torch.as_tensor(x), torch.as_tensor(u))
    ours = copy.identify(x, u)
    for name, want in (("d_mean", ref.d_mean), ("d_logvar", ref.d_logvar), ("A_d", ref.A_d), ("B_d", ref.B_d),
                       ("o_d", ref.o_d)):
        want, got = want.numpy(), getattr(ours, name)
        atol = rtol * float(np.abs(want).max(initial=0.0) + 1e-12)
        if got.shape != want.shape or not np.allclose(got, want, rtol=rtol, atol=atol):
            return None
    return copy


def _param(module: nn.Module, name: str) -> np.ndarray:
    return getattr(module, name).detach().cpu().numpy().astype(np.float32)


__all__ = ["NumpyIdentification", "NumpyIdentifier", "NumpyLSTM", "numpy_identifier", "one_blas_thread",
           "window_fit_np", "zoh_np"]
