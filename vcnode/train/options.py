"""The training command's options, checked once for both entry points.

``vcnode-app train`` (the typer command) and ``python -m vcnode.train`` (what ``torchrun``
starts on every rank) take the same options; :func:`build_config` turns them into a
:class:`~vcnode.train.config.TrainConfig` and :func:`check_paths` checks the run folder and the
data, both before any work, raising :class:`OptionError` (one line and the option it is about).
"""

from __future__ import annotations

import dataclasses
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vcnode.train.config import TrainConfig, default_config

#: which option a message of the training configuration is about (message word -> option)
CONFIG_OPTIONS = {"epochs": "--epochs", "steps_per_epoch": "--steps-per-epoch", "batch_size": "--batch-size",
                  "batch_parts": "--batch-parts", "threads": "--threads", "keep_every": "--keep-every",
                  "seed": "--seed", "lr": "--lr", "minutes": "--minutes", "latent_dim": "--latent-dim",
                  "param_weight": "--param-weight"}
#: peak learning rate of a fine-tune (``--init-from``) unless ``--lr`` is given
FINE_TUNE_LR = 3e-4


class OptionError(ValueError):
    """A bad option value: ``message`` and the ``option`` it is about (None: the command line)."""

    def __init__(self, message: str, option: str | None = None) -> None:
        super().__init__(message)
        self.option = option


def option_in(message: str, options: dict[str, str] = CONFIG_OPTIONS) -> str | None:
    """The option a message is about: of ``options`` (word -> option), the earliest word in it."""
    lowered = message.lower()
    found = [(lowered.find(w.lower()), -len(w), o) for w, o in options.items() if w.lower() in lowered]
    return min(found)[2] if found else None


def build_config(system: str, model: str, *, epochs: int | None = None, steps_per_epoch: int | None = None,
                 minutes: float | None = None, seed: int = 0, batch_size: int | None = None,
                 batch_parts: int | None = None, lr: float | None = None, latent_dim: int | None = None,
                 param_weight: float | None = None, context_lsq: bool | None = None, threads: int = 1,
                 state_inclusive: bool | None = None, random_context: bool = False,
                 init_from: str | None = None, keep_every: int = 0, resume: bool = False) -> TrainConfig:
    """The validated :class:`TrainConfig` of the command's options (``None``: the system's default)."""
    from vcnode.models.registry import MODEL_KINDS
    from vcnode.systems import SYSTEM_NAMES
    from vcnode.train.loop import TrainError, resolve_kind

    if system not in SYSTEM_NAMES:
        raise OptionError(f"unknown system {system!r}; choose one of {', '.join(SYSTEM_NAMES)}", "--system")
    try:
        model = resolve_kind(model)
    except TrainError as exc:
        raise OptionError(str(exc), "--model") from None
    fields = {f.name for f in dataclasses.fields(MODEL_KINDS[model][0])}
    if latent_dim is not None and "latent_dim" not in fields:
        raise OptionError(f"model {model!r} has no latent size to set; drop --latent-dim")
    overrides: dict[str, Any] = dict(epochs=epochs, steps_per_epoch=steps_per_epoch, minutes=minutes, seed=seed,
                                     batch_size=batch_size, batch_parts=batch_parts, lr=lr, threads=threads,
                                     keep_every=keep_every)
    if param_weight is not None and "param_weight" not in fields:
        raise OptionError(f"model {model!r} has no privileged-parameter term; drop --param-weight")
    if context_lsq is not None and "context_lsq" not in fields:
        raise OptionError(f"model {model!r} has no window fit to read; drop --context-lsq")
    if state_inclusive is not None and "state_inclusive" not in fields:
        raise OptionError(f"model {model!r} has no state-inclusive latent; drop --state-inclusive")
    if random_context and not getattr(MODEL_KINDS[model][1], "variable_context", False):
        raise OptionError(f"model {model!r} identifies from the full window only; drop --random-context",
                          "--random-context")
    if random_context:
        overrides["random_context"] = True
    if param_weight is not None and param_weight < 0:
        raise OptionError(f"--param-weight must be >= 0, got {param_weight}")
    model_overrides = dict(latent_dim=latent_dim, param_weight=param_weight, context_lsq=context_lsq,
                           state_inclusive=state_inclusive)
    model_overrides = {k: v for k, v in model_overrides.items() if v is not None}
    if model_overrides:
        overrides["model_overrides"] = model_overrides
    if init_from is not None:
        if resume:
            raise OptionError("--init-from starts a new run; --resume continues one: give only one of them")
        if latent_dim is not None:
            raise OptionError("--init-from keeps the checkpoint's architecture; drop --latent-dim")
        # a fine-tune starts from a model that already predicts on its own
        overrides.update(init_from=init_from, lr=FINE_TUNE_LR if lr is None else lr, tf_start=0.0)
    config = default_config(system, model, **overrides)
    try:
        config.validate()
    except ValueError as exc:
        raise OptionError(str(exc), option_in(str(exc))) from None
    return config


def _folder_writable(folder: Path, option: str) -> None:
    if not folder.is_dir():
        raise OptionError(f"folder {str(folder)!r} does not exist (create it first)", option)
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".vcnode-probe-", suffix=".tmp"):
            pass
    except OSError as exc:
        raise OptionError(f"cannot write into folder {str(folder)!r}: {exc.strerror or exc}", option) from None


