"""Training steps per second of the real training step, today's code beside a baseline revision.

The step is the body of ``vcnode.train.loop.train``'s loop, on the shipped pendulum model's
architecture and weights (``assets/models/mujoco-pendulum-vcnodeti``: VCNODETI with the window
fit and the parameter term, as its card's training command fine-tunes it) and real MuJoCo
pendulum data: draw ``--batch`` windows, gather them, the loss of
``model.training_loss`` through the loop's ``_LossModule``, backward, gradient clipping, Adam.
Two implementations, each in its own process from its own tree:

- **ours**: the working tree;
- **baseline**: the code of ``--baseline`` (a git revision, extracted with ``git archive``;
  3fcc567 is the last commit before the faster step).

They alternate (``--rounds`` processes each), so a noisy shared machine slows both alike; each
process warms up, then times ``--steps`` steps. Printed per teacher-forcing probability (0: the
shipped model's fine-tunes; 0.5: a fresh run's start): median steps/s by wall clock and by the
process's CPU time (what the code costs when other jobs take turns on the cores), the ratio, and
the first step's loss of both (same seed, same windows: equal to float32 rounding).
Single-threaded (``torch.set_num_threads(1)``). Run::

    vcnode-app generate mujoco-pendulum --episodes 320 --steps 300 --seed 10 --actions mixed \\
        --start gym --out /tmp/bench_data/mujoco-pendulum-gym.npz
    vcnode-app generate mujoco-pendulum --episodes 80 --steps 300 --seed 11 --actions perlin \\
        --start down --out /tmp/bench_data/mujoco-pendulum-down.npz
    python benchmarks/bench_train.py --data /tmp/bench_data/mujoco-pendulum-gym.npz \\
        --data /tmp/bench_data/mujoco-pendulum-down.npz

``--device cuda`` runs both on a GPU.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from baseline_tree import baseline_tree

REPO = Path(__file__).resolve().parents[1]
#: each implementation loads the shipped model from its own tree (the working directory)
MODEL = Path("assets") / "models" / "mujoco-pendulum-vcnodeti"
SEED = 2


def run_steps(data: list[str], batch: int, tf: float, warmup: int, steps: int, device: str) -> dict:
    """Time ``steps`` training steps (after ``warmup``) in this process; per step the wall and CPU
    seconds, and the first step's loss terms."""
    import torch

    torch.set_num_threads(1)
    from vcnode.models.checkpoint import load_checkpoint, normalizers_from_dict
    from vcnode.train.data import draw_windows, load_training_data
    from vcnode.train.distributed import part_generator
    from vcnode.train.loop import _LossModule

    dev = torch.device(device)
    if dev.type == "cpu":
        try:  # what ``train`` does on the CPU (ours only)
            from vcnode.train.allocator import keep_freed_memory

            keep_freed_memory()
        except ImportError:
            pass
    loaded = load_checkpoint(MODEL)
    x_norm, _ = normalizers_from_dict(loaded.normalizer, 3, 1)
    train_data = load_training_data(data, 0.2, SEED, system="mujoco-pendulum", x_norm=x_norm)
    model = loaded.model.float().to(dev).train()
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=1e-4)
    loss_module = _LossModule(model)
    batch_gen = torch.Generator().manual_seed(SEED)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    first: dict[str, float] = {}

    def step(i: int) -> None:
        instance, start = draw_windows(train_data.train.n_episodes, train_data.train.n_steps, batch, batch_gen)
        xb, ub = train_data.train.gather(instance, start)
        part = dict(x=xb.to(dev), u=ub.to(dev), kw=dict(params=train_data.p_train[instance].to(dev)),
                    generator=part_generator(SEED, i, 0, dev))
        optimizer.zero_grad(set_to_none=True)
        out = loss_module([part], tf, 0.01, 1.0)
        out.pop("objective").backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        optimizer.step()
        if i == 0:
            first.update({k: float(v) for k, v in out.items()})

    wall, cpu = [], []
    for i in range(warmup + steps):
        sync()
        t0, c0 = time.perf_counter(), time.process_time()
        step(i)
        sync()
        if i >= warmup:
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return dict(wall=wall, cpu=cpu, first=first)


def _child(args: argparse.Namespace) -> None:
    print(json.dumps(run_steps(args.data, args.batch, args.tf, args.warmup, args.steps, args.device)))


def _in_subprocess(tree: Path, args: argparse.Namespace, tf: float) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), MUJOCO_GL="egl", OMP_NUM_THREADS="1")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--tf", str(tf), "--batch", str(args.batch),
           "--warmup", str(args.warmup), "--steps", str(args.steps), "--device", args.device]
    for path in args.data:
        cmd += ["--data", str(Path(path).resolve())]
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
    if out.returncode != 0:
        which = "baseline" if tree != REPO else "working-tree"
        raise SystemExit(f"error: the {which} run failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", action="append", help="dataset .npz of mujoco-pendulum episodes (repeatable)")
    ap.add_argument("--baseline", default="3fcc567", help="git revision of the baseline implementation")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--tf", type=float, action="append", help="teacher-forcing probabilities [default: 0 and 0.5]")
    ap.add_argument("--rounds", type=int, default=3, help="processes per implementation and setting, alternating")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--steps", type=int, default=8, help="timed steps per process")
    ap.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if not args.data:
        raise SystemExit("error: --data: give the MuJoCo pendulum dataset files (see the docstring's commands)")
    missing = [p for p in args.data if not Path(p).is_file()]
    if missing:
        raise SystemExit(f"error: --data: no such file {missing[0]} (generate it with the docstring's commands)")
    if args.child:  # one teacher-forcing probability
        args.tf = args.tf[0]
        _child(args)
        return
    tfs = args.tf or [0.0, 0.5]
    results: dict[float, dict[str, list[dict]]] = {}
    with baseline_tree(args.baseline) as base:
        for tf in tfs:
            results[tf] = {"baseline": [], "ours": []}
            for _ in range(args.rounds):
                results[tf]["baseline"].append(_in_subprocess(base, args, tf))
                results[tf]["ours"].append(_in_subprocess(REPO, args, tf))
    print(f"training steps/s, batch {args.batch}, shipped mujoco-pendulum VCNODETI (window fit, parameter term), "
          f"{args.device}, torch.set_num_threads(1); median of {args.rounds} x {args.steps} steps after "
          f"{args.warmup} warm-up; baseline = {args.baseline}")
    print(f"{'teacher forcing':>15} {'':9} {'wall steps/s':>12} {'CPU steps/s':>12} {'wall ms':>8} {'CPU ms':>8} "
          f"{'first loss':>12}")
    for tf in tfs:
        med = {}
        for name in ("baseline", "ours"):
            runs = results[tf][name]
            wall = np.median(np.concatenate([r["wall"] for r in runs]))
            cpu = np.median(np.concatenate([r["cpu"] for r in runs]))
            med[name] = (wall, cpu)
            print(f"{tf:15.2f} {name:9} {1 / wall:12.2f} {1 / cpu:12.2f} {wall * 1e3:8.1f} {cpu * 1e3:8.1f} "
                  f"{runs[0]['first']['loss']:12.7f}")
        (bw, bc), (ow, oc) = med["baseline"], med["ours"]
        a, b = results[tf]["baseline"][0]["first"], results[tf]["ours"][0]["first"]
        worst = max(abs(a[k] - b[k]) / max(abs(a[k]), 1e-12) for k in a)
        print(f"{tf:15.2f} {'ratio':9} {bw / ow:12.2f} {bc / oc:12.2f}   (first step's loss terms: largest "
              f"relative difference {worst:.1e})")


if __name__ == "__main__":
    main()
