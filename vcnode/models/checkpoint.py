"""Checkpoints without pickle: ``weights.safetensors`` + ``config.json`` + ``card.json``.

Layout of a checkpoint directory:

- ``weights.safetensors``: the model's ``state_dict`` (``safetensors.torch``), float tensors only.
- ``config.json``: ``{"format": "vcnode-checkpoint", "format_version": 1, "model_kind": ...,
  "model_config": {...}, "normalizer": {...}, "system": ..., "dt": ..., "weights_sha256": ...}``. ``model_config`` is the
  model's config dataclass (it rebuilds the architecture); ``normalizer`` is
  ``{"x": MinMaxNormalizer.to_dict(), "u": MinMaxNormalizer.to_dict()}`` for observations and
  actions (``"u"`` may be omitted when ``action_dim`` is 0).
- ``card.json``: a free-form model card (commands, data config, seed, training time, metrics).

``load_checkpoint`` raises ``CheckpointError`` (one readable message, no library traceback) for
missing files, corrupt JSON or weights, unknown kinds or versions, and weights that do not fit
the architecture (missing/unexpected keys, shape mismatches).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from vcnode.data.normalize import MinMaxNormalizer
from vcnode.models.base import Model
from vcnode.models.embedding_calibration import CalibrationError, EmbeddingCalibration, read_calibration
from vcnode.models.registry import MODEL_KINDS, kind_of

FORMAT = "vcnode-checkpoint"
FORMAT_VERSION = 1
WEIGHTS = "weights.safetensors"
CONFIG = "config.json"
CARD = "card.json"


class CheckpointError(Exception):
    """A checkpoint cannot be written or read; the message says which file and why."""


@dataclass
class Loaded:
    """A loaded checkpoint: the model (eval mode, float32) and what was saved beside it."""

    model: Model
    config: dict[str, Any]
    """the whole ``config.json`` (``model_kind``, ``model_config``, ``normalizer``, ``system``, ``dt``)"""
    normalizer: dict[str, Any]
    """``MinMaxNormalizer.to_dict()`` as saved"""
    card: dict[str, Any]
    embedding_calibration: EmbeddingCalibration | None = None
    """``embedding_calibration.json`` beside the weights, if any (:mod:`vcnode.models.embedding_calibration`)"""

    @property
    def kind(self) -> str:
        return str(self.config["model_kind"])

    @property
    def system(self) -> str | None:
        return self.config.get("system")

    @property
    def dt(self) -> float:
        return float(self.config["dt"])


def _normalizer_dict(normalizer: Any) -> dict[str, Any]:
    if not isinstance(normalizer, dict):
        raise CheckpointError(
            f'normalizer must be {{"x": MinMaxNormalizer(.to_dict()), "u": ...}}, got {type(normalizer).__name__}'
        )
    return {k: (v.to_dict() if hasattr(v, "to_dict") else v) for k, v in normalizer.items()}


def normalizers_from_dict(data: dict, obs_dim: int, action_dim: int) -> tuple[MinMaxNormalizer, MinMaxNormalizer]:
    """Parse a checkpoint's ``{"x": ..., "u": ...}``; ``CheckpointError`` if it does not fit."""
    if not isinstance(data, dict) or "x" not in data:
        raise CheckpointError('normalizer must be {"x": MinMaxNormalizer.to_dict(), "u": ...}')
    try:
        x_norm = MinMaxNormalizer.from_dict(data["x"])
        u_norm = MinMaxNormalizer.from_dict(data["u"]) if "u" in data else MinMaxNormalizer([], [])
    except ValueError as exc:
        raise CheckpointError(f"bad normalizer: {exc}") from None
    if x_norm.dim != obs_dim or u_norm.dim != action_dim:
        raise CheckpointError(
            f"normalizer has {x_norm.dim} observation / {u_norm.dim} action features; "
            f"the model expects {obs_dim} / {action_dim}"
        )
    return x_norm, u_norm


