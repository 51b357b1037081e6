"""``Predictor``: a loaded model behind a raw-units numpy interface (what MPC and the app use).

Observations and torques go in and come out in raw units; the normalisation saved in the
checkpoint (``normalizer = {"x": MinMaxNormalizer.to_dict(), "u": ...}``) is applied inside.
Latents ``z`` are the model's own (no units). Every call runs under ``torch.no_grad`` in
float32 and returns numpy arrays.

With ``u_n = (u - u_min) / u_scale`` folded in, the identified discrete system acts on the raw
torque::

    z_{k+1} = A_d z_k + B_raw u_k + o_raw,   B_raw = B_d / u_scale,   o_raw = o_d - B_raw u_min

Up to :data:`NUMPY_MAX_BATCH` windows a VCNODETI's ``identify`` (and ``predict`` with the
``exact`` solver) run on numpy copies of the model (:mod:`vcnode.models.numpy_identify`, checked
against torch when loaded), where torch's per-operation dispatch would be most of the cost;
other models, larger batches and other solvers use the torch model. The numpy path keeps the
last window's posterior (and the system of its mean), so ``identify`` then ``predict`` on one
window, or two ``identify`` calls with different ``d_shift``, read the window once; the result
is the same as computing it again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.func import jacrev, vmap

from vcnode.models.base import identification_of
from vcnode.models.checkpoint import Loaded, load_checkpoint, normalizers_from_dict
from vcnode.models.layers import MLP
from vcnode.models.numpy_identify import NumpyIdentifier, numpy_identifier, one_blas_thread
from vcnode.models.numpy_mlp import numpy_copy

#: the largest batch identified (and predicted) on the numpy copy; torch above it, where its batched
#: kernels win (the crossover measured by ``benchmarks/bench_solvers.py``: identify alone is about
#: even from batch 2 to 8 and faster in torch from 16)
NUMPY_MAX_BATCH = 8


@dataclass
class Identified:
    """Raw-units identification of B systems (numpy, float32 / complex64).

    ``A_d (B, nz, nz)``, ``B_d (B, nz, du)`` acting on the **raw** torque, ``o_d (B, nz)``,
    ``eigenvalues (B, nz)`` complex (of A_d, by |λ| descending), ``d_mean, d_std (B, E)``.
    """

    A_d: np.ndarray
    B_d: np.ndarray
    o_d: np.ndarray
    eigenvalues: np.ndarray
    d_mean: np.ndarray
    d_std: np.ndarray


class Predictor:
    """Raw-units numpy front end of a loaded checkpoint (see the module docstring)."""

    def __init__(self, loaded: Loaded, *, numpy_identify: bool = True, torch_kernels: bool = True) -> None:
        """``numpy_identify=False`` keeps identification and prediction on the torch model (the
        reference the numpy copy is checked and benchmarked against); ``torch_kernels`` is the
        copy's choice for the window fit and the matrix exponential (see
        :class:`~vcnode.models.numpy_identify.NumpyIdentifier`)."""
        self.loaded = loaded
        self.model = loaded.model.float().eval()
        cfg = self.model.config
        self.obs_dim, self.action_dim = int(cfg.obs_dim), int(cfg.action_dim)
        self.latent_dim = int(getattr(cfg, "latent_dim", 0))
        self.x_norm, self.u_norm = normalizers_from_dict(loaded.normalizer, self.obs_dim, self.action_dim)
        self.dt = loaded.dt
        #: where the embedding sits held and swinging, if the checkpoint has it (:mod:`vcnode.models.embedding_calibration`)
        self.embedding_calibration = loaded.embedding_calibration
        # numpy copies of MLP encoders and decoders for encode/decode (see vcnode.models.numpy_mlp); None: torch
        self._encoder_np = numpy_copy(getattr(self.model, "encoder", None), self.model.encode)
        self._decoder_np = numpy_copy(getattr(self.model, "decoder", None), self.model.decode)
        #: the shortest window :meth:`identify` reads (1 for models with ``variable_context``, else the whole context)
        self.min_context = 1 if getattr(self.model, "variable_context", False) else int(getattr(cfg, "context_len", 30))
        #: numpy copy of identification (vcnode.models.numpy_identify); None: torch only
        self._identify_np: NumpyIdentifier | None = (numpy_identifier(self.model, torch_kernels=torch_kernels)
                                                    if numpy_identify else None)
        #: the numpy path's last window: (key, mean, logvar, (A_d, B_d, o_d) of the mean or None)
        self._last: tuple | None = None

    @classmethod
    def load(cls, directory, *, numpy_identify: bool = True, torch_kernels: bool = True) -> "Predictor":
        """``Predictor(load_checkpoint(directory), ...)``; raises ``CheckpointError`` on a bad checkpoint."""
        return cls(load_checkpoint(directory), numpy_identify=numpy_identify, torch_kernels=torch_kernels)

    # --- conversions ----------------------------------------------------------------------
    def _x(self, x: np.ndarray, name: str, ndim: int) -> np.ndarray:
        """Checked raw observations -> normalised float32 numpy (a torch tensor shares it)."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != ndim or x.shape[-1] != self.obs_dim:
            raise ValueError(f"{name} must have {ndim} axes, the last of size {self.obs_dim}; got {x.shape}")
        _check_finite(x, name)
        return np.asarray(self.x_norm.transform(x), dtype=np.float32)

    def _u(self, u: np.ndarray, name: str, batch: int) -> np.ndarray:
        """Checked raw torques ``(batch, T, du)`` -> normalised float32 numpy."""
        u = np.asarray(u, dtype=np.float64)
        if u.ndim != 3 or u.shape[0] != batch or u.shape[-1] != self.action_dim:
            raise ValueError(f"{name} must be ({batch}, T, {self.action_dim}); got {u.shape}")
        _check_finite(u, name)
        return np.asarray(self.u_norm.transform(u), dtype=np.float32)

    def _on_numpy(self, batch: int) -> bool:
        """Whether a call over ``batch`` windows takes the numpy copy."""
        return self._identify_np is not None and 1 <= batch <= NUMPY_MAX_BATCH

    def _posterior_np(self, x: np.ndarray, u: np.ndarray, d_shift: np.ndarray | None = None,
                      system: bool = True) -> tuple[np.ndarray, np.ndarray, tuple | None]:
        """Numpy path, normalised float32 windows ``x (B, N, dx)``, ``u (B, N, du)``: ``(d, logvar,
        (A_d, B_d, o_d) of d or None)`` with ``d`` the posterior mean plus ``d_shift`` (if given);
        the system only with ``system``. Reuses the previous call's posterior when the window is
        the same; the arrays returned are the caller's own."""
        ni = self._identify_np
        key = (x.shape, u.shape, x.tobytes(), u.tobytes())
        last = self._last
        if last is None or last[0] != key:
            mean, logvar = ni.posterior(x, u)
            last = (key, mean, logvar, None)
        mean, logvar, sys_mean = last[1], last[2], last[3]
        if d_shift is not None:
            d = mean + d_shift
            sys_d = ni.discretise(*ni.system(d)) if system else None
        else:
            d = mean.copy()
            if system and sys_mean is None:
                sys_mean = ni.discretise(*ni.system(mean))
            sys_d = tuple(a.copy() for a in sys_mean) if system else None
        self._last = (key, mean, logvar, sys_mean)
        return d, logvar.copy(), sys_d

    def _raw_system(self, A_d: np.ndarray, B_d: np.ndarray, o_d: np.ndarray, d_mean: np.ndarray,
                    d_logvar: np.ndarray, eigenvalues: np.ndarray) -> Identified:
        """The normalised-units system (float32 numpy) as :class:`Identified`, acting on the raw torque."""
        b_raw = B_d / np.asarray(self.u_norm.scale, dtype=np.float32)
        o_raw = o_d - (b_raw * np.asarray(self.u_norm.min, dtype=np.float32)).sum(-1)
        return Identified(A_d=A_d, B_d=b_raw, o_d=o_raw, eigenvalues=eigenvalues.astype(np.complex64),
                          d_mean=d_mean, d_std=np.exp(np.float32(0.5) * d_logvar))

    # --- public ---------------------------------------------------------------------------
    @torch.no_grad()
    def identify(self, x_hist: np.ndarray, u_hist: np.ndarray, d_shift: np.ndarray | None = None) -> Identified:
        """Identify from ``x_hist (B, N, dx)``, ``u_hist (B, N, du)`` raw: a VCNODETI reads any window
        length N = K in ``1..context_len`` (30; else ``ValueError`` naming K), the other kinds what their
        ``identify`` accepts. The numpy path's cache is keyed on the window itself (its shape too).

        ``d_shift (B, E)``: added to the posterior mean of the embedding before it becomes the
        latent system (``d_mean`` in the result is the moved one); for models with an embedding
        only (see :mod:`vcnode.mpc.pendulum.embedding_shift`)."""
        x = self._x(x_hist, "x_hist", 3)
        u = self._u(u_hist, "u_hist", x.shape[0])
        if self._on_numpy(len(x)):
            shift = None
            if d_shift is not None:
                shift = np.asarray(d_shift, dtype=np.float32)
                want = (len(x), self._identify_np.config.embed_dim)
                if shift.shape != want:
                    raise ValueError(f"d_shift must be {want}; got {shift.shape}")
            with one_blas_thread():
                mean, logvar, (A_d, B_d, o_d) = self._posterior_np(x, u, shift)
                lam = np.linalg.eigvals(A_d)
            order = np.argsort(-np.abs(lam), axis=-1, kind="stable")
            return self._raw_system(A_d, B_d, o_d, mean, logvar, np.take_along_axis(lam, order, axis=-1))
        x, u = torch.as_tensor(x), torch.as_tensor(u)
        if d_shift is None:
            ident = self.model.identify(x, u)
        else:
            if not hasattr(self.model, "posterior") or not hasattr(self.model, "system"):
                raise ValueError(f"d_shift needs a model with a dynamics embedding, not {type(self.model).__name__}")
            mean, logvar = self.model.posterior(x, u)
            shift = np.asarray(d_shift, dtype=np.float32)
            if shift.shape != tuple(mean.shape):
                raise ValueError(f"d_shift must be {tuple(mean.shape)}; got {shift.shape}")
            d = mean + torch.as_tensor(shift)
            ident = identification_of(self.model.system(d), d, logvar)
        return self._raw_system(ident.A_d.numpy(), ident.B_d.numpy(), ident.o_d.numpy(), ident.d_mean.numpy(),
                                ident.d_logvar.numpy(), ident.eigenvalues.numpy())

    @torch.no_grad()
    def predict(
        self,
        x_hist: np.ndarray,
        u_hist: np.ndarray,
        x0: np.ndarray,
        u_future: np.ndarray,
        samples: int = 0,
        solver: str = "exact",
        seed: int = 0,
    ) -> np.ndarray:
        """Raw states after each future control, ``(K, B, H, dx)`` (``samples=0``: mean, K = 1).

        ``x_hist (B, N, dx)``, ``u_hist (B, N, du)``, ``x0 (B, dx)``, ``u_future (B, H, du)``, raw.
        ``seed`` seeds the posterior draws when ``samples > 0``.
        """
        x = self._x(x_hist, "x_hist", 3)
        batch = x.shape[0]
        x0_n = self._x(x0, "x0", 2)
        u_n, uf_n = self._u(u_hist, "u_hist", batch), self._u(u_future, "u_future", batch)
        generator = torch.Generator().manual_seed(int(seed))
        numpy_path = self._on_numpy(batch) and self._encoder_np is not None and self._decoder_np is not None
        if solver == "exact" and numpy_path and x0_n.shape[0] == batch and samples >= 0:
            with one_blas_thread():
                out = self._predict_np(x, u_n, x0_n, uf_n, samples, generator)
        else:
            out = self.model.predict(
                torch.as_tensor(x), torch.as_tensor(u_n), torch.as_tensor(x0_n), torch.as_tensor(uf_n),
                samples=samples, solver=solver, generator=generator,
            ).numpy()
        return self.x_norm.inverse(out.astype(np.float64)).astype(np.float32)

    def _predict_np(self, x: np.ndarray, u: np.ndarray, x0: np.ndarray, u_future: np.ndarray, samples: int,
                    generator: torch.Generator) -> np.ndarray:
        """VCNODETI's ``predict`` with the exact solver on the numpy copy, normalised units:
        ``(K, B, H, dx)``. Posterior draws are torch's (``generator``), as the model's own."""
        ni = self._identify_np
        mean, logvar, system = self._posterior_np(x, u, system=samples == 0)
        k, batch, horizon = max(samples, 1), len(x), u_future.shape[1]
        if samples == 0:
            A_d, B_d, o_d = system
        else:
            eps = torch.randn((samples, *mean.shape), generator=generator, dtype=torch.float32).numpy()
            d = mean + np.exp(np.float32(0.5) * logvar) * eps
            A_d, B_d, o_d = ni.discretise(*ni.system(d.reshape(k * batch, -1)))
        z = np.tile(self._encoder_np(x0), (k, 1))
        drive = np.einsum("bij,bkj->bki", B_d, np.tile(u_future, (k, 1, 1))) + o_d[:, None]  # (K·B, H, nz)
        a_t = A_d.transpose(0, 2, 1)
        zs = np.empty((k * batch, horizon, z.shape[-1]), dtype=np.float32)
        z = z[:, None, :]
        for t in range(horizon):
            z = np.matmul(z, a_t) + drive[:, t:t + 1]
            zs[:, t:t + 1] = z
        return self._decoder_np(zs.reshape(-1, zs.shape[-1])).reshape(k, batch, horizon, self.obs_dim)

    @torch.no_grad()
    def encode(self, x: np.ndarray) -> np.ndarray:
        """Raw states ``(..., dx)`` -> latents ``(..., nz)``."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim < 1 or x.shape[-1] != self.obs_dim:
            raise ValueError(f"x must end with an axis of size {self.obs_dim}; got {x.shape}")
        xn = np.asarray(self.x_norm.transform(x), dtype=np.float32)
        if self._encoder_np is not None:
            return self._encoder_np(xn.reshape(-1, self.obs_dim)).reshape(*x.shape[:-1], self.latent_dim)
        return self.model.encode(torch.as_tensor(xn)).numpy()

    def _z(self, z: np.ndarray) -> torch.Tensor:
        z = np.asarray(z, dtype=np.float32)
        if z.ndim < 1 or z.shape[-1] != self.latent_dim:
            raise ValueError(f"z must end with an axis of size {self.latent_dim}; got {z.shape}")
        return torch.as_tensor(z)

    @torch.no_grad()
    def decode(self, z: np.ndarray) -> np.ndarray:
        """Latents ``(..., nz)`` -> raw states ``(..., dx)``."""
        zt = self._z(z)
        if self._decoder_np is not None:
            out = self._decoder_np(zt.numpy().reshape(-1, self.latent_dim)).reshape(*zt.shape[:-1], self.obs_dim)
        else:
            out = self.model.decode(zt).numpy()
        out = out.astype(np.float64)
        return self.x_norm.inverse(out).astype(np.float32)

    @torch.no_grad()
    def decode_with_jacobian(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw states ``(..., dx)`` and ``∂ x_raw / ∂ z`` ``(..., dx, nz)`` at each latent
        ``z (..., nz)``, from one pass (a ReLU-MLP decoder's Jacobian is formed directly,
        see :meth:`MLP.value_and_jacobian`; any other decoder goes through autograd)."""
        zt = self._z(z)
        lead = zt.shape[:-1]
        flat = zt.reshape(-1, self.latent_dim)
        decoder = getattr(self.model, "decoder", None)
        if self._decoder_np is not None:
            out, jac = self._decoder_np.value_and_jacobian(flat.numpy())  # (M, dx), (M, dx, nz)
        elif isinstance(decoder, MLP):
            out, jac = (t.numpy() for t in decoder.value_and_jacobian(flat))
        else:
            out, jac = self.model.decode(flat).numpy(), vmap(jacrev(self.model.decode))(flat).numpy()
        x = self.x_norm.inverse(out.astype(np.float64)).astype(np.float32)
        scale = np.asarray(self.x_norm.scale, dtype=np.float32)[:, None]
        jac = (jac * scale).reshape(*lead, self.obs_dim, self.latent_dim)
        return x.reshape(*lead, self.obs_dim), jac

    def decoder_jacobian(self, z: np.ndarray) -> np.ndarray:
        """∂ x_raw / ∂ z at each latent: ``z (..., nz)`` -> ``(..., dx, nz)``."""
        return self.decode_with_jacobian(z)[1]

    @torch.no_grad()
    def eigenvalues(self, x_hist: np.ndarray, u_hist: np.ndarray) -> np.ndarray:
        """Complex eigenvalues ``(B, nz)`` of the identified A_d (|λ| descending)."""
        return self.identify(x_hist, u_hist).eigenvalues


def _check_finite(a: np.ndarray, name: str) -> None:
    """Reject NaN/inf early: LAPACK's eigenvalue routine aborts the process on them."""
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