def npz_shapes(path: Path) -> dict[str, tuple[int, ...]]:
    """Shapes of the arrays in an ``.npz`` read from the headers only (no array is loaded);
    ``ValueError`` if the file is not a readable ``.npz`` archive."""
    if not zipfile.is_zipfile(path):
        raise ValueError("not an .npz archive (a corrupt file, or another format)")
    shapes = {}
    with zipfile.ZipFile(path) as archive:
        for name in archive.namelist():
            if not name.endswith(".npy"):
                continue
            with archive.open(name) as member:
                version = np.lib.format.read_magic(member)
                read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                               else np.lib.format.read_array_header_2_0)
                shape, _, _ = read_header(member)  # the header only
            shapes[name[:-4]] = tuple(int(n) for n in shape)
    return shapes


def _npz_system(path: Path) -> str:
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["system"]) if "system" in z.files else "unknown"
    except (OSError, ValueError, KeyError):
        return "unknown"


def check_data(paths: Sequence[str], system: str, verify: bool = True) -> None:
    """``OptionError`` naming ``--data`` unless every path is a ``.npz`` dataset of ``system``'s
    sizes, or the one path is a sharded folder of ``system`` (manifest, and with ``verify`` every
    shard's size and sha256)."""
    from vcnode.data.generate import DatasetError
    from vcnode.data.shards import read_manifest, verify_shards
    from vcnode.systems import get_system

    spec = get_system(system)
    for item in paths:
        path = Path(item)
        if path.is_dir():
            if len(paths) > 1:
                raise OptionError(f"{item!r} is a sharded dataset, streamed on its own; give it as the only --data",
                                  "--data")
            try:
                m = verify_shards(path) if verify else read_manifest(path)
            except DatasetError as exc:
                raise OptionError(str(exc), "--data") from None
            if m.obs_dim != spec.obs_dim or m.action_dim != spec.action_dim or m.system != system:
                raise OptionError(f"{item!r} holds {m.system} data with {m.obs_dim} observations and {m.action_dim} "
                                  f"actions per step; {system} has {spec.obs_dim} and {spec.action_dim}", "--data")
            continue
        if not path.is_file():
            raise OptionError(f"{item!r} does not exist", "--data")
        try:
            shapes = npz_shapes(path)
        except (OSError, ValueError) as exc:
            raise OptionError(f"{item!r}: {exc}", "--data") from None
        missing = [k for k in ("x", "u") if k not in shapes]
        if missing:
            raise OptionError(f"{item!r} is not a vcnode dataset (no {', '.join(missing)})", "--data")
        x, u = shapes["x"], shapes["u"]
        if len(x) != 3 or len(u) != 3 or x[-1] != spec.obs_dim or u[-1] != spec.action_dim:
            raise OptionError(f"{item!r} holds {_npz_system(path)} data with {x[-1]} observations and {u[-1]} "
                              f"actions per step; {system} has {spec.obs_dim} and {spec.action_dim}", "--data")


def check_paths(data: Sequence[str] | None, out: str, system: str, *, resume: bool = False,
                init_from: str | None = None, verify: bool = True) -> None:
    """The run folder, data and ``--init-from`` checks of the command (nothing is written):
    ``--data`` is required unless resuming, ``--out``'s folder must exist and be writable,
    ``--resume`` needs ``OUT/last/``."""
    if not data and not resume:
        raise OptionError("FILE.npz or a sharded folder is required (unless --resume)", "--data")
    out_path = Path(out).expanduser()
    if out_path.exists() and not out_path.is_dir():
        raise OptionError(f"{out!r} is a file, not a run folder", "--out")
    if resume and not (out_path / "last").is_dir():
        raise OptionError(f"nothing to resume: {out!r} has no last/ checkpoint", "--out")
    _folder_writable(out_path if out_path.is_dir() else out_path.parent, "--out")
    if data:
        check_data(list(data), system, verify)
    if init_from is not None and not Path(init_from).is_dir():
        raise OptionError(f"{init_from!r}: checkpoint directory not found", "--init-from")


#: options that are on/off flags: ``--name`` / ``--no-name`` (``resume`` has no ``--no-`` form)
_FLAGS = ("context_lsq", "state_inclusive", "random_context", "progress", "verify")


def torchrun_args(options: dict[str, Any]) -> list[str]:
    """The ``python -m vcnode.train`` arguments of ``options`` (the command's option names with
    ``_``; ``data`` a list; flags as booleans; None: left out, so the default applies)."""
    args: list[str] = []
    for name, value in options.items():
        option = "--" + name.replace("_", "-")
        if value is None or (name == "resume" and not value):
            continue
        if name == "data":
            args += [a for item in value for a in ("--data", str(item))]
        elif name == "resume":
            args.append(option)
        elif name in _FLAGS:
            args.append(option if value else "--no-" + name.replace("_", "-"))
        else:
            args += [option, str(value)]
    return args


__all__ = ["CONFIG_OPTIONS", "FINE_TUNE_LR", "OptionError", "build_config", "check_data", "check_paths",
           "npz_shapes", "option_in", "torchrun_args"]
