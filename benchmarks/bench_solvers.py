"""Latency of identify + 30-step predict per latent solver, at batch 1 and 256 (CPU).

Baseline: the ``exact`` (zero-order hold) solver measured in the same run; each ratio column
is ``time / exact time`` at the same batch size, for the whole identify + predict call and for
the latent rollout alone (ZOH ``matrix_exp`` included for exact). Also one training step (``training_loss`` +
backward, batch 256, exact ZOH recurrence over the 61-step window) for reference.

Second table: ``Predictor`` (raw units in and out, what the controller and the explorer call),
``identify``, ``predict`` (exact solver, 30 steps, posterior mean) and ``identify`` then
``predict`` on the same window, for today's torch path (baseline) beside the numpy copy
(``vcnode.models.numpy_identify``) with its default torch kernels for the window fit and the
matrix exponential, and the all-numpy copy (``torch_kernels=False``), at batch 1 to 32 (the
crossover ``predictor.NUMPY_MAX_BATCH``; all three forced onto their path here). Every
repetition reads a fresh window (uniform over the checkpoint's normalisation range), so no
call reuses the previous one's posterior except ``predict`` after ``identify`` on the same
window; the three run interleaved. Ratio = torch time / numpy time.

    python benchmarks/bench_solvers.py [--checkpoint DIR] [--threads 1] [--repeats 20] [--predictor-repeats 200]

Without ``--checkpoint`` the first table's model is the paper's architecture (pendulum sizes)
with random weights (adaptive dopri5's cost depends on the identified dynamics, so a trained
checkpoint gives the representative number) and the second table's the shipped
``assets/models/mujoco-pendulum-vcnodeti``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from vcnode.models.config import VCNODETIConfig
from vcnode.models.solvers import SOLVERS, rollout
from vcnode.models.vcnodeti import VCNODETI

SHIPPED = Path(__file__).resolve().parents[1] / "assets" / "models" / "mujoco-pendulum-vcnodeti"
PREDICTOR_BATCHES = (1, 2, 4, 8, 16, 32)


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
    parser.add_argument("--predictor-repeats", type=int, default=200, help="repetitions per batch size of table 2")
    parser.add_argument("--skip-solvers", action="store_true", help="only the Predictor table")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.checkpoint:
        from vcnode.models.checkpoint import load_checkpoint

        model = load_checkpoint(args.checkpoint).model
    else:
        model = VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1)).eval()
    if not args.skip_solvers:
        solver_table(model, args)
    predictor_table(Path(args.checkpoint) if args.checkpoint else SHIPPED, args.predictor_repeats)


def solver_table(model, args) -> None:
    """Table 1: identify + predict per solver on the torch model (normalised units)."""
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

            extra = {}
            if getattr(model, "trains_on_params", False):  # a checkpoint trained with the parameter term
                center = torch.as_tensor(cfg.param_center, dtype=torch.float32)
                extra["params"] = center * (1 + 0.3 * torch.rand(batch, len(center), generator=g))

            def step() -> None:
                out = model.training_loss(x, u, teacher_forcing=0.5, generator=g, noise_std=0.01, **extra)
                model.zero_grad(set_to_none=True)
                out["loss"].backward()

            t = _time(step, max(3, args.repeats // 4))
            model.eval()
            print(f"{batch:>5}  {'train':<8} {1e3 * t:>20.2f} {t / base:>6.2f}   (training_loss + backward, exact ZOH)")


def predictor_table(checkpoint: Path, repeats: int) -> None:
    """Table 2: Predictor identify / predict / both, torch path beside the numpy copies (raw units)."""
    from vcnode.models import predictor as predictor_module
    from vcnode.models.checkpoint import load_checkpoint
    from vcnode.models.predictor import Predictor

    predictor_module.NUMPY_MAX_BATCH = max(PREDICTOR_BATCHES)  # force each path onto its own code
    paths = {
        "torch (baseline)": Predictor(load_checkpoint(checkpoint), numpy_identify=False),
        "numpy+torch kernels": Predictor(load_checkpoint(checkpoint)),
        "numpy float64": Predictor(load_checkpoint(checkpoint), torch_kernels=False),
    }
    if any(p._identify_np is None for name, p in paths.items() if name != "torch (baseline)"):
        print(f"\n{checkpoint}: no numpy copy for this model kind; table 2 skipped")
        return
    first = paths["torch (baseline)"]
    rng = np.random.default_rng(0)
    horizon, n_ctx = 30, 30
    print(f"\nPredictor, {checkpoint.name}: median ms over {repeats} fresh windows per batch; ratio = torch / numpy")
    print(f"{'batch':>5}  {'call':<18}" + "".join(f"{name:>22}" for name in paths) + f"{'ratio':>8}{'ratio f64':>10}")
    for batch in PREDICTOR_BATCHES:
        reps = max(10, repeats // batch)
        cases = []
        for _ in range(3 * reps + 3):
            xs = first.x_norm.inverse(rng.uniform(size=(batch, n_ctx + 1, first.obs_dim)))
            us = first.u_norm.inverse(rng.uniform(size=(batch, n_ctx + horizon, first.action_dim)))
            cases.append((xs[:, :n_ctx], us[:, :n_ctx], xs[:, n_ctx], us[:, n_ctx:]))
        times = {name: {"identify": [], "predict": [], "identify+predict": []} for name in paths}
        for r in range(reps + 1):
            for name, p in paths.items():
                x, u, _, _ = cases[3 * r]
                t0 = time.perf_counter()
                p.identify(x, u)
                t1 = time.perf_counter()
                x, u, x0, uf = cases[3 * r + 1]
                p.predict(x, u, x0, uf)
                t2 = time.perf_counter()
                x, u, x0, uf = cases[3 * r + 2]
                p.identify(x, u)
                p.predict(x, u, x0, uf)
                t3 = time.perf_counter()
                if r > 0:  # the first round warms up
                    times[name]["identify"].append(t1 - t0)
                    times[name]["predict"].append(t2 - t1)
                    times[name]["identify+predict"].append(t3 - t2)
        for call in ("identify", "predict", "identify+predict"):
            med = {name: 1e3 * statistics.median(times[name][call]) for name in paths}
            base = med["torch (baseline)"]
            print(f"{batch:>5}  {call:<18}" + "".join(f"{v:>22.3f}" for v in med.values())
                  + f"{base / med['numpy+torch kernels']:>8.2f}{base / med['numpy float64']:>10.2f}")


if __name__ == "__main__":
    main()
