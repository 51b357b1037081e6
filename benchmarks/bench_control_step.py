"""One control step of the learned MPC at batch 1: where its time goes, and a baseline beside it.

A control step is what the controller does between two observations: identify from the last
30 steps, correct, lift, plan (SQP iterations from one or several starts), apply. This
script runs whole episodes of one pendulum (the shipped model, the default controller, seeded
randomised instances from hanging down and from Gymnasium's starts, energy-pumping excitation)
and times every controlled step, in two implementations in the same run:

- **ours**: the working tree;
- **baseline**: the code of ``--baseline`` (a git revision, extracted with ``git archive`` and
  imported in a subprocess), on the same instances.

The two alternate episode by episode (a noisy shared machine slows both alike). Printed: the
whole step's median, p95, p99 and max (ms) and the first planned step of each episode, for
both; for ours, each part's median and p95 per step (identification, encoding, decoder
Jacobians, Gauss–Newton lifting, lifting the dynamics, Riccati terminal, condensing, OSQP
solves, rollouts, the round-trip zero), measured by wrapping those functions; and the applied
torques' largest difference between the two (closed loops: one rounding apart, two episodes can
part ways; ``tests/test_realtime_plans.py`` compares plans on the same inputs).
Run: ``python benchmarks/bench_control_step.py [--episodes 6] [--baseline 87457e7]``
(87457e7: the last commit before the real-time step; ``--baseline HEAD`` compares the working
tree with the last commit). A part that runs in only some steps (identification: the
persistent-excitation gate skips held windows) is also summarised over the steps it ran in.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from baseline_tree import baseline_tree

REPO = Path(__file__).resolve().parents[1]
#: each implementation loads the shipped model from its own tree (the working directory)
MODEL = Path("assets") / "models" / "mujoco-pendulum-vcnodeti"


def episodes(n: int, seed: int):
    """``n`` seeded instances: params (n, 3), start states (n, 2), alternately down and gym."""
    from vcnode.data.randomize import sample_params
    from vcnode.systems.pendulum import Pendulum

    system = Pendulum()
    rng = np.random.default_rng(seed)
    params = sample_params(system, n, rng)
    down, gym = system.initial_state(rng, n, "down"), system.initial_state(rng, n, "gym")
    return params, np.where((np.arange(n) % 2 == 0)[:, None], down, gym)


def run_episode(params: np.ndarray, state0: np.ndarray, parts: bool) -> dict:
    """One episode at batch 1 in this process; per controlled step its seconds, its plan's first
    torque and (``parts``) the seconds spent in each wrapped function."""
    import torch

    torch.set_num_threads(1)
    from vcnode.models.predictor import Predictor
    from vcnode.mpc.closed_loop import run_batch
    from vcnode.mpc.excitation import make_excitation
    from vcnode.systems.pendulum import Pendulum

    try:
        from vcnode.mpc.tasks import latent_mpc

        controller = latent_mpc(Predictor.load(MODEL))
    except ImportError:  # a baseline from before the core/task split
        from vcnode.mpc.controllers import LatentMPCController

        controller = LatentMPCController(Predictor.load(MODEL))
    spent: dict[str, float] = defaultdict(float)
    if parts:
        _wrap_parts(controller, spent)
    steps, firsts, part_rows = [], [], []
    act = controller.act_batch

    def timed(*args):
        spent.clear()
        t0 = time.perf_counter()
        u, info = act(*args)
        steps.append(time.perf_counter() - t0)
        firsts.append(float(u[0, 0]))
        part_rows.append(dict(spent))
        return u, info

    controller.act_batch = timed
    run_batch(Pendulum(), params[None], state0[None], controller, steps=200,
              excitation=make_excitation("pump", 1, 0, 30), history=30)
    return {"steps": steps, "firsts": firsts, "parts": part_rows}


def _wrap_parts(controller, spent: dict) -> None:
    """Time the pieces of a step by wrapping them (ours only)."""
    import vcnode.mpc.core as core
    import vcnode.mpc.sqp as sqp

    def wrap(owner, name, label):
        fn = getattr(owner, name)

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[label] += time.perf_counter() - t0

        setattr(owner, name, timed)

    model = controller.model
    wrap(controller.shaping, "identify", "identification")
    wrap(model, "encode", "encoding")
    wrap(model, "decode_with_jacobian", "decoder Jacobians")
    import vcnode.mpc.condense as condense

    for name, label in [("gauss_newton_factors", "Gauss–Newton lifting"), ("riccati_terminal", "Riccati terminal"),
                        ("condense_lifted", "condensing"), ("lift", "lifting the dynamics")]:
        wrap(sqp, name, label)
    wrap(condense.LiftedDynamics, "rollout", "rollouts")
    wrap(controller.qp, "solve_condensed", "OSQP solves")
    wrap(core, "round_trip_target", "round-trip zero")


def _child(args: argparse.Namespace) -> None:
    params, state0 = episodes(args.episodes, args.seed)
    i = args.child
    print(json.dumps(run_episode(params[i], state0[i], parts=args.parts)))


def _in_subprocess(tree: Path, i: int, args, parts: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), MUJOCO_GL="egl")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(i), "--episodes", str(args.episodes),
           "--seed", str(args.seed)] + (["--parts"] if parts else [])
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _stats(ms: np.ndarray) -> str:
    return (f"{np.median(ms):8.2f} {np.percentile(ms, 95):8.2f} {np.percentile(ms, 99):8.2f} "
            f"{ms.max():8.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--baseline", default="87457e7", help="git revision of the baseline implementation")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--parts", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        _child(args)
        return
    with baseline_tree(args.baseline) as base:
        ours, theirs = [], []
        for i in range(args.episodes):
            ours.append(_in_subprocess(REPO, i, args, parts=True))
            theirs.append(_in_subprocess(base, i, args, parts=False))
    print(f"one control step at batch 1, {args.episodes} episodes (seed {args.seed}), ms; baseline = {args.baseline}")
    print(f"{'':24} {'median':>8} {'p95':>8} {'p99':>8} {'max':>8} {'first step':>11}")
    for name, runs in (("baseline", theirs), ("ours", ours)):
        ms = np.concatenate([r["steps"] for r in runs]) * 1e3
        first = np.median([r["steps"][0] for r in runs]) * 1e3
        print(f"{name:24} {_stats(ms)} {first:11.2f}")
    med = lambda runs: np.median(np.concatenate([r["steps"] for r in runs]))  # noqa: E731
    print(f"{'ratio (baseline / ours)':24} {med(theirs) / med(ours):8.2f}")
    rows = [p for r in ours for p in r["parts"]]
    names = sorted({k for p in rows for k in p}, key=lambda k: -np.median([p.get(k, 0.0) for p in rows]))
    print("\nours, per step (ms; a part nested in another is counted in both):")
    print(f"{'part':34} {'median':>8} {'p95':>8}")
    for k in names:
        v = np.array([p.get(k, 0.0) for p in rows]) * 1e3
        print(f"{k:34} {np.median(v):8.2f} {np.percentile(v, 95):8.2f}")
    for k in names:
        v = np.array([p[k] for p in rows if p.get(k, 0.0) > 0]) * 1e3
        if 0 < len(v) < 0.9 * len(rows):
            print(f"{k + ' (when it ran)':34} {np.median(v):8.2f} {np.percentile(v, 95):8.2f}"
                  f"   in {len(v)} of {len(rows)} steps")
    diff = max(np.abs(np.array(a["firsts"]) - np.array(b["firsts"])).max() for a, b in zip(ours, theirs))
    print(f"\nlargest difference of the applied torques between the two over whole episodes: {diff:.2e} N·m")


if __name__ == "__main__":
    main()
