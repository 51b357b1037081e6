"""The training loop: ELBO with decaying teacher forcing, noise, Adam, validation, checkpoints.

``train(config, data_paths, out_dir)`` does, for ``config.epochs × config.steps_per_epoch``
steps or until ``config.minutes`` of training wall time (whichever comes first):

1. seeds ``torch``/``numpy`` with ``config.seed``; loads and normalises the data, split by
   instance (:mod:`vcnode.train.data`);
2. each step draws ``batch_size`` random windows of 61 steps from the training instances and
   minimises ``model.training_loss(x, u, teacher_forcing=tf(p), generator, noise_std)``
   (negative ELBO with prior N(0, I); random rollout starts and input noise happen inside),
   with Adam, warm-up + cosine learning rate and gradient clipping (:mod:`vcnode.train.config`);
   with ``random_context`` each batch part's loss identifies from the last K ~ U{1..30} context
   steps (:func:`context_steps`, drawn from the part's generator);
   the batch is cut into ``batch_parts`` equal parts whose losses draw from their own
   generators seeded by (seed, step, part) and are averaged, so a ``torchrun`` job whose ranks
   each compute a share of the parts (``DistributedDataParallel``, :mod:`vcnode.train.distributed`)
   trains the same model as one process;
3. after each epoch validates on fixed windows of the held-out instances: the loss terms with
   no teacher forcing and no noise, and ``val_rmse``, the RMSE of the 30-step prediction from
   ``x[30]`` under ``u[30:60]`` against ``x[31:61]`` (normalised units, over all observation
   features, steps and windows; posterior mean, ``exact`` solver);
4. writes ``out_dir/last/`` (checkpoint + optimiser + ``train_state.json``) every epoch and
   ``out_dir/best/`` (checkpoint) whenever ``val_rmse`` improves. ``resume=True`` continues from
   ``out_dir/last/`` at the saved step with the saved optimiser and RNG states.

Ctrl-C or SIGTERM stops after the current step and still saves (on every rank at the same step:
the ranks agree on stopping and on the elapsed time before each step). Rank 0 alone validates,
logs and writes; the windows come from ``.npz`` files in memory or are streamed from a sharded
folder (:mod:`vcnode.train.data`).
"""

from __future__ import annotations

import json
import math
import os
import platform
import shlex
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from vcnode.data.windows import CONTEXT, HORIZON
from vcnode.models.base import Model
from vcnode.models.checkpoint import load_checkpoint, save_checkpoint
from vcnode.models.registry import MODEL_KINDS
from vcnode.train.allocator import keep_freed_memory
from vcnode.train.config import TrainConfig
from vcnode.train.data import TrainData, draw_windows, fixed_windows, load_training_data, sample_from
from vcnode.train.distributed import (Dist, all_reduce, barrier, is_lost_peer, lost_rank, my_parts, part_generator,
                                      wrap_ddp)
from vcnode.train.resume import TrainState, load_training_state, read_train_state, save_training_state

BEST, LAST = "best", "last"
#: give up after this many consecutive non-finite losses
MAX_BAD_STEPS = 50


def kept_name(epoch: int) -> str:
    """Directory name of the snapshot kept after ``epoch`` (``keep_every``): ``epoch-007``."""
    return f"epoch-{int(epoch):03d}"


class TrainError(Exception):
    """Training cannot start or continue; the message says why."""


@dataclass
class TrainResult:
    """What a run produced: the directories and the final state (``state.history`` per epoch)."""

    best_dir: Path
    last_dir: Path
    state: TrainState
    stopped_by: str
    """``"epochs"``, ``"minutes"`` or ``"interrupt"``"""


# --- schedules ------------------------------------------------------------------------------
def progress(step: int, elapsed_s: float, config: TrainConfig) -> float:
    """Training progress in [0, 1]: the larger of the step and time-budget fractions."""
    p = step / max(1, config.total_steps)
    if config.minutes is not None:
        p = max(p, elapsed_s / (60.0 * config.minutes))
    return min(1.0, max(0.0, p))


