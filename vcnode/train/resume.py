"""Resumable training state without pickle: optimizer tensors in safetensors, the rest in JSON.

Files written beside a ``last/`` checkpoint (``vcnode.models.checkpoint``):

- ``optimizer.safetensors``: every tensor of ``optimizer.state_dict()["state"]`` under the key
  ``state.<param index>.<name>`` (Adam: ``step``, ``exp_avg``, ``exp_avg_sq``), plus RNG states
  as uint8 tensors under ``rng.<name>`` (``torch.Generator.get_state()``).
- ``optimizer.json``: ``{"format": "vcnode-optimizer", "optimizer": "Adam", "param_groups": [...],
  "state_scalars": {"<param index>": {name: value}}}`` (non-tensor entries, JSON-safe).
- ``train_state.json``: the :class:`TrainState` (step, epoch, elapsed time, best metric,
  history), the ``TrainConfig`` and the data files, so ``--resume`` can continue exactly.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

OPT_TENSORS = "optimizer.safetensors"
OPT_META = "optimizer.json"
STATE = "train_state.json"
FORMAT = "vcnode-optimizer"


class ResumeError(Exception):
    """The saved training state cannot be used; the message says which file and why."""


@dataclass
class TrainState:
    """Progress of a run: optimiser ``step``, completed ``epoch``s, ``elapsed_s`` of training wall
    time over all sessions, the best validation RMSE and its epoch, and per-epoch ``history``."""

    step: int = 0
    epoch: int = 0
    elapsed_s: float = 0.0
    best_val_rmse: float = float("inf")
    best_epoch: int = -1
    history: list[dict[str, float]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["best_val_rmse"] = None if d["best_val_rmse"] == float("inf") else d["best_val_rmse"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainState":
        d = dict(d)
        if d.get("best_val_rmse") is None:
            d["best_val_rmse"] = float("inf")
        return cls(**{k: d[k] for k in ("step", "epoch", "elapsed_s", "best_val_rmse", "best_epoch", "history") if k in d})


def _jsonable(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, torch.Tensor):
        return value.item() if value.numel() == 1 else value.tolist()
    return value


def save_training_state(directory: str | Path, optimizer: torch.optim.Optimizer, state: TrainState,
                        extra: dict[str, Any], rng: dict[str, torch.Generator]) -> None:
    """Write the three files of the module docstring into ``directory`` (which must exist).
    ``extra`` (train config, data paths) is stored in ``train_state.json`` beside ``state``."""
    directory = Path(directory)
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, entries in sd["state"].items():
        for name, value in entries.items():
            if isinstance(value, torch.Tensor):
                tensors[f"state.{pid}.{name}"] = value.detach().cpu().contiguous().clone()
            else:
                scalars.setdefault(str(pid), {})[name] = _jsonable(value)
    for name, gen in rng.items():
        tensors[f"rng.{name}"] = gen.get_state().clone()
    save_file(tensors, str(directory / OPT_TENSORS), metadata={"format": FORMAT})
    meta = dict(format=FORMAT, optimizer=type(optimizer).__name__,
                param_groups=_jsonable(sd["param_groups"]), state_scalars=scalars)
    (directory / OPT_META).write_text(json.dumps(meta, indent=2, allow_nan=False))
    (directory / STATE).write_text(json.dumps(dict(state=state.to_dict(), **extra), indent=2, default=str))


def read_train_state(directory: str | Path) -> dict[str, Any]:
    """``train_state.json`` of ``directory`` as a dict; ``ResumeError`` if missing or bad."""
    path = Path(directory) / STATE
    if not path.is_file():
        raise ResumeError(f"{path}: not found; nothing to resume (train without --resume first)")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ResumeError(f"{path}: unreadable ({exc})") from None
    if not isinstance(data, dict) or "state" not in data or "train_config" not in data:
        raise ResumeError(f"{path}: not a vcnode training state")
    return data


def load_training_state(directory: str | Path, optimizer: torch.optim.Optimizer,
                        rng: dict[str, torch.Generator]) -> None:
    """Restore ``optimizer`` (built on the same parameters) and the RNGs in ``rng`` from the files
    of ``directory``; ``ResumeError`` if they are missing, corrupt or do not fit."""
    directory = Path(directory)
    try:
        meta = json.loads((directory / OPT_META).read_text())
        tensors = load_file(str(directory / OPT_TENSORS))
    except (OSError, json.JSONDecodeError, SafetensorError, ValueError) as exc:
        raise ResumeError(f"{directory}: optimizer state unreadable ({exc})") from None
    if meta.get("format") != FORMAT or meta.get("optimizer") != type(optimizer).__name__:
        raise ResumeError(f"{directory / OPT_META}: not a {type(optimizer).__name__} state of this format")
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("state."):
            _, pid, name = key.split(".", 2)
            state.setdefault(int(pid), {})[name] = value
    for pid, entries in meta.get("state_scalars", {}).items():
        state.setdefault(int(pid), {}).update(entries)
    try:
        optimizer.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
    except (ValueError, KeyError, RuntimeError) as exc:
        raise ResumeError(f"{directory}: optimizer state does not fit the model ({exc})") from None
    for name, gen in rng.items():
        if f"rng.{name}" in tensors:
            gen.set_state(tensors[f"rng.{name}"])


__all__ = ["ResumeError", "TrainState", "load_training_state", "read_train_state", "save_training_state"]
