"""Sharded datasets: a folder of dataset shards and one ``manifest.json``, for data too big for memory.

Layout of ``DIR/``:

- ``shard-00000.npz``, ``shard-00001.npz``, ...: each an ordinary dataset file
  (:func:`vcnode.data.generate.save_dataset`'s format, so ``load_dataset`` opens any one of them)
  holding consecutive episodes; its ``config`` is the generation config plus a ``shard`` record
  (``index``, ``first_episode``, ``episodes``).
- ``manifest.json``: ``format`` (``"vcnode-shards"``), ``format_version``, ``system``, ``dt``,
  ``param_names``, ``episodes``, ``steps``, ``obs_dim``, ``action_dim``, ``state_dim``, ``seed``
  (the root seed), ``config`` (the :class:`~vcnode.data.generate.GenerateConfig`),
  ``shard_episodes``, ``chunk_seeds`` (how each chunk's seed is derived), and ``shards``: per
  shard ``file``, ``first_episode``, ``episodes``, ``chunks`` (the generation chunks it holds,
  ``[first, end)``), ``bytes`` and ``sha256`` of the file.

The episodes are those of :func:`~vcnode.data.generate.generate_dataset` for the same config, in
the same order, whatever the shard size (shards are cut from the chunk stream), so a sharded
dataset and the single ``.npz`` of the same config hold the same numbers. :func:`write_shards`
keeps one shard and one chunk in memory, writes everything into a temporary folder beside
``DIR`` and renames it at the end: a failure leaves no ``DIR`` behind. :func:`read_manifest`
and :func:`verify_shards` raise :class:`~vcnode.data.generate.DatasetError` with one line naming
the file (a foreign manifest, a missing shard, a checksum mismatch).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vcnode.data.generate import (Dataset, DatasetError, GenerateConfig, _arrays, _checked_system, iter_chunks,
                                  write_npz)

MANIFEST = "manifest.json"
FORMAT = "vcnode-shards"
FORMAT_VERSION = 1
#: episodes per shard of ``vcnode-app generate --shard-episodes`` when not given
DEFAULT_SHARD_EPISODES = 10_000


def shard_name(index: int) -> str:
    """File name of shard ``index``: ``shard-00007.npz``."""
    return f"shard-{int(index):05d}.npz"


@dataclass(frozen=True)
class ShardInfo:
    """One shard of the manifest: its file (relative to the folder), first global episode,
    episode count, generation chunks ``[first, end)``, size in bytes and sha256 (hex)."""

    file: str
    first_episode: int
    episodes: int
    chunks: tuple[int, int]
    bytes: int
    sha256: str


@dataclass(frozen=True)
class Manifest:
    """The manifest of a sharded dataset (see the module docstring)."""

    system: str
    dt: float
    param_names: tuple[str, ...]
    episodes: int
    steps: int
    obs_dim: int
    action_dim: int
    state_dim: int
    seed: int
    config: dict[str, Any]
    shard_episodes: int
    shards: tuple[ShardInfo, ...]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["shards"] = [dict(asdict(s), chunks=list(s.chunks)) for s in self.shards]
        return dict(format=FORMAT, format_version=FORMAT_VERSION,
                    chunk_seeds="chunk k of the config's chunk_episodes episodes draws from "
                                "numpy.random.SeedSequence(seed).spawn(number of chunks)[k]", **d)


def sha256_file(path: str | os.PathLike, block: int = 1 << 20) -> str:
    """Hex sha256 of a file, read in ``block``-byte pieces (bounded memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while piece := fh.read(block):
            h.update(piece)
    return h.hexdigest()


def is_sharded(path: str | os.PathLike) -> bool:
    """True when ``path`` is a folder (a sharded dataset is a folder with a manifest)."""
    return Path(path).is_dir()


def check_new_folder(path: str | os.PathLike) -> Path:
    """``path`` if a sharded dataset can be created there: not an existing file, not a folder with
    files in it, in an existing writable folder (probed). Raises :class:`DatasetError`."""
    path = Path(path)
    if path.suffix == ".npz":
        raise DatasetError(f"a sharded dataset is a folder; {str(path)!r} ends in .npz (drop --shard-episodes "
                           "for one file)")
    if path.is_file():
        raise DatasetError(f"output path {str(path)!r} is a file; a sharded dataset needs a new folder")
    if path.is_dir() and any(path.iterdir()):
        raise DatasetError(f"output folder {str(path)!r} is not empty; choose a new folder")
    if not path.parent.is_dir():
        raise DatasetError(f"cannot write {str(path)!r}: folder {str(path.parent)!r} does not exist")
    try:
        tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.name}.probe-").cleanup()
    except OSError as exc:
        raise DatasetError(f"cannot write to folder {str(path.parent)!r}: {exc.strerror}") from None
    return path