def teacher_forcing(p: float, config: TrainConfig) -> float:
    """Linear decay ``tf_start -> tf_end`` over the first ``tf_decay`` of progress."""
    frac = min(1.0, p / config.tf_decay)
    return float(config.tf_start + (config.tf_end - config.tf_start) * frac)


def learning_rate(step: int, p: float, config: TrainConfig) -> float:
    """Linear warm-up over ``warmup_steps`` (at most a tenth of all steps), then cosine
    ``lr -> lr_final`` over progress."""
    cosine = config.lr_final + 0.5 * (config.lr - config.lr_final) * (1.0 + math.cos(math.pi * p))
    warmup = min(config.warmup_steps, config.total_steps // 10)
    if warmup > 0 and step < warmup:
        return cosine * (step + 1) / warmup
    return cosine


def context_steps(generator: torch.Generator) -> int:
    """A batch part's context length K ~ U{1..CONTEXT} (``TrainConfig.random_context``), the first
    draw of that part's loss generator."""
    return int(torch.randint(1, CONTEXT + 1, (1,), generator=generator, device=generator.device).item())


# --- building -------------------------------------------------------------------------------
def resolve_kind(kind: str) -> str:
    """The registry key for a CLI name (``cnode-vae`` and ``cnode_vae`` both work)."""
    if kind in MODEL_KINDS:
        return kind
    alt = kind.replace("-", "_")
    if alt in MODEL_KINDS:
        return alt
    raise TrainError(f"unknown model kind {kind!r}; choose one of {', '.join(sorted(MODEL_KINDS))}")


def needs_params(model: Model) -> bool:
    """True for models fed the true physical parameters (the oracle)."""
    return bool(getattr(model, "needs_params", False))


def trains_on_params(model: Model) -> bool:
    """True for models whose *training loss* needs the true parameters: the oracle, and VCNODETI
    with its privileged-parameter term (``param_weight > 0``; it identifies from the window alone)."""
    return needs_params(model) or bool(getattr(model, "trains_on_params", False))


def param_normalisation(system: str, p_train: torch.Tensor) -> dict[str, Any]:
    """``param_dim``, ``param_center``, ``param_scale`` of a system's parameters: its nominal ± 30 %
    (the data's mean and std where a nominal is 0)."""
    from vcnode.systems import get_system

    nominal = np.asarray(get_system(system).nominal, dtype=np.float64)
    p = p_train.double().numpy()
    center = np.where(nominal != 0, nominal, p.mean(0))
    scale = np.where(nominal != 0, 0.3 * np.abs(nominal), p.std(0) + 1e-6)
    return dict(param_dim=int(p.shape[1]), param_center=center.tolist(), param_scale=scale.tolist())


#: model settings a fine-tune (``--init-from``) may change: each only adds a part that starts
#: neutral (a loss term's head, or an input path whose last layer is zero), so the result starts
#: as the checkpoint's model
FINE_TUNE_OPTIONS = ("param_weight", "context_lsq")


def with_fine_tune_options(model: Model, options: dict[str, Any], data: TrainData) -> Model:
    """``model`` (a loaded checkpoint) with ``options`` (keys of :data:`FINE_TUNE_OPTIONS`) set:
    the same weights plus fresh parts where the checkpoint had none. Switching ``context_lsq``
    off again would drop trained weights, so it is refused."""
    import dataclasses

    cfg = model.config
    fields = {f.name for f in dataclasses.fields(cfg)}
    changes = {k: v for k, v in options.items() if k in FINE_TUNE_OPTIONS and getattr(cfg, k, None) != v}
    missing_fields = sorted(set(changes) - fields)
    if missing_fields:
        raise TrainError(f"model kind {model.kind!r} has no setting {missing_fields[0]!r}")
    if not changes:
        return model
    if getattr(cfg, "context_lsq", False) and changes.get("context_lsq") is False:
        raise TrainError("--init-from: this checkpoint reads the window's fit (context_lsq); it cannot be switched off")
    if changes.get("param_weight", 0) > 0 and not cfg.param_dim:
        changes.update(param_normalisation(data.system, data.p_train))
    new = type(model)(dataclasses.replace(cfg, **changes))
    missing, unexpected = new.load_state_dict(model.state_dict(), strict=False)
    added = ("param_head.", "fit_net.")
    if unexpected or any(not k.startswith(added) for k in missing):
        raise TrainError(f"cannot apply {sorted(changes)} to this checkpoint (missing {missing}, unexpected {unexpected})")
    return new


def build_model(config: TrainConfig, data: TrainData) -> Model:
    """The model of ``config.model`` sized for ``data``. ``model_overrides`` set the fields the
    kind's config has (others, e.g. ``latent_dim`` for ``cnode``, do not apply and are skipped).
    The parameter normalisation of the oracle and of VCNODETI's parameter term is
    :func:`param_normalisation` (the system's nominal ± 30 %)."""
    import dataclasses

    config_cls, model_cls = MODEL_KINDS[resolve_kind(config.model)]
    fields = {f.name for f in dataclasses.fields(config_cls)}
    values: dict[str, Any] = dict(obs_dim=data.obs_dim, action_dim=data.action_dim, dt=data.dt,
                                  context_len=CONTEXT, horizon=HORIZON)
    if "param_center" in fields and (getattr(model_cls, "needs_params", False)
                                     or config.model_overrides.get("param_weight", 0) > 0):
        values.update(param_normalisation(data.system, data.p_train))
    values.update(config.model_overrides)
    try:
        return model_cls(config_cls(**{k: v for k, v in values.items() if k in fields}))
    except (TypeError, ValueError) as exc:
        raise TrainError(f"cannot build model {config.model!r}: {exc}") from None


def generate_command(source: dict[str, Any]) -> str:
    """The command that reproduces a dataset file, from its config: the recorded ``command``
    of a collected file (``vcnode-app collect``), else the ``vcnode-app generate`` call."""
    c = source.get("config") or {}
    if c.get("command"):
        return str(c["command"])
    parts = ["vcnode-app", "generate", str(c.get("system", "?")), "--episodes", str(c.get("episodes")),
             "--steps", str(c.get("steps")), "--seed", str(c.get("seed")), "--actions", str(c.get("actions")),
             "--start", str(c.get("start"))]
    if c.get("randomize") is False:
        parts.append("--nominal")
    if c.get("params", "normal") != "normal":
        parts += ["--params", str(c["params"])]
    if c.get("feedback", "none") != "none":
        parts += ["--feedback", str(c["feedback"])]
    if source.get("shard_episodes"):
        parts += ["--shard-episodes", str(source["shard_episodes"])]
    parts += ["--out", source["path"]]
    return " ".join(shlex.quote(p) for p in parts)


# --- validation -----------------------------------------------------------------------------
@torch.no_grad()
def validate(model: Model, x: torch.Tensor, u: torch.Tensor, seed: int, params: torch.Tensor | None = None,
             chunk: int = 256) -> dict[str, float]:
    """Loss terms (no teacher forcing, no noise, fixed random starts) and ``rmse`` of the
    30-step prediction on windows ``x (W, 61, dx)``, ``u (W, 61, du)``, normalised units.
    ``params (W, P)``: raw physical parameters per window, passed to the oracle only."""
    was_training = model.training
    model.eval()
    device = next(iter(model.parameters()), torch.zeros(0)).device
    x, u = x.to(device), u.to(device)
    params = None if params is None else params.to(device)
    gen = torch.Generator(device=device).manual_seed(int(seed) + 104729)
    sums: dict[str, float] = {}
    sq, count = 0.0, 0
    for lo in range(0, x.shape[0], chunk):
        xb, ub = x[lo:lo + chunk], u[lo:lo + chunk]
        kw = dict(params=params[lo:lo + chunk]) if needs_params(model) else {}
        loss_kw = dict(params=params[lo:lo + chunk]) if trains_on_params(model) else {}
        out = model.training_loss(xb, ub, teacher_forcing=0.0, generator=gen, noise_std=0.0, **loss_kw)
        for key, value in out.items():
            sums[key] = sums.get(key, 0.0) + float(value) * xb.shape[0]
        pred = model.predict(xb[:, :CONTEXT], ub[:, :CONTEXT], xb[:, CONTEXT], ub[:, CONTEXT:CONTEXT + HORIZON],
                             samples=0, solver="exact", **kw)[0]
        sq += float(((pred - xb[:, CONTEXT + 1:]) ** 2).sum())
        count += pred.numel()
    model.train(was_training)
    metrics = {key: value / x.shape[0] for key, value in sums.items()}
    metrics["rmse"] = math.sqrt(sq / max(1, count))
    return metrics


# --- the loop -------------------------------------------------------------------------------
class _StopFlag:
    """Set by SIGTERM/SIGINT so the loop stops after the current step and saves."""

    def __init__(self) -> None:
        self.raised = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> "_StopFlag":
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread
                pass
        return self

    def _handler(self, signum, frame) -> None:  # noqa: ANN001
        self.raised = True

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _init_checkpoint(config: TrainConfig) -> tuple[Model, Any, dict[str, Any]]:
    """The model, observation normaliser and card record of ``config.init_from`` (fine-tuning):
    the record holds its path, verified weights hash and its own training (steps, seconds,
    commands). Raises ``TrainError`` when it is of another kind or another system."""
    from vcnode.models.checkpoint import normalizers_from_dict

    loaded = load_checkpoint(config.init_from)
    kind_cls = MODEL_KINDS[resolve_kind(config.model)][1]
    if type(loaded.model) is not kind_cls:
        raise TrainError(f"--init-from {config.init_from} holds a {type(loaded.model).__name__}, not {config.model!r}")
    if loaded.system not in (None, config.system):
        raise TrainError(f"--init-from {config.init_from} was trained on {loaded.system!r}, not {config.system!r}")
    cfg = loaded.model.config
    x_norm, _ = normalizers_from_dict(loaded.normalizer, int(cfg.obs_dim), int(cfg.action_dim))
    t = loaded.card.get("training", {})
    record = dict(path=str(config.init_from), weights_sha256=loaded.config.get("weights_sha256"),
                  steps=t.get("total_steps", t.get("steps")), time_s=t.get("total_time_s", t.get("time_s")),
                  commands=loaded.card.get("commands"))
    return loaded.model, x_norm, record


def _card(config: TrainConfig, data: TrainData, state: TrainState, stopped_by: str, command: str | None,
          metrics: dict[str, float], init_record: dict[str, Any] | None = None,
          dist: Dist | None = None) -> dict[str, Any]:
    return dict(
        system=data.system,
        model_kind=config.model,
        seed=config.seed,
        commands=dict(data=[generate_command(s) for s in data.sources], train=command),
        data=dict(files=data.sources, train_instances=int(len(data.train_idx)), val_instances=int(len(data.val_idx)),
                  steps_per_episode=data.n_steps, dt=data.dt, streamed=data.streamed,
                  normalisation=("min-max per feature: the --init-from checkpoint's statistics" if init_record
                                 else "min-max per feature on the training instances") + "; actions by the control limits"),
        train_config=config.to_dict(),
        init_from=init_record,
        training=dict(steps=state.step, epochs=state.epoch, time_s=round(state.elapsed_s, 1), stopped_by=stopped_by,
                      machine=f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores".strip(),
                      threads=torch.get_num_threads(), torch=torch.__version__,
                      **(dist or Dist()).describe()),
        metrics=dict(metrics, best_val_rmse=None if math.isinf(state.best_val_rmse) else state.best_val_rmse,
                     best_epoch=state.best_epoch,
                     measure="val_rmse: RMSE of the 30-step prediction, min-max normalised units, all observation "
                             "features, held-out instances"),
        history=state.history,
    )


class _LossModule(torch.nn.Module):
    """The training loss of a step as a module's ``forward`` (what ``DistributedDataParallel``
    wraps): the mean over this rank's batch parts of ``model.training_loss``, each part with its
    own generator; ``objective`` is the loss plus the KL warm-up's correction (what is minimised)."""

    def __init__(self, model: Model) -> None:
        super().__init__()
        self.model = model

    def forward(self, parts: list[dict[str, Any]], teacher_forcing: float, noise_std: float,
                kl_scale: float) -> dict[str, torch.Tensor]:
        totals: dict[str, torch.Tensor] = {}
        beta = getattr(self.model.config, "beta", None)
        for part in parts:
            out = self.model.training_loss(part["x"], part["u"], teacher_forcing=teacher_forcing,
                                           generator=part["generator"], noise_std=noise_std, **part["kw"])
            objective = out["loss"]
            if kl_scale != 1.0 and beta is not None and "kl" in out:
                objective = objective + (beta * kl_scale - beta) * out["kl"]
            for key, value in dict(out, objective=objective).items():
                totals[key] = totals[key] + value if key in totals else value
        return {key: value / len(parts) for key, value in totals.items()}


def _unused_parameters(model: Model, data: TrainData, config: TrainConfig) -> bool:
    """Whether a loss leaves some trainable parameter without a gradient (probed on two windows with
    a throw-away generator; the model's gradients are cleared again)."""
    gen = torch.Generator().manual_seed(0)
    xb, ub, inst = sample_from(data.train, 2, gen)
    device = next(model.parameters()).device
    kw = dict(params=data.p_train[inst].to(device)) if trains_on_params(model) else {}
    out = model.training_loss(xb.to(device), ub.to(device), teacher_forcing=0.5,
                              generator=torch.Generator(device=device).manual_seed(0), noise_std=config.noise_std, **kw)
    out["loss"].backward()
    unused = any(p.grad is None for p in model.parameters() if p.requires_grad)
    model.zero_grad(set_to_none=True)
    return unused


def _resolve_parts(config: TrainConfig, dist: Dist, resumed: bool, say: Callable[[str], None]) -> TrainConfig:
    """``config`` with a ``batch_parts`` the ranks can share: a new run on N ranks with the default
    1 cuts the batch in N (another number N does not divide is refused); a resumed run whose parts
    N does not divide is re-cut in N (its loss draws then change; said in the log)."""
    import dataclasses

    parts = config.batch_parts
    if parts % dist.world_size == 0:
        return config
    if not resumed and parts != 1:
        raise TrainError(f"batch_parts {parts} cannot be shared by {dist.world_size} ranks; use a multiple of "
                         f"{dist.world_size}")
    if resumed:
        say(f"the saved run cut its batch into {parts} parts, which {dist.world_size} ranks cannot share: re-cut "
            f"into {dist.world_size} (the loss draws change from here on)")
    parts = dist.world_size
    if config.batch_size % parts:
        raise TrainError(f"batch_size {config.batch_size} cannot be shared by {dist.world_size} ranks; "
                         f"use a multiple of {dist.world_size}")
    return dataclasses.replace(config, batch_parts=parts)


def train(
    config: TrainConfig,
    data_paths: Sequence[str | os.PathLike] | None,
    out_dir: str | os.PathLike,
    *,
    resume: bool = False,
    show_progress: bool = True,
    command: str | None = None,
    log: Callable[[str], None] | None = None,
    extend: dict[str, Any] | None = None,
    dist: Dist | None = None,
    verify_data: bool = True,
) -> TrainResult:
    """Train (or with ``resume`` continue) a model; see the module docstring. ``data_paths`` may
    be None when resuming (the saved ones are used). ``command`` is recorded in the model card.
    A resumed run keeps its saved settings except ``epochs`` and ``minutes``: those of ``extend``
    when given (e.g. only what a user set), else those of ``config``.

    ``dist``: this process's rank in a ``torchrun`` job (:func:`vcnode.train.distributed.init_distributed`;
    None: one process on the CPU). Every rank runs this function on the same arguments; each
    computes its share of every batch (:mod:`vcnode.train.distributed`), rank 0 alone validates,
    logs, shows the bar and writes checkpoints. A run resumes on any number of ranks.
    ``verify_data``: check a sharded dataset's sha256 per shard first (``load_training_data``).
    Raises ``TrainError``/``DatasetError``/``ResumeError``/``CheckpointError`` with one readable line,
    and ``DistributedError`` when another rank is lost."""
    from tqdm import tqdm

    dist = dist or Dist()
    main = dist.is_main
    device = torch.device(dist.device)
    out = Path(out_dir)
    best_dir, last_dir = out / BEST, out / LAST
    saved: dict[str, Any] | None = None
    if resume:
        saved = read_train_state(last_dir)
        old = TrainConfig.from_dict(saved["train_config"])
        # a resumed run keeps its settings; only the budget (epochs, minutes) may be extended
        budget = dict(epochs=config.epochs, minutes=config.minutes) if extend is None else dict(extend)
        unknown = sorted(set(budget) - {"epochs", "minutes"})
        if unknown:
            raise TrainError(f"a resumed run can only change epochs and minutes, not {unknown}")
        config = TrainConfig.from_dict(dict(old.to_dict(), **budget))
        data_paths = list(data_paths) if data_paths else list(saved.get("data_paths", []))
    if not data_paths:
        raise TrainError("no --data file given")
    try:
        config.validate()
    except ValueError as exc:
        raise TrainError(str(exc)) from None
    config.model = resolve_kind(config.model)
    say = (log or (lambda msg: tqdm.write(msg, file=sys.stderr))) if main else (lambda msg: None)
    config = _resolve_parts(config, dist, saved is not None, say)

    torch.set_num_threads(max(1, min(2, config.threads)))
    if device.type == "cpu":
        keep_freed_memory()  # the step's large temporaries reuse warm pages (allocator.py)
    torch.manual_seed(config.seed)
    np.random.seed(config.seed)
    base = _init_checkpoint(config) if saved is None and config.init_from else None
    data = load_training_data(data_paths, config.val_fraction, config.seed, system=config.system,
                              x_norm=None if base is None else base[1], verify=verify_data)
    if base is not None:
        init_record = base[2]
    elif saved is not None and config.init_from:  # a resumed fine-tune keeps the record made at its start
        init_record = json.loads((last_dir / "card.json").read_text()).get("init_from")
    else:
        init_record = None
    x_val, u_val, inst_val = fixed_windows(data.val, None, config.val_windows, config.seed)
    p_val = data.p_val[inst_val]
    batch_gen = torch.Generator().manual_seed(config.seed)
    rngs = {"batch": batch_gen}

    if saved is not None:
        model = load_checkpoint(last_dir).model
        if type(model) is not MODEL_KINDS[resolve_kind(config.model)][1]:
            raise TrainError(f"{last_dir} holds a {type(model).__name__}, not {config.model!r}")
        state = TrainState.from_dict(saved["state"])
    elif base is not None:
        model = with_fine_tune_options(base[0], config.model_overrides, data)
        state = TrainState()
    else:
        model = build_model(config, data)
        state = TrainState()
    if config.random_context and not getattr(model, "variable_context", False):
        raise TrainError(f"random_context: model kind {config.model!r} identifies from the full window only")
    model = model.float().to(device).train()
    params = [p for p in model.parameters() if p.requires_grad]
    trainable = bool(params)
    optimizer = torch.optim.Adam(params if trainable else [torch.nn.Parameter(torch.zeros(1, device=device))],
                                 lr=config.lr, weight_decay=config.weight_decay)
    if saved is not None:
        load_training_state(last_dir, optimizer, rngs)
    loss_module = _LossModule(model)
    unused = trainable and dist.distributed and _unused_parameters(model, data, config)
    step_loss = wrap_ddp(loss_module, dist, find_unused=unused) if trainable else loss_module
    part_size = config.batch_size // config.batch_parts
    mine = my_parts(config.batch_parts, dist)
    extra = dict(train_config=config.to_dict(), data_paths=[str(p) for p in data_paths])
    say(f"train {config.model} on {data.system}: {len(data.train_idx)} train / {len(data.val_idx)} val instances"
        f"{' (streamed)' if data.streamed else ''}, {sum(p.numel() for p in params)} parameters, from step "
        f"{state.step}" + (f"; {dist.world_size} ranks ({dist.backend}, {dist.device}), {len(mine)} of "
                           f"{config.batch_parts} batch parts each" if dist.distributed else ""))

    stopped_by = "epochs"
    metrics: dict[str, float] = {}
    bad = 0
    session_start = time.monotonic()
    base_elapsed = state.elapsed_s
    tty = sys.stderr.isatty()
    bar = tqdm(total=config.total_steps, initial=min(state.step, config.total_steps),
               disable=not (show_progress and main), desc=f"{config.model}/{data.system}", unit="step",
               dynamic_ncols=True, mininterval=0.5 if tty else 30.0, file=sys.stderr)
    running: dict[str, float] = {}

    def budget_left() -> bool:
        return config.minutes is None or state.elapsed_s < 60.0 * config.minutes

    def write(directory: Path, card: dict[str, Any], with_state: bool) -> None:
        save_checkpoint(directory, model, data.normalizer(), card, system=data.system)
        if with_state:
            save_training_state(directory, optimizer, state, extra, rngs)

    def end_epoch() -> None:
        nonlocal metrics
        state.epoch += 1
        if not main:  # rank 0 alone validates and writes; the others go on to the next step's collective
            return
        val = validate(model, x_val, u_val, config.seed, p_val)
        metrics = {f"val_{k}": v for k, v in val.items()}
        metrics.update({f"train_{k}": v for k, v in running.items()})
        row = dict(epoch=state.epoch, step=state.step, time_s=round(state.elapsed_s, 1),
                   lr=learning_rate(state.step, progress(state.step, state.elapsed_s, config), config),
                   tf=teacher_forcing(progress(state.step, state.elapsed_s, config), config), **metrics)
        state.history.append({k: (round(v, 6) if isinstance(v, float) else v) for k, v in row.items()})
        improved = val["rmse"] < state.best_val_rmse
        if improved:
            state.best_val_rmse, state.best_epoch = val["rmse"], state.epoch
        card = _card(config, data, state, stopped_by, command, metrics, init_record, dist)
        write(last_dir, card, True)
        if improved or not (best_dir / "weights.safetensors").exists():
            write(best_dir, card, False)
        if config.keep_every and state.epoch % config.keep_every == 0:
            write(out / kept_name(state.epoch), card, False)
        say(f"epoch {state.epoch} step {state.step} {state.elapsed_s:.0f}s: train loss {running.get('loss', float('nan')):.5f} "
            f"recon {running.get('recon', float('nan')):.5f} | val loss {val['loss']:.5f} recon {val['recon']:.5f} "
            f"kl {val['kl']:.3f} rmse {val['rmse']:.5f}{' *' if improved else ''}")

    with _StopFlag() as flag:
        steps_in_epoch = 0  # a resumed run starts a fresh epoch
        stop = False
        while True:
            # the ranks agree on stopping and on the elapsed time (the schedules' progress)
            agreed = all_reduce(dist, torch.tensor([float(flag.raised),
                                                    base_elapsed + time.monotonic() - session_start],
                                                   dtype=torch.float64), "max", f"at step {state.step}")
            stop, state.elapsed_s = bool(agreed[0] > 0), float(agreed[1])
            if state.step >= config.total_steps or not budget_left() or stop:
                break
            if not trainable:
                state.step = config.total_steps
                break
            p = progress(state.step, state.elapsed_s, config)
            tf, lr = teacher_forcing(p, config), learning_rate(state.step, p, config)
            for group in optimizer.param_groups:
                group["lr"] = lr
            instance, start = draw_windows(data.train.n_episodes, data.train.n_steps, config.batch_size, batch_gen)
            parts = []
            for j in mine:
                sl = slice(j * part_size, (j + 1) * part_size)
                xb, ub = data.train.gather(instance[sl], start[sl])
                kw = dict(params=data.p_train[instance[sl]].to(device)) if trains_on_params(model) else {}
                generator = part_generator(config.seed, state.step, j, device)
                if config.random_context:
                    kw["context_steps"] = context_steps(generator)
                parts.append(dict(x=xb.to(device), u=ub.to(device), kw=kw, generator=generator))
            kl_scale = min(1.0, p / config.kl_warmup) if config.kl_warmup > 0 else 1.0
            optimizer.zero_grad(set_to_none=True)
            try:
                out_terms = step_loss(parts, tf, config.noise_std, kl_scale)
                objective = out_terms.pop("objective")
                objective.backward()  # DDP: the gradients are averaged over the ranks here
            except RuntimeError as exc:
                if dist.distributed and is_lost_peer(exc):
                    raise lost_rank(dist, exc, f"at step {state.step}") from None
                raise
            names = sorted(out_terms)
            terms = all_reduce(dist, torch.stack([out_terms[k].detach().double().cpu() for k in names]), "sum",
                               f"at step {state.step}") / dist.world_size
            if not torch.isfinite(terms[names.index("loss")]):  # every rank sees the same mean, so all skip
                optimizer.zero_grad(set_to_none=True)
                bad += 1
                if bad >= MAX_BAD_STEPS:
                    raise TrainError(f"{bad} non-finite losses in a row at step {state.step}; lower --lr")
            else:
                bad = 0
                if config.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
                optimizer.step()
                for key, value in zip(names, terms.tolist()):
                    running[key] = value if key not in running else 0.95 * running[key] + 0.05 * value
            state.step += 1
            steps_in_epoch += 1
            state.elapsed_s = base_elapsed + time.monotonic() - session_start
            bar.update(1)
            bar.set_postfix(loss=f"{running.get('loss', float('nan')):.4f}", recon=f"{running.get('recon', float('nan')):.4f}",
                            kl=f"{running.get('kl', float('nan')):.2f}", tf=f"{tf:.2f}", lr=f"{lr:.1e}", refresh=False)
            if steps_in_epoch >= config.steps_per_epoch:
                end_epoch()
                steps_in_epoch = 0
        if stop:
            stopped_by = "interrupt"
        elif not budget_left() and state.step < config.total_steps:
            stopped_by = "minutes"
        if steps_in_epoch > 0 or state.epoch == 0 or not (last_dir / "train_state.json").exists():
            end_epoch()  # a partial epoch: validate and save so nothing is lost
        elif main:  # rewrite the cards with the final stop reason
            write(last_dir, _card(config, data, state, stopped_by, command, metrics, init_record, dist), True)
        barrier(dist, "after the last checkpoint")  # the others wait until rank 0 has written
    bar.close()
    say(f"stopped by {stopped_by} after {state.step} steps, {state.elapsed_s:.0f}s; best val rmse "
        f"{state.best_val_rmse:.5f} (epoch {state.best_epoch}); checkpoints in {best_dir} and {last_dir}")
    return TrainResult(best_dir, last_dir, state, stopped_by)


__all__ = ["FINE_TUNE_OPTIONS", "TrainError", "TrainResult", "build_model", "context_steps", "generate_command", "kept_name",
           "learning_rate", "needs_params", "param_normalisation", "progress", "resolve_kind", "teacher_forcing",
           "train", "trains_on_params", "validate", "with_fine_tune_options"]
