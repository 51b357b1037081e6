"""An inference copy of a trained :class:`~vcnode.models.layers.MLP` in numpy.

At the batch sizes of one control step (one state, or the 24 latents of a plan) an MLP call
costs far more in torch's per-operation dispatch than in arithmetic, and the controller makes
several per step; the same float32 weights applied with numpy do the same arithmetic without
it. The results equal torch's to float32 rounding (summation order differs), which
:func:`numpy_copy` checks on probe inputs before it hands a copy out.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from vcnode.models.layers import MLP, StateInclusiveEncoder


class NumpyMLP:
    """``y = W_L relu(… relu(W_1 x + b_1) …) + b_L`` on float32 arrays; weights copied from an MLP."""

    def __init__(self, mlp: MLP) -> None:
        linears = [m for m in mlp if isinstance(m, nn.Linear)]
        #: (in, out) float32 per layer, transposed once so a call is ``x @ W + b``
        self.weights_t = [np.ascontiguousarray(m.weight.detach().cpu().numpy().T, dtype=np.float32) for m in linears]
        self.weights = [np.ascontiguousarray(w.T) for w in self.weights_t]
        self.biases = [m.bias.detach().cpu().numpy().astype(np.float32) for m in linears]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """``x (M, in)`` float32 -> ``(M, out)``."""
        h = x
        for w, b in zip(self.weights_t[:-1], self.biases[:-1]):
            h = h @ w
            h += b
            np.maximum(h, 0.0, out=h)
        h = h @ self.weights_t[-1]
        h += self.biases[-1]
        return h

    def value_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(M, out)`` and ``∂out/∂x (M, out, in)`` at ``x (M, in)``: the reverse product of
        the weights and the ReLU masks (ReLU'(0) = 0), as :meth:`MLP.value_and_jacobian`."""
        masks, h = [], x
        for w, b in zip(self.weights_t[:-1], self.biases[:-1]):
            pre = h @ w + b
            masks.append(pre > 0)
            h = np.maximum(pre, 0.0)
        y = h @ self.weights_t[-1] + self.biases[-1]
        M, out = len(x), y.shape[1]
        jac = np.broadcast_to(self.weights[-1], (M, *self.weights[-1].shape))
        for w, mask in zip(reversed(self.weights[:-1]), reversed(masks)):
            jac = ((jac * mask[:, None, :]).reshape(M * out, -1) @ w).reshape(M, out, -1)
        return y, jac


class NumpyStateInclusive(NumpyMLP):
    """A :class:`~vcnode.models.layers.StateInclusiveEncoder`: ``[x, ψ(x)]`` with ψ the copied MLP."""

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.concatenate([x, super().__call__(x)], axis=-1)

    def value_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        psi, jac = super().value_and_jacobian(x)
        eye = np.broadcast_to(np.eye(x.shape[1], dtype=jac.dtype), (len(x), x.shape[1], x.shape[1]))
        return np.concatenate([x, psi], axis=-1), np.concatenate([eye, jac], axis=1)


def copy_mlp(mlp: MLP) -> NumpyMLP:
    """The numpy copy of an :class:`MLP`, state-inclusive encoders included (no check)."""
    return NumpyStateInclusive(mlp) if isinstance(mlp, StateInclusiveEncoder) else NumpyMLP(mlp)


def numpy_copy(mlp: object, of=None, seed: int = 0, rtol: float = 1e-4) -> NumpyMLP | None:
    """A :class:`NumpyMLP` of ``mlp`` if it is an :class:`MLP` whose copy reproduces ``of``
    (a torch function, default ``mlp`` itself, e.g. a model's ``decode``) on 64 seeded probe
    inputs (standard normal) to ``rtol`` of the outputs' scale, else None."""
    if not isinstance(mlp, MLP):
        return None
    copy = copy_mlp(mlp)
    probe = np.random.default_rng(seed).standard_normal((64, mlp.in_dim)).astype(np.float32)
    with torch.no_grad():
        out = (mlp if of is None else of)(torch.as_tensor(probe))
    ref = out.numpy() if isinstance(out, torch.Tensor) else None
    if ref is None or ref.shape != (64, getattr(mlp, "latent_dim", mlp.out_dim)):
        return None
    ok = np.allclose(copy(probe), ref, rtol=rtol, atol=rtol * float(np.abs(ref).max() + 1e-12))
    return copy if ok else None


__all__ = ["NumpyMLP", "NumpyStateInclusive", "copy_mlp", "numpy_copy"]
