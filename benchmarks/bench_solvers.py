"""Latency of identify + 30-step predict per latent solver, at batch 1 and 256 (CPU).

Baseline: the ``exact`` (zero-order hold) solver measured in the same run; each ratio column
is ``time / exact time`` at the same batch size, for the whole identify + predict call and for
the latent rollout alone (ZOH ``matrix_exp`` included for exact). Also one training step (``training_loss`` +
backward, batch 256, exact ZOH recurrence over the 61-step window) for reference.

    python benchmarks/bench_solvers.py [--checkpoint DIR] [--threads 1] [--repeats 20]

Without ``--checkpoint`` the model is the paper's architecture (pendulum sizes) with random
weights; adaptive dopri5's cost depends on the identified dynamics, so a trained checkpoint
gives the representative number.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from vcnode.models.config import VCNODETIConfig
from vcnode.models.solvers import SOLVERS, rollout
from vcnode.models.vcnodeti import VCNODETI


def _time(fn, repeats: int) -> float:
    fn()  # warm-up
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None, help="checkpoint directory (default: random weights)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.checkpoint:
        from vcnode.models.checkpoint import load_checkpoint

        model = load_checkpoint(args.checkpoint).model
    else:
        model = VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1)).eval()
    cfg = model.config
    g = torch.Generator().manual_seed(0)

    print(f"threads={args.threads} repeats={args.repeats} (median)  model: "
          f"{'checkpoint ' + args.checkpoint if args.checkpoint else 'random weights'}, nz={cfg.latent_dim}")
    print(f"{'batch':>5}  {'solver':<8} {'identify+predict ms':>20} {'ratio':>6} {'rollout only ms':>16} {'ratio':>6}")
    for batch in (1, 256):
        x = torch.rand(batch, 61, cfg.obs_dim, generator=g)
        u = torch.rand(batch, 61, cfg.action_dim, generator=g)
        base = base_roll = None
        with torch.no_grad():
            mean = model.posterior(x[:, :30], u[:, :30])[0]
            sys_ = model.system(mean)
            z0 = model.encode(x[:, 30])
        for solver in ["exact", *[s for s in SOLVERS if s != "exact"]]:
            reps = args.repeats if solver != "dopri5" else max(3, args.repeats // 4)

            def run() -> None:
                with torch.no_grad():
                    model.identify(x[:, :30], u[:, :30])
                    model.predict(x[:, :30], u[:, :30], x[:, 30], u[:, 30:60], samples=0, solver=solver)

            def roll() -> None:
                with torch.no_grad():
                    rollout(sys_, z0, u[:, 30:60], solver)

            t = _time(run, reps)
            t_roll = _time(roll, reps)
            base = t if base is None else base
            base_roll = t_roll if base_roll is None else base_roll
            print(f"{batch:>5}  {solver:<8} {1e3 * t:>20.2f} {t / base:>6.2f} {1e3 * t_roll:>16.2f} {t_roll / base_roll:>6.2f}")
        if batch == 256:
            model.train()

            def step() -> None:
                out = model.training_loss(x, u, teacher_forcing=0.5, generator=g, noise_std=0.01)
                model.zero_grad(set_to_none=True)
                out["loss"].backward()

            t = _time(step, max(3, args.repeats // 4))
            model.eval()
            print(f"{batch:>5}  {'train':<8} {1e3 * t:>20.2f} {t / base:>6.2f}   (training_loss + backward, exact ZOH)")


if __name__ == "__main__":
    main()
