"""The cart-pole's true-dynamics references on randomised instances: success and cost.

Each reference (energy shaping + LQR catch, iLQR MPC with horizon 80) runs once with every
instance's true parameters and once with the family's nominal ones (Gymnasium's), from both
start sets: hanging down (``swingup``) and ``CartPole-v1``'s reset states (``gym``), 500 steps
of 0.02 s, ±10 N, on :class:`~vcnode.systems.cartpole.CartPole`. Parameters are drawn as the
randomised family is (:func:`vcnode.data.randomize.sample_params`: N(nominal, 30 %) truncated
to 0.4–1.6×). Scores (:func:`vcnode.mpc.cartpole.success.score_episodes`): both success rules,
the task's mean summed cost, the share that left the track, the median and largest time until
held for good, and the farthest the cart went.

The issue's bar (2,000 instances, measured independently): energy + LQR 100 % from hanging
down, cost 474, up by a median 2.2 s (at most 6 s), |x| ≤ 2.1 m; iLQR h80 100 %, cost 365;
energy + LQR with the nominal parameters 62.5 %.

Run: ``python benchmarks/bench_cartpole_references.py [--instances 200] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def run_reference(name: str, knowledge: str, start: str, params: np.ndarray, state0: np.ndarray,
                  steps: int, horizon: int) -> dict:
    """One reference on all instances: the row of the table."""
    from vcnode.mpc.cartpole.energy_lqr import CartPoleEnergyLQR
    from vcnode.mpc.cartpole.ilqr import CartPoleILQR
    from vcnode.mpc.cartpole.success import score_episodes
    from vcnode.mpc.closed_loop import run_batch
    from vcnode.systems.cartpole import CartPole

    system = CartPole()
    given = params if knowledge == "true" else system.nominal_params(len(params))
    controller = CartPoleEnergyLQR(given) if name == "energy_lqr" else CartPoleILQR(given, horizon=horizon)
    t0 = time.perf_counter()
    ep = run_batch(system, params, state0, controller, steps=steps)
    wall = time.perf_counter() - t0
    score = score_episodes(ep.state, ep.u)
    up = score.up_s[np.isfinite(score.up_s)]
    return {"controller": name, "params": knowledge, "start": start, "swingup": score.swingup.mean(),
            "balance": score.balance.mean(), "cost": score.cost.mean(), "left_track": 1 - score.inside.mean(),
            "up_median": np.median(up) if len(up) else np.nan, "up_max": up.max() if len(up) else np.nan,
            "max_abs_x": score.max_abs_x.max(), "wall_s": wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--instances", type=int, default=200, help="randomised instances (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the parameters and start states")
    parser.add_argument("--steps", type=int, default=500, help="control steps per episode (default 500)")
    parser.add_argument("--horizon", type=int, default=80, help="iLQR horizon in steps (default 80)")
    parser.add_argument("--controllers", default="energy_lqr,ilqr", help="comma-separated: energy_lqr, ilqr")
    parser.add_argument("--starts", default="swingup,gym", help="comma-separated: swingup, gym")
    args = parser.parse_args()
    controllers = args.controllers.split(",")
    starts = args.starts.split(",")
    if args.instances < 1 or set(controllers) - {"energy_lqr", "ilqr"} or set(starts) - {"swingup", "gym"}:
        parser.error("need at least 1 instance, controllers from energy_lqr, ilqr and starts from swingup, gym")

    from vcnode.data.randomize import sample_params
    from vcnode.systems.cartpole import CartPole

    system = CartPole()
    params = sample_params(system, args.instances, np.random.default_rng([args.seed, 0]))
    state0 = {s: system.initial_state(np.random.default_rng([args.seed, 1 + i]), args.instances, mode=s)
              for i, s in enumerate(("swingup", "gym"))}
    print(f"cart-pole references: {args.instances} randomised instances (seed {args.seed}), {args.steps} steps, "
          f"iLQR horizon {args.horizon}", flush=True)
    header = (f"{'controller':<11} {'params':<8} {'start':<8} {'swing-up':>8} {'balance':>8} {'cost':>8} "
              f"{'off track':>9} {'up med s':>8} {'up max s':>8} {'max |x|':>7} {'wall s':>7}")
    print(header)
    print("-" * len(header), flush=True)
    for start in starts:
        for name in controllers:
            for knowledge in ("true", "nominal"):
                r = run_reference(name, knowledge, start, params, state0[start], args.steps, args.horizon)
                print(f"{r['controller']:<11} {r['params']:<8} {r['start']:<8} {100 * r['swingup']:>7.1f}% "
                      f"{100 * r['balance']:>7.1f}% {r['cost']:>8.1f} {100 * r['left_track']:>8.1f}% "
                      f"{r['up_median']:>8.2f} {r['up_max']:>8.2f} {r['max_abs_x']:>7.2f} {r['wall_s']:>7.1f}",
                      flush=True)


if __name__ == "__main__":
    main()
