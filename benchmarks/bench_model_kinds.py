"""One training step (``training_loss`` + backward) of every model kind, and identify + 30-step
predict at batch 1, against VCNODETI measured in the same run (the ratio columns).

Paper architectures (pendulum sizes), random weights, CPU. VCNODET is timed with both per-step
discretisations (``train_solver`` "exact" ZOH and "euler"): it discretises one system per window
*and step*, so its exact step costs about 60 matrix exponentials (and their backward) per window.

    python benchmarks/bench_model_kinds.py [--batch 256] [--threads 1] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from vcnode.models.cnode import CNODE, CNODEConfig
from vcnode.models.cnode_vae import CNODEVAE, CNODEVAEConfig
from vcnode.models.config import VCNODETIConfig
from vcnode.models.oracle import Oracle, OracleConfig
from vcnode.models.vcnodet import VCNODET, VCNODETConfig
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
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    models = {
        "vcnodeti": (VCNODETI(VCNODETIConfig(3, 1)), "exact"),
        "vcnodet (exact)": (VCNODET(VCNODETConfig(3, 1)), "exact"),
        "vcnodet (euler)": (VCNODET(VCNODETConfig(3, 1, train_solver="euler")), "euler"),
        "cnode (rk4)": (CNODE(CNODEConfig(3, 1)), "exact"),
        "cnode_vae (rk4)": (CNODEVAE(CNODEVAEConfig(3, 1)), "exact"),
        "oracle": (Oracle(OracleConfig(3, 1)), "exact"),
    }
    g = torch.Generator().manual_seed(0)
    x = torch.rand(args.batch, 61, 3, generator=g)
    u = torch.rand(args.batch, 61, 1, generator=g)
    params = torch.rand(args.batch, 3, generator=g)

    print(f"threads={args.threads} batch={args.batch} repeats={args.repeats} (median), random weights")
    print(f"{'model':<16} {'train step s':>12} {'ratio':>6} {'identify+predict ms (B=1)':>26} {'ratio':>6}")
    base_train = base_pred = None
    for name, (model, solver) in models.items():
        extra = {"params": params} if isinstance(model, Oracle) else {}
        extra1 = {"params": params[:1]} if extra else {}

        def train_step() -> None:
            model.zero_grad()
            out = model.training_loss(x, u, teacher_forcing=0.0, generator=torch.Generator().manual_seed(1), **extra)
            out["loss"].backward()

        @torch.no_grad()
        def infer() -> None:
            model.identify(x[:1, :30], u[:1, :30], **extra1)
            model.predict(x[:1, :30], u[:1, :30], x[:1, 30], u[:1, 30:60], solver=solver, **extra1)

        t_train = _time(train_step, args.repeats)
        t_pred = _time(infer, max(args.repeats, 5))
        base_train = base_train or t_train
        base_pred = base_pred or t_pred
        print(f"{name:<16} {t_train:>12.3f} {t_train / base_train:>6.1f} {1e3 * t_pred:>26.1f} {t_pred / base_pred:>6.1f}")


if __name__ == "__main__":
    main()