def save_checkpoint(
    directory: str | Path,
    model: Model,
    normalizer: Any,
    card: dict[str, Any],
    *,
    system: str | None = None,
) -> Path:
    """Write ``model`` to ``directory`` (created if needed). Returns the directory.

    ``normalizer``: ``{"x": MinMaxNormalizer, "u": MinMaxNormalizer}`` (objects or their
    ``to_dict()``), checked against the model's obs/action dims; ``card``: JSON-safe dict. ``system`` (e.g. ``"pendulum"``) defaults to ``card["system"]`` when present.
    ``dt`` is the model config's ``dt``.
    """
    directory = Path(directory)
    kind = kind_of(model)
    model_config = model.config.to_dict()
    normalizer = _normalizer_dict(normalizer)
    normalizers_from_dict(normalizer, int(model.config.obs_dim), int(model.config.action_dim))
    config = dict(
        format=FORMAT,
        format_version=FORMAT_VERSION,
        model_kind=kind,
        model_config=model_config,
        normalizer=normalizer,
        system=system if system is not None else card.get("system"),
        dt=float(model_config.get("dt", card.get("dt", 0.0))),
    )
    try:
        config_text = json.dumps(config, indent=2, allow_nan=False)
        card_text = json.dumps(card, indent=2, default=str)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"config or card is not JSON-serialisable: {exc}") from None
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().to("cpu").contiguous().clone() for k, v in model.state_dict().items()}
    # each file is written beside its target and renamed over it, so a crash never leaves half a file
    tmp_weights = directory / (WEIGHTS + ".tmp")
    save_file(tensors, str(tmp_weights), metadata={"format": FORMAT, "model_kind": kind})
    config["weights_sha256"] = _sha256(tmp_weights)
    os.replace(tmp_weights, directory / WEIGHTS)
    _write_text(directory / CONFIG, json.dumps(config, indent=2, allow_nan=False))
    _write_text(directory / CARD, card_text)
    return directory


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise CheckpointError(f"{path}: file missing")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def load_checkpoint(directory: str | Path) -> Loaded:
    """Rebuild the model saved in ``directory``; raises ``CheckpointError`` on any bad file."""
    directory = Path(directory)
    if not directory.is_dir():
        raise CheckpointError(f"{directory}: checkpoint directory not found")
    config = _read_json(directory / CONFIG)
    card = _read_json(directory / CARD)
    if config.get("format") != FORMAT:
        raise CheckpointError(f"{directory / CONFIG}: not a vcnode checkpoint (format={config.get('format')!r})")
    if config.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{directory / CONFIG}: format_version {config.get('format_version')!r} unsupported (expected {FORMAT_VERSION})"
        )
    for key in ("model_kind", "model_config", "normalizer", "dt"):
        if key not in config:
            raise CheckpointError(f"{directory / CONFIG}: missing key {key!r}")
    kind = config["model_kind"]
    if kind not in MODEL_KINDS:
        raise CheckpointError(f"{directory / CONFIG}: unknown model kind {kind!r} (known: {sorted(MODEL_KINDS)})")
    config_cls, model_cls = MODEL_KINDS[kind]
    try:
        model = model_cls(config_cls.from_dict(config["model_config"]))
    except (TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{directory / CONFIG}: bad model_config for {kind!r}: {exc}") from None

    weights_path = directory / WEIGHTS
    if not weights_path.is_file():
        raise CheckpointError(f"{weights_path}: file missing")
    digest = config.get("weights_sha256")
    if digest is not None and _sha256(weights_path) != digest:
        raise CheckpointError(f"{weights_path}: corrupt (SHA-256 differs from the one in config.json)")
    try:
        tensors = load_file(str(weights_path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{weights_path}: corrupt or unreadable safetensors file ({exc})") from None
    _check_state(model, tensors, weights_path)
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"{weights_path}: weights do not load into {kind!r}: {exc}") from None
    try:
        normalizers_from_dict(config["normalizer"], int(model.config.obs_dim), int(model.config.action_dim))
    except CheckpointError as exc:
        raise CheckpointError(f"{directory / CONFIG}: {exc}") from None
    model.float().eval()
    calibration = None
    embed_dim = getattr(model.config, "embed_dim", 0)
    if embed_dim:
        try:
            calibration = read_calibration(directory, int(embed_dim))
        except CalibrationError as exc:
            raise CheckpointError(str(exc)) from None
    return Loaded(model=model, config=config, normalizer=config["normalizer"], card=card,
                  embedding_calibration=calibration)


def _check_state(model: Model, tensors: dict[str, torch.Tensor], path: Path) -> None:
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    wrong = [
        f"{k}: saved {tuple(tensors[k].shape)} vs model {tuple(v.shape)}"
        for k, v in expected.items()
        if k in tensors and tensors[k].shape != v.shape
    ]
    problems = []
    if missing:
        problems.append(f"missing keys {_short(missing)}")
    if unexpected:
        problems.append(f"unexpected keys {_short(unexpected)}")
    if wrong:
        problems.append(f"shape mismatch {_short(wrong)}")
    if problems:
        raise CheckpointError(
            f"{path}: weights do not fit the architecture in config.json ({'; '.join(problems)}); "
            "was it saved from another model or config?"
        )


def _short(items: list[str], n: int = 5) -> str:
    more = f" … and {len(items) - n} more" if len(items) > n else ""
    return "[" + ", ".join(items[:n]) + "]" + more
