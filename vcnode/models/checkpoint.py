"""Checkpoints without pickle: ``weights.safetensors`` + ``config.json`` + ``card.json``.

Layout of a checkpoint directory:

- ``weights.safetensors``: the model's ``state_dict`` (``safetensors.torch``), float tensors only.
- ``config.json``: ``{"format": "vcnode-checkpoint", "format_version": 1, "model_kind": ...,
  "model_config": {...}, "normalizer": {...}, "system": ..., "dt": ..., "weights_sha256": ...,
  "config_sha256": ...}``. ``model_config`` is the model's config dataclass (it rebuilds the
  architecture); ``normalizer`` is ``{"x": MinMaxNormalizer.to_dict(), "u": MinMaxNormalizer.to_dict()}``
  for observations and actions (``"u"`` may be omitted when ``action_dim`` is 0).
  ``weights_sha256`` is the SHA-256 of the weights file; ``config_sha256`` the SHA-256 of the
  canonical JSON of every other key (:func:`config_digest`), so it covers the weights too.
  Checkpoints written before ``config_sha256`` existed load on the weights digest alone;
  :func:`migrate_checkpoint` adds it.
- ``card.json``: a free-form model card (commands, data config, seed, training time, metrics).

``load_checkpoint`` raises ``CheckpointError`` (one readable message, no library traceback) for
missing files, corrupt JSON or weights, unknown kinds or versions, weights that do not fit
the architecture (missing/unexpected keys, shape mismatches), a digest that does not match,
and any ``config.json`` that does not describe a model completely: every number finite, ``dt``
positive and equal to the model's and its system's, sizes whole numbers within
:data:`MAX_SIZE`, the system (if named) one of ``vcnode.systems`` with the model's observation
and action sizes. JSON files nest at most :data:`MAX_JSON_DEPTH` levels and are at most
:data:`MAX_JSON_BYTES` long.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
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
#: JSON files of a checkpoint nest at most this deep and are at most this long (bytes)
MAX_JSON_DEPTH = 32
MAX_JSON_BYTES = 16 * 2**20
#: largest size (width, depth, length) a model_config may ask for: a crafted one cannot make
#: the loader allocate gigabytes before the weights are compared
MAX_SIZE = 4096
_DIGEST_KEYS = ("config_sha256",)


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
    config["config_sha256"] = config_digest(config)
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


def config_digest(config: dict[str, Any]) -> str:
    """SHA-256 of ``config`` without its ``config_sha256``, as canonical JSON (sorted keys, no
    spaces, ASCII); it includes ``weights_sha256`` and so covers the weights."""
    body = {k: v for k, v in config.items() if k not in _DIGEST_KEYS}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def _depth(value: Any) -> int:
    """How deep ``value`` nests (a scalar: 0, ``[1]``: 1), without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            item = list(item.values())
        if isinstance(item, list):
            deepest = max(deepest, depth + 1)
            if depth + 1 > MAX_JSON_DEPTH:
                return depth + 1
            stack.extend((child, depth + 1) for child in item if isinstance(child, (list, dict)))
    return deepest


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not a finite number")


def _read_json(path: Path, finite: bool = False) -> dict[str, Any]:
    """A JSON object from ``path``; bounded in size and depth; ``finite``: NaN/Infinity refused."""
    if not path.is_file():
        raise CheckpointError(f"{path}: file missing")
    try:
        size = path.stat().st_size
        if size > MAX_JSON_BYTES:
            raise CheckpointError(f"{path}: {size} bytes, more than the {MAX_JSON_BYTES} a checkpoint file may have")
        text = path.read_text()
        data = json.loads(text, parse_constant=_refuse_constant) if finite else json.loads(text)
    except RecursionError:
        raise CheckpointError(f"{path}: JSON nested deeper than {MAX_JSON_DEPTH} levels") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError is a ValueError
        raise CheckpointError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(data).__name__}")
    if _depth(data) > MAX_JSON_DEPTH:
        raise CheckpointError(f"{path}: JSON nested deeper than {MAX_JSON_DEPTH} levels")
    return data


def _non_finite(value: Any, where: str = "") -> str | None:
    """The path of the first non-finite number (or huge integer) in ``value``, if any."""
    stack = [(value, where)]
    while stack:
        item, at = stack.pop()
        if isinstance(item, float) and not math.isfinite(item):
            return at or "value"
        if isinstance(item, int) and not isinstance(item, bool) and abs(item) > 2**53:
            return at or "value"
        if isinstance(item, dict):
            stack.extend((v, f"{at}.{k}" if at else str(k)) for k, v in item.items())
        elif isinstance(item, list):
            stack.extend((v, f"{at}[{i}]") for i, v in enumerate(item))
    return None


