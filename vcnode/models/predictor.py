"""``Predictor``: a loaded model behind a raw-units numpy interface (what MPC and the app use).

Observations and torques go in and come out in raw units; the normalisation saved in the
checkpoint (``normalizer = {"x": MinMaxNormalizer.to_dict(), "u": ...}``) is applied inside.
Latents ``z`` are the model's own (no units). Every call runs under ``torch.no_grad`` in
float32 and returns numpy arrays.

With ``u_n = (u - u_min) / u_scale`` folded in, the identified discrete system acts on the raw
torque::

    z_{k+1} = A_d z_k + B_raw u_k + o_raw,   B_raw = B_d / u_scale,   o_raw = o_d - B_raw u_min
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.func import jacrev, vmap

from vcnode.models.base import identification_of
from vcnode.models.checkpoint import Loaded, load_checkpoint, normalizers_from_dict
from vcnode.models.layers import MLP
from vcnode.models.numpy_mlp import numpy_copy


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

    def __init__(self, loaded: Loaded) -> None:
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

    @classmethod
    def load(cls, directory) -> "Predictor":
        """``Predictor(load_checkpoint(directory))``; raises ``CheckpointError`` on a bad checkpoint."""
        return cls(load_checkpoint(directory))

    # --- conversions ----------------------------------------------------------------------
    def _x(self, x: np.ndarray, name: str, ndim: int) -> torch.Tensor:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != ndim or x.shape[-1] != self.obs_dim:
            raise ValueError(f"{name} must have {ndim} axes, the last of size {self.obs_dim}; got {x.shape}")
        _check_finite(x, name)
        return torch.as_tensor(self.x_norm.transform(x), dtype=torch.float32)

    def _u(self, u: np.ndarray, name: str, batch: int) -> torch.Tensor:
        u = np.asarray(u, dtype=np.float64)
        if u.ndim != 3 or u.shape[0] != batch or u.shape[-1] != self.action_dim:
            raise ValueError(f"{name} must be ({batch}, T, {self.action_dim}); got {u.shape}")
        _check_finite(u, name)
        return torch.as_tensor(self.u_norm.transform(u), dtype=torch.float32)

    # --- public ---------------------------------------------------------------------------
    @torch.no_grad()
    def identify(self, x_hist: np.ndarray, u_hist: np.ndarray, d_shift: np.ndarray | None = None) -> Identified:
        """Identify from ``x_hist (B, N, dx)``, ``u_hist (B, N, du)`` raw (N = 30).

        ``d_shift (B, E)``: added to the posterior mean of the embedding before it becomes the
        latent system (``d_mean`` in the result is the moved one); for models with an embedding
        only (see :mod:`vcnode.mpc.pendulum.embedding_shift`)."""
        x = self._x(x_hist, "x_hist", 3)
        u = self._u(u_hist, "u_hist", x.shape[0])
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
        u_min = torch.as_tensor(self.u_norm.min, dtype=torch.float32)
        u_scale = torch.as_tensor(self.u_norm.scale, dtype=torch.float32)
        b_raw = ident.B_d / u_scale
        o_raw = ident.o_d - (b_raw * u_min).sum(-1)
        return Identified(
            A_d=ident.A_d.numpy(), B_d=b_raw.numpy(), o_d=o_raw.numpy(),
            eigenvalues=ident.eigenvalues.numpy().astype(np.complex64),
            d_mean=ident.d_mean.numpy(), d_std=torch.exp(0.5 * ident.d_logvar).numpy(),
        )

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
        generator = torch.Generator().manual_seed(int(seed))
        out = self.model.predict(
            x, self._u(u_hist, "u_hist", batch), x0_n, self._u(u_future, "u_future", batch),
            samples=samples, solver=solver, generator=generator,
        )
        return self.x_norm.inverse(out.numpy().astype(np.float64)).astype(np.float32)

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
