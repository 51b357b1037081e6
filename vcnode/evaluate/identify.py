"""Few-shot identification benchmark: 30 observed steps identify, the next 30 are predicted.

Setup. ``episodes`` fresh random instances of the checkpoint's system, generated like its
training data (each generated training file's config from ``card.json``: actions, start
mode, episode length; episodes split in proportion; a new seed per file derived from
``seed``; on-policy files from ``vcnode-app collect`` are left out, as they need a
controller; the data feedback too), one window of 61 steps per instance at a seeded random offset. Every model sees
the same windows: context ``x[0:30], u[0:30]``, current state ``x[30]``, future controls
``u[30:60]``; it predicts ``x[31:61]`` with the posterior mean (``samples=0``) and the
``exact`` solver (zero-order hold; models with a non-linear field use their own solver).
Each model normalises its inputs with its own statistics; the oracle also gets the true
parameters of each instance.

Measure (the paper's): RMSE in **min-max normalised units of the evaluated model's
(``--model``) training statistics**, over all observation features (pendulum: cos θ, sin θ,
θ̇), all 30 predicted steps and all windows: ``sqrt(mean((x̂_n − x_n)²))`` with
``x_n = (x − min) / (max − min)``. ``hold`` is the trivial prediction ``x̂_t = x[30]``.

Measure two (``rmse_one_step``): the same RMSE when each of the 30 steps is predicted one step
ahead from the *true* previous state ``x[30+k]`` under ``u[30+k]`` (teacher forced), the system
identified once from the context. Open loop the errors compound over 30 steps; one step they do
not, so the two can differ by an order of magnitude.

Rows that need no training (pendulum and cart-pole families, :mod:`vcnode.evaluate.physics`):
the known equations with the nominal parameters (no identification), and with their parameters
fitted by least squares to the context's 30 transitions (pendulum: ``3g/(2l)`` and ``3/(m l²)``;
cart-pole: ``g, m_cart, m_pole, l``, :mod:`vcnode.evaluate.physics_cartpole`); both measures.

Latency: one identify call plus one 30-step predict call (normalised torch tensors,
``torch.no_grad``, float32, ``torch.get_num_threads()`` threads), at batch 1 and batch 256,
for each solver; the fastest of repeated calls after a warm-up (the least disturbed by other
processes on a shared machine), in milliseconds.

JSON keys (:func:`run_identify_benchmark` returns this dict; ``--json`` prints it):

- ``model`` (str, path), ``kind`` (str), ``system`` (str), ``episodes`` (int), ``seed`` (int),
  ``context`` (30), ``horizon`` (30), ``features`` (list of observation names),
  ``measure`` (str, the sentence above), ``data`` (list of the generation configs used)
- ``rmse``: ``{name: float}`` for every model evaluated (the main one first), the physics rows
  and ``"hold"``; ``rmse_one_step``: the same for measure two (``hold`` is x[30+k] itself there)
- ``models``: ``{name: {"path", "kind", "rmse", "rmse_per_feature": {feature: float},
  "rmse_per_step": [30 floats], "one_step": {"rmse", "rmse_per_feature", "rmse_per_step"},
  "latency_ms": {solver: {"batch_1": ms, "batch_256": ms}}}}``;
  a latency is ``null`` where a model does not support a solver (how each is timed: :func:`measure_latency`)
- ``physics``: ``{"nominal equations" | "least-squares fit": {"rmse", "rmse_per_feature",
  "rmse_per_step", "one_step": {...}}}`` (empty for systems without them)
- ``measure``, ``measure_one_step`` (str): the two sentences above
- ``hold_rmse`` (float), ``threads`` (int), ``torch`` (str), ``wall_time_s`` (float)
- ``rrd`` (str or null): the Rerun recording written (``rrd=``): the RMSE tables and, for the
  first ``rrd_windows`` windows, truth and every model's prediction per feature (paths in
  :mod:`vcnode.recording.layout`, ``/eval/identify``)

- ``by_context`` and ``measure_by_context`` (only with ``contexts=``, ``--context K[,K...]``):
  ``{"K": {name: {"rmse", "rmse_one_step", "posterior_std"}}}`` for every model and physics row,
  each identified from the last K steps of the same windows' contexts (:func:`by_context`);
  at K = 30 the models' figures are those of ``rmse``/``rmse_one_step``; the physics fit at K = 30
  reads 29 transitions (the K-step window's), the default physics row 30

Model names are the checkpoint folder names (e.g. ``mujoco-pendulum-vcnodeti``).

Under ``torchrun`` (``dist=``) the ranks split the windows' predictions and merge them; the JSON
is the one-process JSON except for the timings (``latency_ms``, ``wall_time_s``).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from vcnode.data.generate import DatasetError, GenerateConfig, generate_dataset
from vcnode.data.windows import CONTEXT, HORIZON, WINDOW
from vcnode.evaluate.physics import FAMILIES as PHYSICS_FAMILIES
from vcnode.evaluate.physics import physics_predictions
from vcnode.models.checkpoint import CheckpointError, Loaded, load_checkpoint, normalizers_from_dict

SOLVERS = ("exact", "euler", "rk4", "dopri5")
LATENCY_BATCHES = (1, 256)
#: the folder of shipped checkpoints, searched for baselines
ASSETS_MODELS = Path(__file__).resolve().parents[2] / "assets" / "models"
FEATURES = {
    "pendulum": ["cos_theta", "sin_theta", "theta_dot"],
    "mujoco-pendulum": ["cos_theta", "sin_theta", "theta_dot"],
    "cartpole": ["x", "x_dot", "cos_theta", "sin_theta", "theta_dot"],
    "mujoco-cartpole": ["x", "x_dot", "cos_theta", "sin_theta", "theta_dot"],
    "spiral": ["x1", "x2"],
}
#: systems with the same observations and dynamics (mujoco-pendulum's default mode is Pendulum-v1)
_FAMILY = {"mujoco-pendulum": "pendulum"}
MEASURE = ("RMSE of the 30 predicted observations x[31:61] from x[30] and u[30:60] after identifying on "
           "x[0:30], u[0:30]; min-max normalised units of the evaluated model's training statistics; over all "
           "observation features, 30 steps and all windows; posterior mean, exact (ZOH) solver")
MEASURE_ONE_STEP = ("the same, but each of the 30 steps predicted one step from the true previous state "
                    "x[30+k] under u[30+k] (teacher forced)")
MEASURE_BY_CONTEXT = ("per window length K: both RMSEs with the system identified from the last K context steps "
                      "x[30-K:30], u[30-K:30] (the physics fit from their K-1 transitions; fewer than two: the "
                      "nominal parameters), and posterior_std, the mean over windows of the embedding's posterior "
                      "std averaged over its dimensions (cnode-vae: its q(z_0); null without a posterior)")


class BenchmarkError(ValueError):
    """The benchmark cannot run as asked; the message says why."""


def _family(system: str | None) -> str | None:
    return _FAMILY.get(system, system) if system else system


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint folder, or a training run folder holding ``best/``."""
    path = Path(path)
    if (path / "config.json").is_file():
        return path
    if (path / "best" / "config.json").is_file():
        return path / "best"
    raise BenchmarkError(f"{path}: no checkpoint here (expected config.json, or best/config.json of a run)")


