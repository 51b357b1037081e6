"""Running an evaluation's tasks: a pool of spawned worker processes, one torch thread each.

Shared by the control evaluations (:mod:`vcnode.evaluate.control`,
:mod:`vcnode.evaluate.control_cartpole`): each task is a dict with an ``index`` array (its
instances), run by a module-level function; the learned model is loaded once per worker.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import threading
from typing import Any, Callable

_MODEL_CACHE: dict[str, Any] = {}


def worker_init() -> None:
    """One torch thread per worker: the workers already use every core."""
    import torch

    torch.set_num_threads(1)


def cached_predictor(path: str):
    """The learned model of ``path``: a checkpoint, or an ensemble folder
    (:mod:`vcnode.models.ensemble`); loaded once per process."""
    if path not in _MODEL_CACHE:
        from vcnode.models.ensemble import load_predictor

        _MODEL_CACHE[path] = load_predictor(path)
    return _MODEL_CACHE[path]


def _exit_on_signal(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


def run_tasks(fn: Callable[[dict], dict], tasks: list[dict], workers: int, progress: bool = True,
              desc: str = "evaluate") -> list[dict]:
    """``fn`` on every task, in ``workers`` spawned processes when more than one (outputs in
    completion order) or here; a tqdm bar counts the tasks' instances (``len(task["index"])``)."""
    from tqdm import tqdm

    outputs: list[dict] = []
    bar = tqdm(total=sum(len(t["index"]) for t in tasks), unit="episode", disable=not progress, desc=desc)
    if workers > 1 and len(tasks) > 1:
        # SIGTERM (kill, timeout) would end this process and leave the workers computing:
        # turned into SystemExit, it leaves the pool's block, which terminates them
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _exit_on_signal) if main else None
        try:
            with mp.get_context("spawn").Pool(workers, initializer=worker_init) as pool:
                for out in pool.imap_unordered(fn, tasks):
                    outputs.append(out)
                    bar.update(len(out["index"]))
        finally:
            if main:
                signal.signal(signal.SIGTERM, previous)
    else:
        for task in tasks:
            outputs.append(fn(task))
            bar.update(len(task["index"]))
    bar.close()
    return outputs


def check_selection(instances: int, controllers, known_controllers, starts, known_starts) -> None:
    """``ValueError`` naming the choices for fewer than 1 instance, an unknown controller or an
    unknown start set."""
    if instances < 1:
        raise ValueError(f"instances must be at least 1, got {instances}")
    for c in controllers:
        if c not in known_controllers:
            raise ValueError(f"unknown controller {c!r}; choose from {', '.join(known_controllers)}")
    for s in starts:
        if s not in known_starts:
            raise ValueError(f"unknown start set {s!r}; choose from {', '.join(known_starts)}")


def stats_ms(seconds) -> dict[str, float]:
    """``{"median", "p95"}`` in milliseconds of the finite entries of ``seconds`` (NaN if none)."""
    import numpy as np

    s = np.asarray(seconds, dtype=np.float64)
    s = s[np.isfinite(s)]
    if s.size == 0:
        return {"median": float("nan"), "p95": float("nan")}
    return {"median": float(np.median(s) * 1e3), "p95": float(np.percentile(s, 95) * 1e3)}


__all__ = ["cached_predictor", "check_selection", "run_tasks", "stats_ms", "worker_init"]