def write_shards(config: GenerateConfig, out_dir: str | os.PathLike, shard_episodes: int = DEFAULT_SHARD_EPISODES,
                 progress: bool = False) -> Manifest:
    """Generate ``config`` into the sharded dataset ``out_dir`` (module docstring): shards of
    ``shard_episodes`` episodes (the last may be smaller). Raises :class:`DatasetError` for a bad
    config, size or folder before anything is simulated or written."""
    if not isinstance(shard_episodes, (int, np.integer)) or isinstance(shard_episodes, bool) or shard_episodes <= 0:
        raise DatasetError(f"shard episodes must be a positive integer, got {shard_episodes!r}")
    system = _checked_system(config)
    out = check_new_folder(out_dir)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    shards: list[ShardInfo] = []
    n_shards = math.ceil(config.episodes / shard_episodes)
    names = tuple(system.param_names)
    try:
        buf: dict[str, np.ndarray] | None = None  # the shard being filled, chunk by chunk
        filled = size = 0
        for _, chunk in iter_chunks(config, progress):
            pos = 0
            while pos < chunk.n_episodes:
                if buf is None:
                    first = len(shards) * shard_episodes
                    size, filled = min(shard_episodes, config.episodes - first), 0
                    buf = {k: np.empty((size, *getattr(chunk, k).shape[1:])) for k in ("x", "u", "state", "params")}
                take = min(size - filled, chunk.n_episodes - pos)
                for key, arr in buf.items():
                    arr[filled:filled + take] = getattr(chunk, key)[pos:pos + take]
                filled, pos = filled + take, pos + take
                if filled == size:
                    first = len(shards) * shard_episodes
                    # the generation chunks holding episodes [first, first + size)
                    chunks = (first // config.chunk_episodes, math.ceil((first + size) / config.chunk_episodes))
                    shard_config = dict(asdict(config), shard=dict(index=len(shards), of=n_shards,
                                                                  first_episode=first, episodes=size))
                    head = Dataset(buf["x"], buf["u"], buf["state"], buf["params"], names, float(system.dt),
                                   config.system, int(config.seed), shard_config)
                    path = tmp / shard_name(len(shards))
                    write_npz(path, _arrays(head))
                    shards.append(ShardInfo(path.name, first, size, chunks, path.stat().st_size, sha256_file(path)))
                    buf = head = None  # freed before the next shard is filled
        manifest = Manifest(config.system, float(system.dt), tuple(system.param_names), int(config.episodes),
                            int(config.steps), int(system.obs_dim), int(system.action_dim), int(system.state_dim),
                            int(config.seed), asdict(config), int(shard_episodes), tuple(shards))
        (tmp / MANIFEST).write_text(json.dumps(manifest.to_dict(), indent=2, allow_nan=False) + "\n")
        os.chmod(tmp, 0o755)
        if out.is_dir():  # an empty folder (checked above)
            out.rmdir()
        os.replace(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise DatasetError(f"cannot write {str(out)!r}: {exc.strerror or exc}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def read_manifest(directory: str | os.PathLike) -> Manifest:
    """The :class:`Manifest` of the sharded dataset ``directory``; :class:`DatasetError` (one line)
    for a missing, foreign or inconsistent manifest (episode counts that do not add up)."""
    directory = Path(directory)
    path = directory / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{str(directory)!r} is not a sharded dataset (no {MANIFEST})")
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{str(path)!r}: unreadable manifest ({exc})") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise DatasetError(f"{str(path)!r} is not a vcnode shard manifest")
    if d.get("format_version") != FORMAT_VERSION:
        raise DatasetError(f"{str(path)!r}: manifest format version {d.get('format_version')!r}, this build reads "
                           f"{FORMAT_VERSION}")
    try:
        shards = tuple(ShardInfo(str(s["file"]), int(s["first_episode"]), int(s["episodes"]),
                                 (int(s["chunks"][0]), int(s["chunks"][1])), int(s["bytes"]), str(s["sha256"]))
                       for s in d["shards"])
        m = Manifest(str(d["system"]), float(d["dt"]), tuple(str(n) for n in d["param_names"]), int(d["episodes"]),
                     int(d["steps"]), int(d["obs_dim"]), int(d["action_dim"]), int(d["state_dim"]), int(d["seed"]),
                     dict(d["config"]), int(d["shard_episodes"]), shards)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise DatasetError(f"{str(path)!r}: malformed manifest ({type(exc).__name__}: {exc})") from None
    expected = 0
    for s in m.shards:
        if s.first_episode != expected or s.episodes <= 0 or Path(s.file).name != s.file:
            raise DatasetError(f"{str(path)!r}: shard {s.file!r} does not follow on from the one before")
        expected += s.episodes
    if not m.shards or expected != m.episodes:
        raise DatasetError(f"{str(path)!r}: the shards hold {expected} episodes, the manifest says {m.episodes}")
    return m


def verify_shards(directory: str | os.PathLike, manifest: Manifest | None = None) -> Manifest:
    """Check every shard of ``directory`` against its manifest (presence, size, sha256);
    :class:`DatasetError` naming the first bad shard. Returns the manifest."""
    directory = Path(directory)
    manifest = read_manifest(directory) if manifest is None else manifest
    for s in manifest.shards:
        path = directory / s.file
        if not path.is_file():
            raise DatasetError(f"shard {str(path)!r} is missing")
        size = path.stat().st_size
        if size != s.bytes:
            raise DatasetError(f"shard {str(path)!r} has {size} bytes, the manifest says {s.bytes} (a damaged or "
                               "replaced file)")
        digest = sha256_file(path)
        if digest != s.sha256:
            raise DatasetError(f"shard {str(path)!r}: sha256 {digest[:12]}... does not match the manifest's "
                               f"{s.sha256[:12]}... (a damaged or replaced file)")
    return manifest


__all__ = ["DEFAULT_SHARD_EPISODES", "MANIFEST", "Manifest", "ShardInfo", "check_new_folder", "is_sharded",
           "read_manifest", "sha256_file", "shard_name", "verify_shards", "write_shards"]