def discover_baselines(main: Path, loaded: Loaded, models_dir: Path = ASSETS_MODELS,
                       select: Sequence[str] | None = None) -> list[Path]:
    """Checkpoints under ``models_dir`` for the same system family and observation size as the
    main one, other than it. ``select``: kinds or folder names to keep (None = all); a name
    that matches none of them raises ``BenchmarkError`` (a typo must not drop a baseline silently)."""
    wanted = None if select is None else {s.replace("-", "_"): s for s in select}  # normalised -> as given
    if not models_dir.is_dir():
        if wanted:
            raise BenchmarkError(f"no baselines folder {models_dir} to look for {', '.join(sorted(select))} in")
        return []
    found, matched = [], set()
    for cfg in sorted(models_dir.glob("*/config.json")):
        folder = cfg.parent
        if folder.resolve() == main.resolve():
            continue
        try:
            other = load_checkpoint(folder)
        except CheckpointError:
            continue
        if _family(other.system) != _family(loaded.system):
            continue
        if int(other.model.config.obs_dim) != int(loaded.model.config.obs_dim):
            continue
        names = {other.kind.replace("-", "_"), folder.name.replace("-", "_")}
        if wanted is not None and not names & wanted.keys():
            continue
        matched |= names
        found.append(folder)
    missing = sorted(set(wanted) - matched) if wanted else []
    if missing:
        raise BenchmarkError(f"no baseline {wanted[missing[0]]!r} under {models_dir} for this model's system "
                             "(give a model kind or a folder name there)")
    return found


