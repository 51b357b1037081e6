"""Episodes of a sharded dataset read window by window from the files, so memory stays bounded.

:class:`ShardedEpisodes` opens a folder written by :func:`vcnode.data.shards.write_shards`:
it checks the manifest and (by default) every shard's sha256, keeps the small ``params (E, P)``
in memory and locates each shard's ``x (n, T, dx)`` and ``u (n, T, du)`` arrays inside the
uncompressed ``.npz`` (their byte offsets; the states are never read).
:meth:`~ShardedEpisodes.gather` reads only the bytes of the windows asked for (one ``os.pread``
per window and array: a window is contiguous in an episode-major array), so the process holds
one batch; the operating system's page cache, shared by every process on the machine (e.g.
the ranks of a ``torchrun`` job) and not counted in any of them, keeps what was read recently.
(A ``numpy.memmap`` would do the same reads, but every page it ever touched would stay in the
process's resident set.)

Episode indices are global (``0 .. E-1`` in manifest order, the order of the single ``.npz`` of
the same config), so the same ``(instance, start)`` draws give the same windows as the
in-memory arrays.
"""

from __future__ import annotations

import os
import struct
import weakref
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from vcnode.data.generate import DatasetError
from vcnode.data.shards import Manifest, read_manifest, verify_shards

#: a zip local file header: signature, version, flags, method, time, date, crc, sizes, name and extra lengths
_LOCAL_HEADER = struct.Struct("<4s5H3I2H")


@dataclass(frozen=True)
class Member:
    """Where an array of an uncompressed ``.npz`` lies: byte ``offset`` of its data in the file,
    ``shape`` and ``dtype`` (C order)."""

    offset: int
    shape: tuple[int, ...]
    dtype: np.dtype


def npz_member(path: str | os.PathLike, name: str) -> Member:
    """The :class:`Member` of array ``name`` in an uncompressed ``.npz`` (only headers are read).
    Raises :class:`DatasetError` if it is missing, compressed, Fortran-ordered or of objects."""
    path = str(path)
    try:
        with zipfile.ZipFile(path) as zf:
            info = zf.getinfo(f"{name}.npy")
        if info.compress_type != zipfile.ZIP_STORED:
            raise DatasetError(f"{path!r}: {name} is compressed and cannot be streamed")
        with open(path, "rb") as fh:
            fh.seek(info.header_offset)
            sig, *_, name_len, extra_len = _LOCAL_HEADER.unpack(fh.read(_LOCAL_HEADER.size))
            if sig != b"PK\x03\x04":
                raise DatasetError(f"{path!r}: damaged zip header of {name}")
            fh.seek(info.header_offset + _LOCAL_HEADER.size + name_len + extra_len)
            version = np.lib.format.read_magic(fh)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape, fortran, dtype = read_header(fh)
            offset = fh.tell()
    except DatasetError:
        raise
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, struct.error) as exc:
        raise DatasetError(f"{path!r}: cannot locate {name} ({type(exc).__name__}: {exc})") from None
    if dtype.hasobject or fortran:
        raise DatasetError(f"{path!r}: {name} is not a plain C-ordered array")
    return Member(offset, tuple(int(n) for n in shape), dtype)


class _Shard:
    """One open shard: a read-only file descriptor and where ``x`` and ``u`` lie in it."""

    def __init__(self, path: Path, episodes: int, steps: int, obs_dim: int, action_dim: int) -> None:
        self.path = path
        self.x, self.u = npz_member(path, "x"), npz_member(path, "u")
        for key, member, dim in (("x", self.x, obs_dim), ("u", self.u, action_dim)):
            if member.shape != (episodes, steps, dim) or member.dtype.kind != "f":
                raise DatasetError(f"shard {str(path)!r}: {key} is {member.dtype} {member.shape}, the manifest says "
                                   f"({episodes}, {steps}, {dim})")
        self.fd = os.open(path, os.O_RDONLY)
        self._close = weakref.finalize(self, os.close, self.fd)

    def read(self, member: Member, episode: int, start: int, length: int) -> np.ndarray:
        """Steps ``start .. start + length - 1`` of ``episode``: ``(length, dim)`` as stored."""
        T, dim = member.shape[1], member.shape[2]
        item = member.dtype.itemsize
        count = length * dim * item
        if count == 0:
            return np.empty((length, dim), dtype=member.dtype)
        data = os.pread(self.fd, count, member.offset + (episode * T + start) * dim * item)
        if len(data) != count:
            raise DatasetError(f"shard {str(self.path)!r} ends early (truncated file)")
        return np.frombuffer(data, dtype=member.dtype).reshape(length, dim)


