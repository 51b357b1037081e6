"""Data-parallel training over ``torchrun`` ranks: the process group, devices and batch shares.

``torchrun --nproc-per-node N -m vcnode.train ...`` starts N processes with ``RANK``,
``WORLD_SIZE``, ``LOCAL_RANK`` and a rendezvous in their environment;
:func:`init_distributed` joins them into one ``torch.distributed`` process group (``gloo`` on
CPU, ``nccl`` on CUDA) with a timeout on every collective, so a rank that stops answering ends
the job with an error instead of a hang. Without those variables it returns the single-process
:class:`Dist` (no process group; every collective is the identity).

How the ranks share a step (:func:`my_parts`): every rank draws the same *global* batch of
``batch_size`` windows from the same seeded generator, cut into ``parts`` equal parts (the
config's ``batch_parts``); rank ``r`` of ``N`` computes parts ``r·k .. r·k + k - 1``
(``k = parts / N``), so the ranks' windows are disjoint shares of one batch. Each part's loss
draws its randomness (noise, embedding sample, rollout masks) from its own generator seeded by
(seed, step, part) (:func:`part_generator`), so the losses and gradients do not depend on how
many ranks compute them: ``DistributedDataParallel`` averages the ranks' gradients, which is
the gradient of the mean loss over the whole batch.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta
from typing import Any

import numpy as np
import torch

#: seconds a collective may wait for the other ranks before the job fails (``--timeout``)
DEFAULT_TIMEOUT_S = 600.0
DEVICES = ("auto", "cpu", "cuda")
#: the variables ``torchrun`` sets for every worker
TORCHRUN_ENV = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


class DistributedError(RuntimeError):
    """The distributed job cannot start or lost a rank; the message says which and why."""


@dataclass(frozen=True)
class Dist:
    """This process's place in the job: ``rank`` of ``world_size`` (``local_rank`` on its node),
    the ``device`` it computes on, and the process group's ``backend`` (None: single process)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: str = "cpu"
    backend: str | None = None
    timeout_s: float = DEFAULT_TIMEOUT_S

    @property
    def is_main(self) -> bool:
        """Rank 0: the one that writes checkpoints, cards, logs and the progress bar."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.backend is not None

    def describe(self) -> dict[str, object]:
        """JSON-safe record for the model card."""
        return dict(world_size=self.world_size, backend=self.backend, device=self.device)


def launched_by_torchrun() -> bool:
    """True when this process is a ``torchrun`` worker (its variables are set)."""
    return all(k in os.environ for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"))


def resolve_device(device: str, local_rank: int = 0) -> torch.device:
    """The torch device of ``device`` (``auto``: this rank's GPU when CUDA is there, else the CPU);
    ``DistributedError`` for ``cuda`` without a GPU or an unknown name."""
    if device not in DEVICES:
        raise DistributedError(f"unknown device {device!r}; choose one of {', '.join(DEVICES)}")
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise DistributedError("device cuda: this torch build or machine has no CUDA device; use --device cpu")
    count = torch.cuda.device_count()
    if local_rank >= count:
        raise DistributedError(f"local rank {local_rank} needs GPU {local_rank}, but this node has {count}; "
                               f"start at most {count} processes per node")
    return torch.device("cuda", local_rank)


def init_distributed(device: str = "auto", timeout_s: float = DEFAULT_TIMEOUT_S) -> Dist:
    """Join the ``torchrun`` job (module docstring) on ``device``; without ``torchrun``, the
    single-process :class:`Dist` on that device. ``timeout_s`` bounds every collective."""
    if not timeout_s > 0:
        raise DistributedError(f"timeout must be positive, got {timeout_s}")
    if not launched_by_torchrun():
        dev = resolve_device(device, 0)
        return Dist(device=str(dev), timeout_s=timeout_s)
    import torch.distributed as dist

    rank, world, local = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"]), int(os.environ["LOCAL_RANK"])
    dev = resolve_device(device, local)
    backend = "nccl" if dev.type == "cuda" else "gloo"
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    try:
        kw = dict(device_id=dev) if dev.type == "cuda" else {}
        dist.init_process_group(backend=backend, timeout=timedelta(seconds=timeout_s), **kw)
    except (RuntimeError, ValueError) as exc:
        raise DistributedError(f"rank {rank}: cannot join the {world}-rank job ({backend}): "
                               f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    return Dist(rank, world, local, str(dev), backend, timeout_s)


def shutdown(d: Dist) -> None:
    """Leave the process group (nothing for a single process)."""
    if d.distributed:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()


def lost_rank(d: Dist, exc: BaseException, where: str) -> DistributedError:
    """The one-line error of a collective that failed: another rank died or did not answer
    within the timeout."""
    text = " ".join(str(exc).split())[:300]
    kind = "timed out" if "timeout" in text.lower() or "timed out" in text.lower() else "failed"
    return DistributedError(f"rank {d.rank} of {d.world_size}: a collective {kind} {where}: another rank died, was "
                            f"killed or did not answer within {d.timeout_s:g} s ({text})")


#: exceptions of a collective whose peer is gone (gloo raises RuntimeError subclasses)
COLLECTIVE_ERRORS: tuple[type[BaseException], ...] = (RuntimeError,)
#: words of a backend's error about a lost peer (gloo, NCCL, the c10d store)
_PEER_WORDS = ("gloo", "nccl", "connection", "timed out", "timeout", "peer", "socket", "store")


def is_lost_peer(exc: BaseException) -> bool:
    """Whether ``exc`` (raised inside a forward, backward or collective of a distributed step) is
    the backend's report of a lost or silent rank rather than an error of the computation."""
    import torch.distributed as dist

    if isinstance(exc, getattr(dist, "DistError", ())):
        return True
    text = str(exc).lower()
    return isinstance(exc, RuntimeError) and any(w in text for w in _PEER_WORDS)


def all_reduce(d: Dist, values: torch.Tensor, op: str = "sum", where: str = "") -> torch.Tensor:
    """``values`` reduced over the ranks (``sum`` or ``max``), in place and returned; the identity
    for a single process. A failed collective raises :func:`lost_rank`'s error."""
    if not d.distributed:
        return values
    import torch.distributed as dist

    reduce_op = {"sum": dist.ReduceOp.SUM, "max": dist.ReduceOp.MAX}[op]
    moved = values.to(d.device)
    try:
        dist.all_reduce(moved, op=reduce_op)
    except COLLECTIVE_ERRORS as exc:
        raise lost_rank(d, exc, where) from None
    values.copy_(moved.to(values.device))
    return values


def all_gather_objects(d: Dist, value: Any, where: str = "") -> list[Any]:
    """Every rank's ``value`` (picklable: arrays, dicts), in rank order; ``[value]`` for a single
    process. Used to merge results of sharded work (in memory; nothing is stored this way)."""
    if not d.distributed:
        return [value]
    import torch.distributed as dist

    gathered: list[Any] = [None] * d.world_size
    try:
        dist.all_gather_object(gathered, value)
    except COLLECTIVE_ERRORS as exc:
        raise lost_rank(d, exc, where) from None
    return gathered


def my_share(n: int, d: Dist, block: int = 1) -> list[tuple[int, int]]:
    """This rank's blocks of ``range(n)``: ``[(lo, hi), ...]`` of ``block`` items each (the last may
    be shorter), block ``b`` going to rank ``b % world_size``; all of them for a single process."""
    blocks = [(lo, min(n, lo + block)) for lo in range(0, n, block)]
    return blocks[d.rank::d.world_size]


def barrier(d: Dist, where: str = "") -> None:
    """Wait for every rank (nothing for a single process)."""
    if d.distributed:
        all_reduce(d, torch.zeros(1), "sum", where)


def my_parts(parts: int, d: Dist) -> range:
    """The batch parts this rank computes (module docstring); ``DistributedError`` unless the
    world size divides ``parts``."""
    if parts % d.world_size:
        raise DistributedError(f"the batch is cut into {parts} parts, which {d.world_size} ranks cannot share; "
                               f"use a number of ranks dividing {parts}")
    k = parts // d.world_size
    return range(d.rank * k, (d.rank + 1) * k)


def part_generator(seed: int, step: int, part: int, device: str | torch.device = "cpu") -> torch.Generator:
    """The generator of one batch part's loss randomness, seeded by ``(seed, step, part)``
    (independent streams through ``numpy.random.SeedSequence``), on ``device``."""
    state = np.random.SeedSequence([int(seed), int(step), int(part)]).generate_state(2, np.uint32)
    value = (int(state[0]) << 31) ^ int(state[1])  # a 63-bit seed
    return torch.Generator(device=device).manual_seed(value)


def wrap_ddp(module: torch.nn.Module, d: Dist, find_unused: bool = False) -> torch.nn.Module:
    """``module`` in ``DistributedDataParallel`` for a distributed job (the ranks start from rank
    0's weights), else itself. ``find_unused``: some trainable parameter may take no part in a
    loss (DDP then looks for them every step)."""
    if not d.distributed:
        return module
    from torch.nn.parallel import DistributedDataParallel

    dev = torch.device(d.device)
    ids = [dev.index] if dev.type == "cuda" else None
    return DistributedDataParallel(module, device_ids=ids, find_unused_parameters=find_unused)


__all__ = ["COLLECTIVE_ERRORS", "DEFAULT_TIMEOUT_S", "DEVICES", "Dist", "DistributedError", "TORCHRUN_ENV",
           "all_gather_objects", "all_reduce", "barrier", "init_distributed", "is_lost_peer", "launched_by_torchrun",
           "lost_rank", "my_parts", "my_share", "part_generator", "resolve_device", "shutdown", "wrap_ddp"]