def heldout_windows(loaded: Loaded, episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
    """Fresh instances generated like the checkpoint's training data, one window each:
    raw ``x (W, 61, dx)``, ``u (W, 61, du)``, ``params (W, P)`` and the generation configs."""
    system = loaded.system
    if not system:
        raise BenchmarkError("the checkpoint names no system; cannot generate held-out instances")
    files = (loaded.card.get("data") or {}).get("files") or []
    # on-policy files (``vcnode-app collect``) need a controller to regenerate; the benchmark keeps
    # to the generated (excitation) files, so models trained with and without them share windows
    files = [f for f in files if isinstance(f, dict) and (f.get("config") or {}).get("kind") not in ("mpc-collect", "expert-collect")]
    configs = [f.get("config") or {} for f in files]
    if not configs:
        configs = [dict(system=system, actions="mixed", start="default", steps=200)]
    weights = np.array([max(1, int((f or {}).get("episodes", 1))) for f in (files or [{}])], dtype=float)
    weights = weights[: len(configs)] / weights[: len(configs)].sum()
    counts = np.floor(weights * episodes).astype(int)
    counts[0] += episodes - counts.sum()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2]))
    xs, us, ps, used = [], [], [], []
    for i, (c, n) in enumerate(zip(configs, counts)):
        if n <= 0:
            continue
        child = int(np.random.SeedSequence([int(seed), i]).generate_state(1)[0])
        steps = max(WINDOW, int(c.get("steps", WINDOW)))
        gen = GenerateConfig(system=system, episodes=int(n), steps=steps, seed=child,
                             actions=str(c.get("actions", "mixed")), start=str(c.get("start", "default")),
                             randomize=bool(c.get("randomize", True)), feedback=str(c.get("feedback", "none")))
        try:
            ds = generate_dataset(gen)
        except DatasetError as exc:
            raise BenchmarkError(f"cannot generate held-out data: {exc}") from None
        start = rng.integers(0, steps - WINDOW + 1, size=int(n))
        idx = start[:, None] + np.arange(WINDOW)[None, :]
        rows = np.arange(int(n))[:, None]
        xs.append(ds.x[rows, idx])
        us.append(ds.u[rows, idx])
        ps.append(ds.params)
        used.append(dataclasses.asdict(gen))
    return np.concatenate(xs), np.concatenate(us), np.concatenate(ps), used