def _q(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to ``limit`` characters (a crafted file may hold megabytes)."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "…"


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def validate_config(config: dict[str, Any], where: str = CONFIG) -> None:
    """Check a ``config.json`` completely (see the module docstring); ``CheckpointError`` naming
    the key otherwise. The weights are checked against the rebuilt model by :func:`load_checkpoint`."""
    def bad(message: str) -> CheckpointError:
        return CheckpointError(f"{where}: {message}")

    if config.get("format") != FORMAT:
        raise bad(f"not a vcnode checkpoint (format={_q(config.get('format'))})")
    if config.get("format_version") != FORMAT_VERSION:
        raise bad(f"format_version {_q(config.get('format_version'))} unsupported (expected {FORMAT_VERSION})")
    for key in ("model_kind", "model_config", "normalizer", "dt"):
        if key not in config:
            raise bad(f"missing key {key!r}")
    kind = config["model_kind"]
    if not isinstance(kind, str) or kind not in MODEL_KINDS:
        raise bad(f"unknown model kind {_q(kind)} (known: {sorted(MODEL_KINDS)})")
    if not isinstance(config["model_config"], dict) or not isinstance(config["normalizer"], dict):
        raise bad("model_config and normalizer must be JSON objects")
    at = _non_finite(config)
    if at is not None:
        raise bad(f"{at} must be a finite number")
    dt = config["dt"]
    if not _number(dt) or dt <= 0:
        raise bad(f"dt must be a positive number of seconds, got {_q(dt)}")
    for name in ("weights_sha256", "config_sha256"):
        value = config.get(name)
        if value is not None and not (isinstance(value, str) and len(value) == 64):
            raise bad(f"{name} must be a SHA-256 hex digest")
    if config.get("config_sha256") is not None and config.get("weights_sha256") is None:
        raise bad("config_sha256 is given but weights_sha256 is missing")
    model_config = config["model_config"]
    config_cls, _ = MODEL_KINDS[kind]
    for f in dataclasses.fields(config_cls):
        if f.name not in model_config:
            continue
        value = model_config[f.name]
        kind_name = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        if kind_name == "int":
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SIZE:
                raise bad(f"model_config.{f.name} must be a whole number in 0–{MAX_SIZE}, got {_q(value)}")
        elif kind_name == "float" and not _number(value):
            raise bad(f"model_config.{f.name} must be a finite number, got {_q(value)}")
        elif kind_name == "bool" and not isinstance(value, bool):
            raise bad(f"model_config.{f.name} must be true or false, got {_q(value)}")
    for name in ("obs_dim", "latent_dim", "embed_dim", "hidden", "lstm_hidden", "context_len", "horizon"):
        value = model_config.get(name)
        if isinstance(value, int) and value < 1:
            raise bad(f"model_config.{name} must be at least 1, got {value}")
    model_dt = model_config.get("dt")
    if model_dt is not None and (not _number(model_dt) or abs(float(model_dt) - float(dt)) > 1e-9 * max(1.0, dt)):
        raise bad(f"dt {dt} differs from model_config.dt {_q(model_dt)}")
    system = config.get("system")
    if system is not None:
        from vcnode.systems import SYSTEM_NAMES, get_system

        if not isinstance(system, str) or system not in SYSTEM_NAMES:
            raise bad(f"unknown system {_q(system)} (known: {', '.join(SYSTEM_NAMES)})")
        spec = get_system(system)
        sizes = (model_config.get("obs_dim"), model_config.get("action_dim"))
        if sizes != (spec.obs_dim, spec.action_dim):
            raise bad(f"system {system!r} has {spec.obs_dim} observations and {spec.action_dim} actions; "
                      f"the model has {sizes[0]} and {sizes[1]}")
        if abs(float(spec.dt) - float(dt)) > 1e-9 * max(1.0, dt):
            raise bad(f"system {system!r} steps dt = {spec.dt:g} s; the checkpoint says {dt:g} s")


def migrate_checkpoint(directory: str | Path) -> bool:
    """Add ``config_sha256`` to a checkpoint written without it (after loading it fully, so
    only a valid checkpoint is re-hashed); True if ``config.json`` was rewritten."""
    directory = Path(directory)
    load_checkpoint(directory)
    config = _read_json(directory / CONFIG, finite=True)
    if config.get("config_sha256") is not None:
        return False
    if config.get("weights_sha256") is None:
        config["weights_sha256"] = _sha256(directory / WEIGHTS)
    config["config_sha256"] = config_digest(config)
    _write_text(directory / CONFIG, json.dumps(config, indent=2, allow_nan=False))
    return True


def load_checkpoint(directory: str | Path) -> Loaded:
    """Rebuild the model saved in ``directory``; raises ``CheckpointError`` on any bad file."""
    directory = Path(directory)
    if not directory.is_dir():
        raise CheckpointError(f"{directory}: checkpoint directory not found")
    config = _read_json(directory / CONFIG, finite=True)
    card = _read_json(directory / CARD)
    recorded = config.get("config_sha256")
    if recorded is not None:
        try:
            actual = config_digest(config)
        except (TypeError, ValueError):
            actual = None
        if actual != recorded:
            raise CheckpointError(f"{directory / CONFIG}: changed after it was written "
                                  "(config_sha256 differs from the content)")
    validate_config(config, str(directory / CONFIG))
    if (directory / "embedding_calibration.json").is_file():
        _read_json(directory / "embedding_calibration.json")  # bounded size and depth before it is parsed for use
    kind = config["model_kind"]
    config_cls, model_cls = MODEL_KINDS[kind]
    try:
        model = model_cls(config_cls.from_dict(config["model_config"]))
    except (TypeError, ValueError, RuntimeError, MemoryError) as exc:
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
