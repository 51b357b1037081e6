"""Batched dataset generation vs Gymnasium's own Pendulum-v1, measured in the same run.

Generates ``--episodes`` x ``--steps`` randomised pendulum episodes with
``vcnode.data.generate_dataset`` (numpy, all instances at once), then replays the first
``--gym-episodes`` of them step by step in ``gym.make("Pendulum-v1")`` (g, m, l and the
start state set on ``env.unwrapped``), each timed ``--repeats`` times keeping the best (the
machine is shared), and prints both rates in steps per second, their
ratio, and the largest observation difference between the two (they must agree).

    python benchmarks/bench_generate.py                 # 10,000 x 500 (about 240 MB in RAM)
    python benchmarks/bench_generate.py --small         # 1,000 x 500
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def gym_rollouts(ds, episodes: int, repeats: int) -> tuple[float, float]:
    """Replay ``episodes`` dataset episodes in Gymnasium ``repeats`` times;
    (best steps/s, max |obs difference|)."""
    import gymnasium as gym

    envs = []
    for e in range(episodes):
        env = gym.make("Pendulum-v1", g=float(ds.params[e, 0]), max_episode_steps=repeats * ds.n_steps + 1)
        env.reset(seed=e)
        env.unwrapped.m, env.unwrapped.l = float(ds.params[e, 1]), float(ds.params[e, 2])
        env.unwrapped.state = ds.state[e, 0].copy()
        envs.append(env)
    actions = ds.u[:episodes]  # float64, as the batched simulator used them
    obs = np.empty((episodes, ds.n_steps - 1, 3))
    best = float("inf")
    for _ in range(repeats):
        best = min(best, _replay(envs, actions, obs))
        for e, env in enumerate(envs):  # rewind so a repeat replays the same episodes
            env.unwrapped.state = ds.state[e, 0].copy()
    err = float(np.abs(obs - ds.x[:episodes, 1:]).max())
    for env in envs:
        env.close()
    return episodes * (ds.n_steps - 1) / best, err


def _replay(envs, actions, obs) -> float:
    t0 = time.perf_counter()
    for e, env in enumerate(envs):
        for t in range(actions.shape[1] - 1):
            obs[e, t] = env.step(actions[e, t])[0]
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=10_000)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--gym-episodes", type=int, default=20)
    ap.add_argument("--small", action="store_true", help="1,000 episodes instead of 10,000")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3, help="time each side this often, keep the best")
    args = ap.parse_args()
    if args.small:
        args.episodes = 1_000

    from vcnode.data.generate import GenerateConfig, generate_dataset

    cfg = GenerateConfig("pendulum", episodes=args.episodes, steps=args.steps, seed=args.seed)  # perlin, the CLI default
    gen_s = float("inf")
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        ds = generate_dataset(cfg)
        gen_s = min(gen_s, time.perf_counter() - t0)
    ours = args.episodes * (args.steps - 1) / gen_s  # applied steps; includes sampling and actions
    n_gym = min(args.gym_episodes, args.episodes)
    theirs, err = gym_rollouts(ds, n_gym, args.repeats)

    rows = [
        ("vcnode generate_dataset (batched numpy)", f"{args.episodes} x {args.steps}", f"{gen_s:.2f}", f"{ours:,.0f}"),
        ("gymnasium Pendulum-v1 (one env, step loop)", f"{n_gym} x {args.steps}", f"{n_gym * (args.steps - 1) / theirs:.2f}", f"{theirs:,.0f}"),
    ]
    w = [max(len(r[i]) for r in rows + [("what", "episodes x steps", "seconds", "steps/s")]) for i in range(4)]
    line = lambda r: " | ".join(c.ljust(w[i]) for i, c in enumerate(r))  # noqa: E731
    print(line(("what", "episodes x steps", "seconds", "steps/s")))
    print("-+-".join("-" * x for x in w))
    for r in rows:
        print(line(r))
    print(f"\nratio (ours / gymnasium per env): {ours / theirs:,.1f}x   "
          f"max |obs difference| over the replayed episodes: {err:.2e}")


if __name__ == "__main__":
    main()