class ShardedEpisodes:
    """Read-only access to the episodes of a sharded dataset (module docstring).

    Attributes: ``manifest``, ``system``, ``dt`` (s), ``param_names``, ``seed``, ``config``,
    ``n_episodes`` E, ``n_steps`` T, ``obs_dim``, ``action_dim``, ``params (E, P)`` float64.
    """

    def __init__(self, directory: str | os.PathLike, verify: bool = True) -> None:
        self.directory = Path(directory)
        manifest = read_manifest(self.directory)
        self.manifest: Manifest = verify_shards(self.directory, manifest) if verify else manifest
        m = self.manifest
        self.system, self.dt, self.param_names = m.system, m.dt, m.param_names
        self.seed, self.config = m.seed, m.config
        self.n_episodes, self.n_steps, self.obs_dim, self.action_dim = m.episodes, m.steps, m.obs_dim, m.action_dim
        self._shards: list[_Shard] = []
        params = []
        for s in m.shards:
            path = self.directory / s.file
            if not path.is_file():
                raise DatasetError(f"shard {str(path)!r} is missing")
            self._shards.append(_Shard(path, s.episodes, m.steps, m.obs_dim, m.action_dim))
            try:
                with np.load(path, allow_pickle=False) as z:
                    p = np.asarray(z["params"], dtype=np.float64)
            except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
                raise DatasetError(f"shard {str(path)!r}: unreadable params ({exc})") from None
            if p.shape != (s.episodes, len(m.param_names)):
                raise DatasetError(f"shard {str(path)!r}: params {p.shape}, expected ({s.episodes}, "
                                   f"{len(m.param_names)})")
            params.append(p)
        self.params = np.concatenate(params)
        self._first = np.array([s.first_episode for s in m.shards], dtype=np.int64)

    def locate(self, episodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(shard index, episode within the shard)`` of global episode indices ``(W,)``."""
        episodes = np.asarray(episodes, dtype=np.int64)
        if episodes.size and (episodes.min() < 0 or episodes.max() >= self.n_episodes):
            raise IndexError(f"episode index out of range [0, {self.n_episodes})")
        shard = np.searchsorted(self._first, episodes, side="right") - 1
        return shard, episodes - self._first[shard]

    def gather(self, episodes: np.ndarray, start: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
        """Raw windows ``(x (W, length, dx), u (W, length, du))`` float64 of global ``episodes (W,)``
        from step ``start (W,)``; reads only those steps."""
        start = np.asarray(start, dtype=np.int64).reshape(-1)
        if start.size and (start.min() < 0 or start.max() + length > self.n_steps):
            raise IndexError(f"a window runs past the episode end ({self.n_steps} steps)")
        shard, local = self.locate(episodes)
        x = np.empty((shard.size, length, self.obs_dim))
        u = np.empty((shard.size, length, self.action_dim))
        for w, (k, e, s) in enumerate(zip(shard.tolist(), local.tolist(), start.tolist())):
            sh = self._shards[k]
            x[w] = sh.read(sh.x, e, s, length)
            u[w] = sh.read(sh.u, e, s, length)
        return x, u

    def blocks(self, block: int = 512) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Every episode in order as ``(x (b, T, dx), u (b, T, du))`` float64, at most ``block``
        episodes at a time (one pass of statistics with bounded memory)."""
        T = self.n_steps
        for sh, info in zip(self._shards, self.manifest.shards):
            for lo in range(0, info.episodes, block):
                n = min(block, info.episodes - lo)
                yield (sh.read(sh.x, lo, 0, n * T).reshape(n, T, self.obs_dim).astype(np.float64),
                       sh.read(sh.u, lo, 0, n * T).reshape(n, T, self.action_dim).astype(np.float64))


__all__ = ["Member", "ShardedEpisodes", "npz_member"]