class _Runner:
    """One checkpoint with its own normalisers, run in normalised torch units."""

    def __init__(self, loaded: Loaded) -> None:
        self.loaded = loaded
        self.model = loaded.model.float().eval()
        cfg = self.model.config
        self.x_norm, self.u_norm = normalizers_from_dict(loaded.normalizer, int(cfg.obs_dim), int(cfg.action_dim))
        self.oracle = bool(getattr(self.model, "needs_params", False))

    def tensors(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, dict]:
        xt = torch.as_tensor(self.x_norm.transform(x), dtype=torch.float32)
        ut = torch.as_tensor(self.u_norm.transform(u), dtype=torch.float32)
        kw = dict(params=torch.as_tensor(p, dtype=torch.float32)) if self.oracle else {}
        return xt, ut, kw

    @torch.no_grad()
    def identify_predict(self, xt: torch.Tensor, ut: torch.Tensor, kw: dict, solver: str) -> torch.Tensor:
        """One identify and one 30-step predict; the normalised prediction (B, 30, dx)."""
        self.model.identify(xt[:, :CONTEXT], ut[:, :CONTEXT], **kw)
        return self.model.predict(xt[:, :CONTEXT], ut[:, :CONTEXT], xt[:, CONTEXT],
                                  ut[:, CONTEXT:CONTEXT + HORIZON], samples=0, solver=solver, **kw)[0]

    @torch.no_grad()
    def predict_raw(self, x: np.ndarray, u: np.ndarray, p: np.ndarray, chunk: int = 256,
                    context: int = CONTEXT) -> np.ndarray:
        """Raw predictions of ``x[:, 31:61]``, (W, 30, dx), identified from the last ``context`` steps
        of the context, ``x[:, 30-K:30], u[:, 30-K:30]``."""
        out, lo_ctx = [], CONTEXT - context
        for lo in range(0, len(x), chunk):
            xt, ut, kw = self.tensors(x[lo:lo + chunk], u[lo:lo + chunk], p[lo:lo + chunk])
            pred = self.model.predict(xt[:, lo_ctx:CONTEXT], ut[:, lo_ctx:CONTEXT], xt[:, CONTEXT],
                                      ut[:, CONTEXT:CONTEXT + HORIZON], samples=0, solver="exact", **kw)[0]
            out.append(self.x_norm.inverse(pred.double().numpy()))
        return np.concatenate(out)

    @torch.no_grad()
    def predict_one_step_raw(self, x: np.ndarray, u: np.ndarray, p: np.ndarray, chunk: int = 64,
                             context: int = CONTEXT) -> np.ndarray:
        """Raw one-step predictions of ``x[:, 31:61]``, (W, 30, dx): each from the true previous
        state ``x[:, 30 + k]`` under ``u[:, 30 + k]``, with the system identified from the context
        (its last ``context`` steps)."""
        out, lo_ctx = [], CONTEXT - context
        for lo in range(0, len(x), chunk):
            xt, ut, kw = self.tensors(x[lo:lo + chunk], u[lo:lo + chunk], p[lo:lo + chunk])
            b = len(xt)
            rep = lambda t: t.repeat_interleave(HORIZON, dim=0)  # noqa: E731 - (b, ...) -> (b·30, ...)
            kw = {k: rep(v) for k, v in kw.items()}
            x0 = xt[:, CONTEXT:CONTEXT + HORIZON].reshape(b * HORIZON, -1)
            u1 = ut[:, CONTEXT:CONTEXT + HORIZON].reshape(b * HORIZON, 1, -1)
            pred = self.model.predict(rep(xt[:, lo_ctx:CONTEXT]), rep(ut[:, lo_ctx:CONTEXT]), x0, u1, samples=0,
                                      solver="exact", **kw)[0]  # (b·30, 1, dx)
            out.append(self.x_norm.inverse(pred.double().numpy()).reshape(b, HORIZON, -1))
        return np.concatenate(out)

    @torch.no_grad()
    def posterior_std(self, x: np.ndarray, u: np.ndarray, p: np.ndarray, chunk: int = 256,
                      context: int = CONTEXT) -> np.ndarray:
        """Per window the embedding's posterior std averaged over its dimensions, ``(W, 1)``, from
        ``identify`` on the last ``context`` context steps; NaN where the model has no posterior
        (no embedding, E = 0, or the oracle's point mass, a log-variance of -inf)."""
        out, lo_ctx = [], CONTEXT - context
        for lo in range(0, len(x), chunk):
            xt, ut, kw = self.tensors(x[lo:lo + chunk], u[lo:lo + chunk], p[lo:lo + chunk])
            logvar = self.model.identify(xt[:, lo_ctx:CONTEXT], ut[:, lo_ctx:CONTEXT], **kw).d_logvar.double()
            if logvar.shape[-1] == 0 or bool(torch.isneginf(logvar).all()):
                out.append(np.full((len(xt), 1), np.nan))
            else:
                out.append(torch.exp(0.5 * logvar).mean(dim=-1, keepdim=True).numpy())
        return np.concatenate(out)


