"""Datasets of randomised system instances driven by exciting actions, saved as .npz.

A :class:`Dataset` holds E episodes of T steps of one system family:

- ``x``      (E, T, dx)  observations (pendulum: cos θ, sin θ, θ̇ in rad/s)
- ``u``      (E, T, du)  actions in the system's units (pendulum: torque N·m);
                         ``u[:, t]`` is applied at ``x[:, t]`` and produces ``x[:, t+1]``,
                         so ``u[:, -1]`` is drawn but never applied
- ``state``  (E, T, ds)  simulator states (pendulum: θ unwrapped, θ̇)
- ``params`` (E, P)      physical parameters per episode, columns ``param_names``
- ``dt`` (s), ``system`` (registry name), ``seed`` and ``config`` (the :class:`GenerateConfig`)

Generation is chunked over episodes (``chunk_episodes`` per chunk, each chunk with its
own child of ``SeedSequence(seed)``; :func:`iter_chunks` yields them one at a time, which the
sharded writer :mod:`vcnode.data.shards` uses) so the same config gives the same arrays, and
:func:`save_dataset` writes the same bytes (fixed zip timestamps, no compression,
temporary file then rename). Observations are computed once per chunk from the stored
states, so ``System.observe`` must be a pure function of the state. Arrays are float64
(cast to float32 for training). :func:`load_dataset` reads with ``allow_pickle=False`` and
raises :class:`DatasetError` with a readable message for a foreign or damaged file.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from vcnode.data.excitation import ACTION_KINDS, make_actions
from vcnode.data.randomize import DISTRIBUTIONS, sample_params
from vcnode.systems import get_system
from vcnode.systems.base import System

FORMAT_VERSION = 1
DEFAULT_EPISODES = 10_000
DEFAULT_STEPS = 500
_REQUIRED = ("x", "u", "state", "params", "param_names", "dt", "system", "seed", "config")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


class DatasetError(ValueError):
    """A dataset file or generation request that cannot be used; the message says why."""


@dataclass(frozen=True)
class GenerateConfig:
    """Everything that determines a generated dataset."""

    #: registry name of the system family (``pendulum``, ``spiral``, ...)
    system: str
    #: number of episodes E (one randomised instance each)
    episodes: int = DEFAULT_EPISODES
    #: observations per episode T (T - 1 applied actions)
    steps: int = DEFAULT_STEPS
    #: root seed of every random draw
    seed: int = 0
    #: excitation: ``perlin``, ``uniform`` or ``mixed`` (ignored when the system has no input)
    actions: str = "perlin"
    #: start-state distribution passed to ``System.initial_state`` (``default`` = the system's own)
    start: str = "default"
    #: episodes simulated per chunk; part of the seed stream, so part of the config
    chunk_episodes: int = 2000
    #: randomise parameters (False: every episode uses the nominal parameters)
    randomize: bool = True
    #: how randomised parameters are spread over 0.4-1.6 x nominal: ``normal`` (the paper's
    #: truncated normal) or ``uniform`` (see :mod:`vcnode.data.randomize`)
    params: str = "normal"
    #: data feedback of the system added to the excitation (``none``, or one of the system's
    #: ``feedbacks``, e.g. the cart-pole's ``track``); the applied action is what is stored
    feedback: str = "none"

    def validate(self) -> None:
        """Raise :class:`DatasetError` for a config that cannot be generated."""
        for name in ("episodes", "steps", "chunk_episodes"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value <= 0:
                raise DatasetError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise DatasetError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.actions not in ACTION_KINDS:
            raise DatasetError(f"unknown action kind {self.actions!r}; choose one of {', '.join(ACTION_KINDS)}")
        if self.params not in DISTRIBUTIONS:
            raise DatasetError(f"unknown parameter distribution {self.params!r}; choose one of {', '.join(DISTRIBUTIONS)}")
        if not self.randomize and self.params != "normal":
            raise DatasetError(f"nominal parameters are not randomised; parameter distribution {self.params!r} contradicts that")


@dataclass
class Dataset:
    """Episodes of one system family; shapes in the module docstring."""

    x: np.ndarray
    u: np.ndarray
    state: np.ndarray
    params: np.ndarray
    param_names: tuple[str, ...]
    dt: float
    system: str
    seed: int
    config: dict = field(default_factory=dict)

    @property
    def n_episodes(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.x.shape[1])

    def subset(self, episodes: np.ndarray) -> "Dataset":
        """The episodes at integer indices ``episodes`` (a copy), same metadata."""
        idx = np.asarray(episodes, dtype=np.int64)
        return Dataset(self.x[idx], self.u[idx], self.state[idx], self.params[idx],
                       self.param_names, self.dt, self.system, self.seed, dict(self.config))


def _resolve_system(name: str) -> System:
    try:
        return get_system(name)
    except ModuleNotFoundError as exc:
        raise DatasetError(f"system {name!r} is not available in this build ({exc.name} missing)") from None
    except ValueError as exc:
        raise DatasetError(str(exc)) from None


def _initial_state(system: System, rng: np.random.Generator, n: int, start: str) -> np.ndarray:
    if start == "default":
        return system.initial_state(rng, n)
    return system.initial_state(rng, n, start)


def _checked_system(config: GenerateConfig) -> System:
    """The system of ``config`` after every check that needs no simulation (:class:`DatasetError`)."""
    config.validate()
    system = _resolve_system(config.system)
    try:
        _initial_state(system, np.random.default_rng(0), 1, config.start)
        sample_params(system, 0, np.random.default_rng(0), config.params)
        system.excitation_feedback(config.feedback, np.random.default_rng(0), 1)
    except ValueError as exc:
        raise DatasetError(str(exc)) from None
    return system


def _simulate_chunk(system: System, config: GenerateConfig, n: int, child: np.random.SeedSequence,
                    bar) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # noqa: ANN001
    """``n`` episodes drawn from ``child``: ``(x (n,T,dx), u (n,T,du), state (n,T,ds), params (n,P))``."""
    T, ds, dx = int(config.steps), system.state_dim, system.obs_dim
    rng = np.random.default_rng(child)
    p = sample_params(system, n, rng, config.params) if config.randomize else system.nominal_params(n)
    s = _initial_state(system, rng, n, config.start)
    a = make_actions(config.actions, rng, n, T, system.action_low, system.action_high)
    a_t = np.ascontiguousarray(a.transpose(1, 0, 2))  # (T, n, du): one contiguous slice a step
    feedback = system.excitation_feedback(config.feedback, rng, n)
    traj = np.empty((T, n, ds))
    traj[0] = s
    for t in range(T - 1):
        if feedback is not None:
            a_t[t] = feedback(s, a_t[t])
        s = system.step(s, a_t[t], p)
        traj[t + 1] = s
        if (t + 1) % 50 == 0:
            bar.update(50 * n)
    state = np.ascontiguousarray(traj.transpose(1, 0, 2))
    # observations are a pure function of the state: one vectorised call per chunk
    x = system.observe(state.reshape(n * T, ds)).reshape(n, T, dx)
    if feedback is not None:
        a_t[T - 1] = feedback(s, a_t[T - 1])  # the last action is applied to nothing; kept consistent
        a = np.ascontiguousarray(a_t.transpose(1, 0, 2))
    bar.update(n * T - 50 * n * ((T - 1) // 50))
    return x, a, state, p


def iter_chunks(config: GenerateConfig, progress: bool = False) -> Iterator[tuple[int, Dataset]]:
    """The episodes of ``config`` chunk by chunk, in order: ``(first episode, Dataset of the chunk)``
    (each chunk ``chunk_episodes`` episodes or fewer, drawn from its own child of
    ``SeedSequence(seed)``), so a whole dataset never needs to be in memory at once; their
    concatenation is :func:`generate_dataset`. Checks as :func:`generate_dataset`."""
    system = _checked_system(config)
    E, T = int(config.episodes), int(config.steps)
    starts = list(range(0, E, config.chunk_episodes))
    children = np.random.SeedSequence(int(config.seed)).spawn(len(starts))
    from tqdm import tqdm

    with tqdm(total=E * T, disable=not progress, unit="step", unit_scale=True,
              desc=f"generate {config.system}") as bar:
        for lo, child in zip(starts, children):
            n = min(lo + config.chunk_episodes, E) - lo
            x, u, state, p = _simulate_chunk(system, config, n, child, bar)
            yield lo, Dataset(x, u, state, p, tuple(system.param_names), float(system.dt), config.system,
                              int(config.seed), asdict(config))


def generate_dataset(config: GenerateConfig, progress: bool = False) -> Dataset:
    """Simulate ``config.episodes`` randomised instances for ``config.steps`` observations.

    Raises :class:`DatasetError` for an unknown system, start mode or action kind, or
    non-positive counts, before any simulation. ``progress`` shows a tqdm bar (stderr)."""
    system = _checked_system(config)
    E, T = int(config.episodes), int(config.steps)
    x = np.empty((E, T, system.obs_dim))
    u = np.empty((E, T, system.action_dim))
    state = np.empty((E, T, system.state_dim))
    params = np.empty((E, len(system.param_names)))
    for lo, chunk in iter_chunks(config, progress):
        hi = lo + chunk.n_episodes
        x[lo:hi], u[lo:hi], state[lo:hi], params[lo:hi] = chunk.x, chunk.u, chunk.state, chunk.params
    return Dataset(x, u, state, params, tuple(system.param_names), float(system.dt),
                   config.system, int(config.seed), asdict(config))


def _arrays(ds: Dataset) -> dict[str, np.ndarray]:
    return {
        "x": np.ascontiguousarray(ds.x, dtype=np.float64),
        "u": np.ascontiguousarray(ds.u, dtype=np.float64),
        "state": np.ascontiguousarray(ds.state, dtype=np.float64),
        "params": np.ascontiguousarray(ds.params, dtype=np.float64),
        "param_names": np.array(list(ds.param_names), dtype=np.str_).reshape(len(ds.param_names)),
        "dt": np.array(ds.dt, dtype=np.float64),
        "system": np.array(ds.system, dtype=np.str_),
        "seed": np.array(ds.seed, dtype=np.int64),
        "config": np.array(json.dumps(ds.config, sort_keys=True), dtype=np.str_),
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
    }


def write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` as an uncompressed .npz readable by ``np.load``, byte-for-byte
    reproducible (fixed zip timestamps, sorted names), via a temporary file in the same
    folder and an atomic rename, so a failure never leaves a partial file at ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
            for key in sorted(arrays):
                info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_TIME)
                info.compress_type = zipfile.ZIP_STORED
                info.external_attr = 0o644 << 16
                with zf.open(info, "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(arrays[key]), allow_pickle=False)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def check_writable(path: str | os.PathLike) -> Path:
    """Raise :class:`DatasetError` unless a file can be created at ``path`` (a ``.npz``)."""
    path = Path(path)
    if path.suffix != ".npz":
        raise DatasetError(f"output file must end in .npz, got {str(path)!r}")
    if path.is_dir():
        raise DatasetError(f"output path {str(path)!r} is a directory")
    if not path.parent.is_dir():
        raise DatasetError(f"cannot write {str(path)!r}: folder {str(path.parent)!r} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=path.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise DatasetError(f"cannot write to folder {str(path.parent)!r}: {exc.strerror}") from None
    return path


def save_dataset(ds: Dataset, path: str | os.PathLike) -> Path:
    """Save ``ds`` to ``path`` (.npz); same dataset, same bytes. Returns the path."""
    path = check_writable(path)
    try:
        write_npz(path, _arrays(ds))
    except OSError as exc:
        raise DatasetError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    return path


def load_dataset(path: str | os.PathLike) -> Dataset:
    """Read a dataset written by :func:`save_dataset`; :class:`DatasetError` if the file is
    missing, not an .npz, lacks fields or has inconsistent shapes."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"dataset file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _REQUIRED if k not in z.files]
            if missing:
                raise DatasetError(f"{str(path)!r} is not a vcnode dataset (missing {', '.join(missing)})")
            a = {k: z[k] for k in z.files}
    except DatasetError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise DatasetError(f"{str(path)!r} is not a readable .npz dataset ({type(exc).__name__}: {exc})") from None
    try:
        config = json.loads(str(a["config"]))
    except json.JSONDecodeError:
        raise DatasetError(f"{str(path)!r}: the stored config is not valid JSON") from None
    x, u, state, params = a["x"], a["u"], a["state"], a["params"]
    names = tuple(str(n) for n in np.atleast_1d(a["param_names"]))
    for key, arr in (("x", x), ("u", u), ("state", state)):
        if arr.ndim != 3 or arr.dtype.kind != "f":
            raise DatasetError(f"{str(path)!r}: {key} must be a float array (E, T, dim), got {arr.dtype} {arr.shape}")
    E, T = x.shape[:2]
    if u.shape[:2] != (E, T) or state.shape[:2] != (E, T):
        raise DatasetError(f"{str(path)!r}: x {x.shape}, u {u.shape} and state {state.shape} disagree on (E, T)")
    if params.shape != (E, len(names)):
        raise DatasetError(f"{str(path)!r}: params {params.shape} should be ({E}, {len(names)})")
    dt = float(a["dt"])
    if not np.isfinite(dt) or dt <= 0:
        raise DatasetError(f"{str(path)!r}: dt must be positive, got {dt}")
    return Dataset(x, u, state, params, names, dt, str(a["system"]), int(a["seed"]), config)


__all__ = ["Dataset", "DatasetError", "GenerateConfig", "check_writable", "generate_dataset", "iter_chunks",
           "load_dataset", "save_dataset", "write_npz"]
