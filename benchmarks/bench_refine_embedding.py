"""Test-time refinement of the dynamics embedding d: does fitting d to the context window
lower the 30-step prediction error? (It does not: ``docs/experiments/2026-12-16-where-it-fails.md``.)

Inputs: the identification benchmark's held-out windows (``heldout_windows``, seed 12345) of
the checkpoint. Baseline, in the same run on the same windows: the posterior mean of d, as
``evaluate identify`` predicts. Refined: d starts at the posterior mean and Adam minimises the
mean squared error of the decoded rollout of the context itself, from ``x[0]`` under
``u[0:30]`` against ``x[1:31]`` (all observed; nothing from the future), plus ``prior``·½‖d‖²
(the ELBO's prior, weighted). Printed: the context's own MSE and the 30-step future RMSE
(``x[31:61]`` from ``x[30]``; min-max units, as ``evaluate identify``), and the mean distance
moved from the posterior mean.
Run: ``python benchmarks/bench_refine_embedding.py [--windows 300]``.
"""

from __future__ import annotations

import argparse

import torch

from vcnode.evaluate.identify import _Runner, heldout_windows
from vcnode.models.checkpoint import load_checkpoint
from vcnode.models.latent import zoh_discretise
from vcnode.models.solvers import rollout_discrete

CONTEXT = 30
#: (learning rate, Adam steps, prior weight)
SETTINGS = ((0.01, 3, 0.0), (0.003, 10, 0.0), (0.01, 10, 0.0), (0.03, 50, 1e-4), (0.03, 150, 1e-4), (0.03, 50, 1e-3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="assets/models/mujoco-pendulum-vcnodeti")
    ap.add_argument("--windows", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(1)
    loaded = load_checkpoint(args.model)
    runner = _Runner(loaded)
    model = runner.model
    for p in model.parameters():
        p.requires_grad_(False)
    x, u, params, _ = heldout_windows(loaded, args.windows, 12345)
    xt, ut, _ = runner.tensors(x, u, params)  # min-max normalised: the RMSE's units

    def decoded(d: torch.Tensor, start: int, steps: int) -> torch.Tensor:
        disc = zoh_discretise(model.system(d))
        return model.decode(rollout_discrete(disc, model.encode(xt[:, start]), ut[:, start:start + steps]))

    def context_mse(d: torch.Tensor) -> torch.Tensor:  # (W,)
        return ((decoded(d, 0, CONTEXT) - xt[:, 1:CONTEXT + 1]) ** 2).mean(dim=(1, 2))

    def future_rmse(d: torch.Tensor) -> float:
        with torch.no_grad():
            return float(((decoded(d, CONTEXT, 30) - xt[:, CONTEXT + 1:]) ** 2).mean().sqrt())

    with torch.no_grad():
        mean, _ = model.posterior(xt[:, :CONTEXT], ut[:, :CONTEXT])
    print(f"{args.windows} windows of {args.model}")
    print(f"{'d':<38} {'context MSE':>12} {'30-step RMSE':>13} {'|d - mean|':>11}")
    print(f"{'posterior mean (baseline)':<38} {context_mse(mean).mean().item():>12.5f} {future_rmse(mean):>13.4f} {0.0:>11.3f}")
    for lr, steps, prior in SETTINGS:
        d = mean.clone().requires_grad_(True)
        opt = torch.optim.Adam([d], lr=lr)
        for _ in range(steps):
            opt.zero_grad()
            (context_mse(d) + prior * 0.5 * (d ** 2).sum(-1)).sum().backward()
            opt.step()
        d = d.detach()
        label = f"Adam lr {lr:g}, {steps} steps, prior {prior:g}"
        print(f"{label:<38} {context_mse(d).mean().item():>12.5f} {future_rmse(d):>13.4f} "
              f"{(d - mean).norm(dim=-1).mean().item():>11.3f}")


if __name__ == "__main__":
    main()