def rmse_report(pred_n: np.ndarray, target_n: np.ndarray, features: list[str]) -> dict[str, Any]:
    """RMSE overall, per feature and per step of normalised ``pred_n``/``target_n`` (W, H, dx)."""
    sq = (pred_n - target_n) ** 2
    return dict(rmse=float(np.sqrt(sq.mean())),
                rmse_per_feature={f: float(v) for f, v in zip(features, np.sqrt(sq.mean(axis=(0, 1))))},
                rmse_per_step=[float(v) for v in np.sqrt(sq.mean(axis=(0, 2)))])


def measure_latency(runner: _Runner, x: np.ndarray, u: np.ndarray, p: np.ndarray,
                    solvers: Sequence[str] = SOLVERS, batches: Sequence[int] = LATENCY_BATCHES,
                    repeats: int = 15, windows: int = 8) -> dict[str, dict[str, float | None]]:
    """Milliseconds of :meth:`_Runner.identify_predict` per solver and batch.

    A batch of ``b > 1`` windows is timed as the best of ``repeats`` calls (``max(3, repeats // 3)``
    above 16 windows). Batch 1 is timed on each of the first ``windows`` windows, best of
    ``max(3, repeats // 3)`` calls each, and their median is reported: the adaptive ``dopri5``'s
    cost depends on the window (one stiff identified system can take ten times the steps of the
    next), so a single window misleads.
    """
    out: dict[str, dict[str, float | None]] = {}
    for solver in solvers:
        out[solver] = {}
        for b in batches:
            starts = range(min(windows, len(x))) if b == 1 else range(1)
            n = repeats if 1 < b <= 16 else max(3, repeats // 3)
            best = []
            try:
                for s in starts:
                    idx = (s + np.arange(b)) % len(x)
                    xt, ut, kw = runner.tensors(x[idx], u[idx], p[idx])
                    runner.identify_predict(xt, ut, kw, solver)  # warm-up
                    times = []
                    for _ in range(n):
                        t0 = time.perf_counter()
                        runner.identify_predict(xt, ut, kw, solver)
                        times.append(time.perf_counter() - t0)
                    best.append(min(times))
            except (ValueError, NotImplementedError, KeyError, RuntimeError):
                out[solver][f"batch_{b}"] = None
                continue
            out[solver][f"batch_{b}"] = round(1000.0 * float(np.median(best)), 3)
    return out


def check_contexts(contexts: Sequence[int]) -> list[int]:
    """The window lengths K of ``contexts`` (each an integer in 1..30, duplicates dropped, order kept);
    :class:`BenchmarkError` naming ``context`` otherwise."""
    out: list[int] = []
    for k in contexts:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= int(k) <= CONTEXT:
            raise BenchmarkError(f"context length {k!r} must be an integer from 1 to {CONTEXT}")
        if int(k) not in out:
            out.append(int(k))
    if not out:
        raise BenchmarkError(f"give at least one context length (1 to {CONTEXT})")
    return out


def by_context(runners: dict[str, _Runner], x: np.ndarray, u: np.ndarray, p: np.ndarray, contexts: Sequence[int],
               system: str | None, target_n: np.ndarray, features: list[str], dist: Any = None) -> dict[str, Any]:
    """``{str(K): {name: {"rmse", "rmse_one_step", "posterior_std"}}}`` (:data:`MEASURE_BY_CONTEXT`):
    per window length K every model identifies from ``x[:, 30-K:30], u[:, 30-K:30]`` and predicts
    ``x[:, 31:61]`` from ``x[:, 30]`` (open loop and one step, in the main model's units as the
    default rows, so K = 30 gives their figures); the physics rows fit the same K-step window
    (:mod:`vcnode.evaluate.physics`). ``rmse_one_step`` is None for a model that cannot start from a
    true state, ``posterior_std`` None for a row without a posterior."""
    from functools import partial

    def rmse(raw_n: np.ndarray) -> float:
        return rmse_report(raw_n, target_n, features)["rmse"]

    ref = next(iter(runners.values()))
    out: dict[str, Any] = {}
    for k in contexts:
        rows: dict[str, Any] = {}
        for name, runner in runners.items():
            open_raw = _on_ranks(partial(runner.predict_raw, context=k), x, u, p, dist)
            one = None
            if getattr(runner.model, "predicts_from_x0", True):
                one_raw = _on_ranks(partial(runner.predict_one_step_raw, context=k), x, u, p, dist)
                one = rmse(ref.x_norm.transform(one_raw))
            std = _on_ranks(partial(runner.posterior_std, context=k), x, u, p, dist)
            rows[name] = dict(rmse=rmse(ref.x_norm.transform(open_raw)), rmse_one_step=one,
                              posterior_std=None if np.isnan(std).all() else float(std.mean()))
        if system in PHYSICS_FAMILIES:
            for name, (open_raw, one_raw) in physics_predictions(x, u, system, context=k).items():
                rows[name] = dict(rmse=rmse(ref.x_norm.transform(open_raw)),
                                  rmse_one_step=rmse(ref.x_norm.transform(one_raw)), posterior_std=None)
        out[str(k)] = rows
    return out


#: windows per shard of a ``torchrun`` job: a multiple of the prediction chunks (256 and 64), so every
#: window is predicted in the same batch as in one process and the sums are the same to the bit
SHARD_WINDOWS = 256


def _on_ranks(predict, x: np.ndarray, u: np.ndarray, p: np.ndarray, dist: Any) -> np.ndarray:
    """``predict(x, u, p)`` of all windows, each rank computing its blocks of :data:`SHARD_WINDOWS`
    (``vcnode.train.distributed.my_share``) and every rank receiving them all, in window order."""
    if dist is None or not dist.distributed:
        return predict(x, u, p)
    from vcnode.train.distributed import all_gather_objects, my_share

    mine = {lo: predict(x[lo:hi], u[lo:hi], p[lo:hi]) for lo, hi in my_share(len(x), dist, SHARD_WINDOWS)}
    merged: dict[int, np.ndarray] = {}
    for part in all_gather_objects(dist, mine, "merging predictions"):
        merged.update(part)
    return np.concatenate([merged[lo] for lo in sorted(merged)])


def run_identify_benchmark(
    model: str | Path,
    episodes: int = 1000,
    seed: int = 12345,
    baselines: Sequence[str] | None = None,
    models_dir: str | Path = ASSETS_MODELS,
    solvers: Sequence[str] = SOLVERS,
    latency: bool = True,
    repeats: int = 15,
    rrd: str | Path | None = None,
    rrd_windows: int = 4,
    dist: Any = None,
    contexts: Sequence[int] | None = None,
) -> dict[str, Any] | None:
    """Run the benchmark of the module docstring for checkpoint ``model`` and the baselines found
    under ``models_dir`` (``baselines``: kinds/folder names to keep; None = all; [] = none).
    ``rrd``: also write a Rerun recording there (``rrd_windows`` windows of truth and predictions).
    ``dist``: this process's rank in a ``torchrun`` job (``vcnode.train.distributed.Dist``): the
    ranks share the predictions (:data:`SHARD_WINDOWS` windows at a time) and rank 0 alone times
    the latencies, writes ``rrd`` and returns the result (the same as one process's but for the
    timings); the other ranks return None.
    ``contexts``: window lengths K (each 1..30) for ``by_context`` (see :func:`by_context`); None:
    the default result alone.
    Raises :class:`BenchmarkError` or ``CheckpointError`` with one readable message."""
    main_rank = dist is None or dist.is_main
    t_start = time.perf_counter()
    if rrd is not None:
        from vcnode.recording.log_eval import check_eval_path
        from vcnode.recording.session import RecordingError

        try:
            rrd = check_eval_path(rrd)
        except RecordingError as exc:
            raise BenchmarkError(f"rrd: {exc}") from None
        if rrd_windows < 0:
            raise BenchmarkError(f"rrd_windows must be at least 0, got {rrd_windows}")
    if not isinstance(episodes, int) or episodes <= 0:
        raise BenchmarkError(f"episodes must be a positive integer, got {episodes!r}")
    if seed < 0:
        raise BenchmarkError(f"seed must be non-negative, got {seed}")
    contexts = None if contexts is None else check_contexts(contexts)
    bad = sorted(set(solvers) - set(SOLVERS))
    if bad:
        raise BenchmarkError(f"unknown solver(s) {bad}; choose from {', '.join(SOLVERS)}")
    main_dir = resolve_checkpoint(model)
    main = load_checkpoint(main_dir)
    others = [] if baselines is not None and len(baselines) == 0 else discover_baselines(
        main_dir, main, Path(models_dir), baselines)
    x, u, p, used = heldout_windows(main, episodes, seed)
    features = FEATURES.get(main.system or "", [f"x{i}" for i in range(x.shape[-1])])
    ref = _Runner(main)
    target_n = ref.x_norm.transform(x[:, CONTEXT + 1:])
    hold_n = np.repeat(ref.x_norm.transform(x[:, CONTEXT:CONTEXT + 1]), HORIZON, axis=1)
    hold_one_n = ref.x_norm.transform(x[:, CONTEXT:CONTEXT + HORIZON])

    def both(open_raw: np.ndarray, one_raw: np.ndarray) -> dict[str, Any]:
        report = rmse_report(ref.x_norm.transform(open_raw), target_n, features)
        report["one_step"] = rmse_report(ref.x_norm.transform(one_raw), target_n, features)
        return report

    models: dict[str, Any] = {}
    keep = min(len(x), rrd_windows) if rrd is not None else 0
    recorded: dict[str, np.ndarray] = {}
    runners: dict[str, _Runner] = {}
    for folder, loaded in [(main_dir, main)] + [(f, load_checkpoint(f)) for f in others]:
        runner = ref if loaded is main else _Runner(loaded)
        name = folder.name if folder.name not in ("best", "last") else f"{folder.parent.name}/{folder.name}"
        runners[name] = runner
        pred_raw = _on_ranks(runner.predict_raw, x, u, p, dist)
        recorded[name] = pred_raw[:keep]
        if getattr(runner.model, "predicts_from_x0", True):
            entry: dict[str, Any] = dict(path=str(folder), kind=loaded.kind,
                                         **both(pred_raw, _on_ranks(runner.predict_one_step_raw, x, u, p, dist)))
        else:  # the model cannot start from a true state: no one-step measure
            entry = dict(path=str(folder), kind=loaded.kind,
                         **rmse_report(ref.x_norm.transform(pred_raw), target_n, features), one_step=None)
        entry["latency_ms"] = (measure_latency(runner, x, u, p, solvers, LATENCY_BATCHES, repeats)
                               if latency and main_rank else {})
        models[name] = entry
    physics = ({name: both(*pred) for name, pred in physics_predictions(x, u, main.system).items()}
               if main.system in PHYSICS_FAMILIES else {})
    rows = {**models, **physics}
    rmse = {name: m["rmse"] for name, m in rows.items()}
    rmse_one = {name: None if m["one_step"] is None else m["one_step"]["rmse"] for name, m in rows.items()}
    hold = float(np.sqrt(((hold_n - target_n) ** 2).mean()))
    rmse["hold"] = hold
    rmse_one["hold"] = float(np.sqrt(((hold_one_n - target_n) ** 2).mean()))
    result = dict(model=str(main_dir), kind=main.kind, system=main.system, episodes=int(len(x)), seed=int(seed),
                  context=CONTEXT, horizon=HORIZON, features=features, measure=MEASURE,
                  measure_one_step=MEASURE_ONE_STEP, data=used, rmse=rmse, rmse_one_step=rmse_one,
                  models=models, physics=physics, hold_rmse=hold, threads=torch.get_num_threads(), torch=torch.__version__,
                  wall_time_s=round(time.perf_counter() - t_start, 2), rrd=None if rrd is None else str(rrd))
    if contexts is not None:
        result["by_context"] = by_context(runners, x, u, p, contexts, main.system, target_n, features, dist)
        result["measure_by_context"] = MEASURE_BY_CONTEXT
        result["wall_time_s"] = round(time.perf_counter() - t_start, 2)
    if not main_rank:
        return None
    if rrd is not None:
        from vcnode.recording.log_eval import record_identify_eval
        from vcnode.systems import get_system

        try:
            names = list(get_system(main.system).param_names)
        except Exception:  # a system without a registered class: windows without parameters
            names = []
        record_identify_eval(rrd, result, x[:keep], recorded, p[:keep], names[: p.shape[1]])
    return result


def _num(v: float | None) -> str:
    """A 9-wide RMSE cell: 5 decimals, or 2 significant digits below 1e-4, or '-'."""
    if v is None:
        return f"{'-':>9}"
    return f"{v:>9.5f}" if v >= 1e-4 or v == 0 else f"{v:>9.1e}"


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of :func:`run_identify_benchmark`'s result."""
    solvers = [s for s in SOLVERS if any(s in m["latency_ms"] for m in result["models"].values())]
    head = f"{'model':<34} {'kind':<10} {'RMSE 30':>9} {'1-step':>9}"
    for s in solvers:
        head += f" {s + ' b1':>11} {s + ' b256':>12}"
    lines = [f"identification on {result['episodes']} held-out {result['system']} instances (seed {result['seed']}); "
             f"RMSE in min-max units over {', '.join(result['features'])}, 30 steps open loop and one step "
             f"from the true state; latency ms, {result['threads']} thread(s)",
             head]
    for name, m in result["models"].items():
        row = f"{name:<34} {m['kind']:<10} {_num(m['rmse'])} {_num(m['one_step'] and m['one_step']['rmse'])}"
        for s in solvers:
            lat = m["latency_ms"].get(s, {})
            for b, w in (("batch_1", 11), ("batch_256", 12)):
                v = lat.get(b)
                row += f" {'-' if v is None else f'{v:.2f}':>{w}}"
        lines.append(row)
    for name, m in result.get("physics", {}).items():
        lines.append(f"{name:<34} {'physics':<10} {_num(m['rmse'])} {_num(m['one_step']['rmse'])}")
    lines.append(f"{'hold (x[30] / x[30+k] repeated)':<34} {'-':<10} {_num(result['hold_rmse'])} "
                 f"{_num(result['rmse_one_step']['hold'])}")
    return "\n".join(lines)


def format_context_table(result: dict[str, Any]) -> str:
    """A plain-text table of ``result["by_context"]``: one row per (model or physics row, K)."""
    kinds = {name: m["kind"] for name, m in result["models"].items()}
    lines = [f"by window length K (identified from x[30-K:30], u[30-K:30]; the same {result['episodes']} windows): "
             "RMSE in min-max units, 30 steps open loop and one step; posterior std of the embedding, mean "
             "over its dimensions and the windows",
             f"{'model':<34} {'kind':<10} {'K':>3} {'RMSE 30':>9} {'1-step':>9} {'post. std':>9}"]
    rows: dict[str, list[str]] = {}
    for k, by_name in result["by_context"].items():
        for name, m in by_name.items():
            rows.setdefault(name, []).append(
                f"{name:<34} {kinds.get(name, 'physics'):<10} {k:>3} {_num(m['rmse'])} {_num(m['rmse_one_step'])} "
                f"{_num(m['posterior_std'])}")
    for name_rows in rows.values():
        lines.extend(name_rows)
    return "\n".join(lines)


__all__ = ["ASSETS_MODELS", "BenchmarkError", "LATENCY_BATCHES", "MEASURE", "MEASURE_BY_CONTEXT", "SOLVERS",
           "by_context", "check_contexts", "discover_baselines", "format_context_table", "format_table", "heldout_windows", "measure_latency", "resolve_checkpoint", "rmse_report",
           "run_identify_benchmark"]
