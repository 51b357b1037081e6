"""Closed-loop swing-up success of several checkpoints on the same development instances.

Validation RMSE does not rank checkpoints by what the explorer and ``evaluate control`` care
about (fine-tunes that lowered it made control worse), so this runs the learned latent MPC of
every checkpoint given (a checkpoint directory, an ensemble folder of
:mod:`vcnode.models.ensemble`, or a run directory: its ``epoch-*``, ``best`` and ``last``) on the
same instances, with the baseline (default: the shipped model) in the same
run. Instances: those of ``vcnode-app evaluate control --seed S`` (``draw_instances``: g, m, l
from the training distribution, Pendulum-v1 starts with ``--start gym`` or hanging down, the
documented 30-step excitation, ``--excitation``), 200 steps, the default
controller settings (:mod:`vcnode.mpc.tasks`), run by the evaluation's own ``run_task`` on
the batched ``pendulum`` (the MuJoCo pendulum in ``compatible`` mode has the same equations).

Columns: ``val_rmse`` (from the card), CaDM-rule and strict success over all instances and
split into heavy (m·g·l/2 ≥ 6 N·m, 3x the torque limit and more: where the learned controller
fails) and light ones, mean return, and the success difference to the baseline in points.
Use different seeds for choosing a checkpoint and for reporting it.

    python benchmarks/bench_checkpoints_control.py runs/my-run [more dirs] [--instances 400 --seed 7 --workers 2]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from vcnode.models.ensemble import is_ensemble

HEAVY_TORQUE = 6.0  # N·m of m·g·l/2 from which an instance counts as heavy


def checkpoints(paths: list[str]) -> list[Path]:
    """Expand run directories into their checkpoints (``epoch-*``, ``best``, ``last``); a
    checkpoint or an ensemble folder (``ensemble.json``) stands for itself."""
    out: list[Path] = []
    for p in map(Path, paths):
        if (p / "weights.safetensors").is_file() or is_ensemble(p):
            out.append(p)
            continue
        found = sorted(p.glob("epoch-*")) + [p / n for n in ("best", "last") if (p / n).is_dir()]
        if not found:
            raise SystemExit(f"error: {p} is neither a checkpoint nor a run directory with checkpoints")
        out.extend(found)
    return out


def evaluate(args: tuple[str, int, int, str, str]) -> dict:
    """One checkpoint on the instances of ``evaluate control --seed seed`` -> metrics (in a worker)."""
    path, n, seed, start, excitation = args
    import torch

    torch.set_num_threads(1)
    from vcnode.evaluate.control import ControlEvalConfig, draw_instances, run_task
    from vcnode.systems import get_system

    cfg = ControlEvalConfig(model=path, instances=n, seed=seed, system="pendulum", controllers=("vcnode",),
                            starts=(start,), excitation=excitation)
    params, starts, excitation = draw_instances(get_system(cfg.system), n, seed, cfg.excitation_steps)
    t0 = time.perf_counter()
    out = run_task(dict(cfg=cfg, start=start, controller="vcnode", index=np.arange(n), params=params,
                        state0=starts[start], excitation=excitation))
    cadm, strict = out["cadm"], out["strict"]
    heavy = params.prod(axis=1) / 2 >= HEAVY_TORQUE
    card_path = Path(path) / "card.json"
    card = json.loads(card_path.read_text()) if card_path.is_file() else {}
    return dict(path=path, val_rmse=(card.get("metrics") or {}).get("val_rmse"), cadm=cadm.mean(), strict=strict.mean(),
                heavy_cadm=cadm[heavy].mean(), light_cadm=cadm[~heavy].mean(), heavy_strict=strict[heavy].mean(),
                light_strict=strict[~heavy].mean(), n_heavy=int(heavy.sum()), ret=out["returns"].mean(),
                seconds=time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", help="checkpoint or run directories")
    ap.add_argument("--baseline", default="assets/models/mujoco-pendulum-vcnodeti")
    ap.add_argument("--instances", type=int, default=400)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--start", choices=("gym", "down"), default="gym")
    from vcnode.mpc.excitation import EXCITATIONS

    ap.add_argument("--excitation", choices=EXCITATIONS, default=EXCITATIONS[0])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    paths = [str(p) for p in [Path(args.baseline), *checkpoints(args.paths)]]
    jobs = [(p, args.instances, args.seed, args.start, args.excitation) for p in paths]
    ctx = mp.get_context("spawn")
    with ctx.Pool(max(1, min(args.workers, len(jobs)))) as pool:
        rows = pool.map(evaluate, jobs, chunksize=1)
    base = rows[0]
    print(f"{args.instances} instances (seed {args.seed}, {args.start} starts, {args.excitation} excitation), {base['n_heavy']} heavy "
          f"(m·g·l/2 ≥ {HEAVY_TORQUE:g} N·m); success as fractions, Δ in points against the baseline (first row)")
    head = (f"{'checkpoint':58s} {'val_rmse':>8s} {'cadm':>6s} {'Δ':>6s} {'strict':>6s} {'Δ':>6s} "
            f"{'heavy':>6s} {'light':>6s} {'h.str':>6s} {'l.str':>6s} {'return':>7s} {'s':>5s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        rmse = "-" if r["val_rmse"] is None else f"{r['val_rmse']:.4f}"
        print(f"{r['path'][-58:]:58s} {rmse:>8s} {r['cadm']:6.3f} {100 * (r['cadm'] - base['cadm']):+6.1f} "
              f"{r['strict']:6.3f} {100 * (r['strict'] - base['strict']):+6.1f} {r['heavy_cadm']:6.3f} "
              f"{r['light_cadm']:6.3f} {r['heavy_strict']:6.3f} {r['light_strict']:6.3f} {r['ret']:7.0f} "
              f"{r['seconds']:5.0f}")


if __name__ == "__main__":
    main()
