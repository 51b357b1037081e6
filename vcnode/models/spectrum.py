"""What an identified latent system says about oscillation: the eigenvalues of posterior draws
of the embedding, and the frequency of the eigen-mode that moves the observed state most.

Used by the explorer and its recordings; both work on any :class:`~vcnode.models.predictor.Predictor`
whose model has a ``system(d)`` head (VCNODETI), raw units.
"""

from __future__ import annotations

import numpy as np
import torch

from vcnode.models.base import sample_embedding
from vcnode.models.latent import eigenvalues as latent_eigenvalues
from vcnode.models.latent import zoh_discretise
from vcnode.models.predictor import Predictor

#: eigenvalues with |Im λ| below this count as real (no oscillation)
OSCILLATION_TOL = 1e-4


def posterior_eigenvalues(
    predictor: Predictor, d_mean: np.ndarray, d_std: np.ndarray, samples: int, seed: int
) -> np.ndarray:
    """Eigenvalues of A_d for ``samples`` posterior draws of the embedding, (K, nz) complex.

    Draws with :func:`vcnode.models.base.sample_embedding` and a generator seeded like
    :meth:`Predictor.predict`, so draw k here is draw k of the predicted samples.
    ``d_mean, d_std (E,)``. Models without a ``system(d)`` head give an empty (0, nz) array.
    """
    model = predictor.model
    if samples <= 0 or not hasattr(model, "system"):
        return np.zeros((0, predictor.latent_dim), dtype=np.complex128)
    mean = torch.as_tensor(np.asarray(d_mean, dtype=np.float32)[None])
    logvar = torch.as_tensor(2.0 * np.log(np.maximum(np.asarray(d_std, dtype=np.float64), 1e-30)), dtype=torch.float32)[None]
    generator = torch.Generator().manual_seed(int(seed))
    with torch.no_grad():
        d = sample_embedding(mean, logvar, samples, generator)  # (K, 1, E)
        disc = zoh_discretise(model.system(d).flatten_samples())
        lam = latent_eigenvalues(disc.A_d)
    return lam.numpy().astype(np.complex128)


def dominant_frequency(
    predictor: Predictor, A_d: np.ndarray, window_obs: np.ndarray, dt: float
) -> tuple[float | None, complex | None, np.ndarray]:
    """The identified frequency: the oscillatory eigen-mode that moves the rod most.

    Definition. Let ``A_d = V diag(λ) V⁻¹`` and ``z_t = enc(x_t)`` the encoded window
    (t = 0..29, the states the model saw). Mode i's coordinate is ``c_{i,t} = (V⁻¹ (z_t - z̄))_i``
    with ``z̄`` the window mean; its effect on the rod's position is the decoder's
    sensitivity along its eigenvector, ``‖J_pos v_i‖`` with ``J_pos`` the (cos θ, sin θ) rows of
    ``∂x/∂z`` at ``z̄``. Its amplitude is ``a_i = rms_t |c_{i,t}| · ‖J_pos v_i‖`` (the RMS
    displacement of (cos θ, sin θ) the mode alone would produce). Among the oscillatory
    eigenvalues (``|Im λ| > 1e-4``; they come in conjugate pairs with equal ``a_i``), the one
    with the largest ``a_i`` is ``λ*``, and the identified frequency is the angle it turns
    per step, ``ω = |arg λ*| / dt`` in rad/s (at most the Nyquist limit π/dt). Real
    eigenvalues (decay/growth without rotation) carry no frequency; if every eigenvalue is
    real the frequency is ``None``.

    Returns ``(ω or None, λ* or None, a (nz,))``.
    """
    A = np.asarray(A_d, dtype=np.float64)
    lam, V = np.linalg.eig(A)
    z = predictor.encode(np.asarray(window_obs, dtype=np.float64)).astype(np.float64)  # (T, nz)
    z_bar = z.mean(axis=0)
    try:
        coords = np.linalg.solve(V, (z - z_bar).T)  # (nz, T) complex
    except np.linalg.LinAlgError:
        coords = np.linalg.lstsq(V, (z - z_bar).T, rcond=None)[0]
    jac = predictor.decoder_jacobian(z_bar.astype(np.float32)).astype(np.float64)[:2]  # (2, nz)
    gain = np.linalg.norm(jac @ V, axis=0)  # (nz,)
    amplitude = np.sqrt(np.mean(np.abs(coords) ** 2, axis=1)) * gain
    oscillatory = np.abs(lam.imag) > OSCILLATION_TOL
    # Report the amplitudes in the order of the model's eigenvalues (|λ| descending).
    order = np.argsort(-np.abs(lam), kind="stable")
    if not np.any(oscillatory):
        return None, None, amplitude[order]
    best = int(np.argmax(np.where(oscillatory, amplitude, -np.inf)))
    lam_star = complex(lam[best].real, abs(lam[best].imag))
    return float(abs(np.angle(lam_star)) / dt), lam_star, amplitude[order]


__all__ = ["OSCILLATION_TOL", "dominant_frequency", "posterior_eigenvalues"]
