"""Per-feature min-max normalisation to [0, 1] with saved, invertible statistics.

``transform(v) = (v - min) / scale`` and ``inverse(y) = y · scale + min`` where
``scale = max - min``, or 1 for a feature whose range is below ``eps`` (a constant
feature maps to 0 instead of dividing by zero). Works on any array whose last axis is
the feature axis, numpy or torch (the arithmetic broadcasts; for torch the statistics are
moved to the input's dtype and device).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

EPS = 1e-8


@dataclass
class MinMaxNormalizer:
    """Statistics of D features: ``min (D,)`` and ``max (D,)`` in raw units."""

    min: np.ndarray
    max: np.ndarray
    eps: float = EPS

    def __post_init__(self) -> None:
        self.min = np.asarray(self.min, dtype=np.float64).reshape(-1)
        self.max = np.asarray(self.max, dtype=np.float64).reshape(-1)
        if self.min.shape != self.max.shape:
            raise ValueError(f"min {self.min.shape} and max {self.max.shape} differ in shape")
        if not (np.all(np.isfinite(self.min)) and np.all(np.isfinite(self.max))):
            raise ValueError("normaliser statistics must be finite")
        if np.any(self.max < self.min):
            raise ValueError("normaliser needs max >= min for every feature")

    @classmethod
    def fit(cls, data: np.ndarray, eps: float = EPS) -> "MinMaxNormalizer":
        """Statistics of ``data (..., D)`` over every axis but the last."""
        data = np.asarray(data, dtype=np.float64)
        flat = data.reshape(-1, data.shape[-1])
        if flat.shape[0] == 0:
            raise ValueError("cannot fit a normaliser on no data")
        return cls(flat.min(axis=0), flat.max(axis=0), eps)

    @classmethod
    def from_bounds(cls, low, high) -> "MinMaxNormalizer":
        """Fixed statistics, e.g. the control limits ``low (D,)``, ``high (D,)``."""
        return cls(np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64))

    @property
    def dim(self) -> int:
        return int(self.min.size)

    @property
    def scale(self) -> np.ndarray:
        """``max - min``, with 1 where the range is below ``eps``; shape (D,)."""
        r = self.max - self.min
        return np.where(r < self.eps, 1.0, r)

    def _stats(self, like):
        if isinstance(like, np.ndarray) or np.isscalar(like):
            return self.min, self.scale
        import torch  # only reached for torch tensors

        if isinstance(like, torch.Tensor):
            kw = dict(dtype=like.dtype if like.is_floating_point() else torch.float32, device=like.device)
            return torch.as_tensor(self.min, **kw), torch.as_tensor(self.scale, **kw)
        return self.min, self.scale

    def transform(self, v):
        """Raw ``v (..., D)`` to normalised units (training data in [0, 1])."""
        lo, s = self._stats(v)
        return (v - lo) / s

    def inverse(self, y):
        """Normalised ``y (..., D)`` back to raw units."""
        lo, s = self._stats(y)
        return y * s + lo

    def to_dict(self) -> dict:
        """JSON-safe statistics (plain lists of floats)."""
        return {"kind": "minmax", "min": [float(v) for v in self.min],
                "max": [float(v) for v in self.max], "eps": float(self.eps)}

    @classmethod
    def from_dict(cls, d: dict) -> "MinMaxNormalizer":
        """Rebuild from :meth:`to_dict`; ``ValueError`` with a clear message if malformed."""
        if not isinstance(d, dict) or d.get("kind", "minmax") != "minmax" or "min" not in d or "max" not in d:
            raise ValueError(f"not a min-max normaliser description: {d!r:.200}")
        eps = float(d.get("eps", EPS))
        if not math.isfinite(eps) or eps < 0:
            raise ValueError(f"normaliser eps must be a non-negative number, got {eps}")
        return cls(np.asarray(d["min"], dtype=np.float64), np.asarray(d["max"], dtype=np.float64), eps)


__all__ = ["MinMaxNormalizer"]
