"""Where a model's dynamics embedding sits when the pendulum is held and when it swings.

``embedding_calibration.json`` beside a checkpoint's weights (optional) holds two mean
posterior embeddings, each ``(E,)`` with E the model's ``embed_dim``:

- ``held``: the mean of ``d_mean`` over context windows after which the pendulum is near
  upright (the observation that follows the window, cos θ above ``max_cos``);
- ``away``: the mean over the other windows;

and ``max_cos`` itself and ``provenance`` (how they were measured: command, seed, instances,
window counts). :mod:`vcnode.evaluate.embedding_calibration` measures them;
:mod:`vcnode.mpc.pendulum.embedding_shift` uses ``direction = held - away``. The file is plain JSON (no pickle); a malformed or foreign one
raises :class:`vcnode.models.checkpoint.CheckpointError` naming the file and the problem.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: the file's name inside a checkpoint directory
CALIBRATION = "embedding_calibration.json"
FORMAT = "vcnode-embedding-calibration"


class CalibrationError(ValueError):
    """An embedding calibration file cannot be read; the message names the file and why."""


@dataclass(frozen=True)
class EmbeddingCalibration:
    """Mean posterior embeddings ``held (E,)`` and ``away (E,)`` (see the module docstring)."""

    held: np.ndarray
    away: np.ndarray
    max_cos: float
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def direction(self) -> np.ndarray:
        """``held - away`` (E,), float32: the way the embedding moves from a swing to a hold."""
        return (np.asarray(self.held, np.float32) - np.asarray(self.away, np.float32)).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "held": [float(v) for v in self.held], "away": [float(v) for v in self.away],
                "max_cos": float(self.max_cos), "provenance": self.provenance}


def write_calibration(directory: str | Path, calibration: EmbeddingCalibration) -> Path:
    """Write ``calibration`` to ``directory/embedding_calibration.json``; returns the path."""
    path = Path(directory) / CALIBRATION
    path.write_text(json.dumps(calibration.to_dict(), indent=2) + "\n")
    return path


def read_calibration(directory: str | Path, embed_dim: int) -> EmbeddingCalibration | None:
    """The calibration in ``directory`` for a model whose embedding has ``embed_dim`` numbers,
    or None when the directory has none; :class:`CalibrationError` when the file is malformed,
    not a calibration, or of another embedding size."""
    path = Path(directory) / CALIBRATION
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CalibrationError(f"{path}: not an embedding calibration (expected format {FORMAT!r})")
    vectors = {}
    for key in ("held", "away"):
        value = data.get(key)
        if (not isinstance(value, list) or len(value) != embed_dim
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
            raise CalibrationError(f"{path}: {key!r} must be a list of {embed_dim} finite numbers (the model's embed_dim)")
        vectors[key] = np.asarray(value, dtype=np.float32)
    max_cos = data.get("max_cos")
    if not isinstance(max_cos, (int, float)) or isinstance(max_cos, bool) or not -1.0 <= max_cos <= 1.0:
        raise CalibrationError(f"{path}: 'max_cos' must be a number in [-1, 1], got {max_cos!r}")
    provenance = data.get("provenance", {})
    if not isinstance(provenance, dict):
        raise CalibrationError(f"{path}: 'provenance' must be an object")
    return EmbeddingCalibration(vectors["held"], vectors["away"], float(max_cos), provenance)


__all__ = ["CALIBRATION", "CalibrationError", "EmbeddingCalibration", "read_calibration", "write_calibration"]
