"""What the identified embedding d knows about the pendulum, and the 30-step RMSE by its rate.

For each checkpoint, on the identification benchmark's windows (``heldout_windows``, 1000 at seed
12345 by default, the same as ``evaluate identify``): the 30-step RMSE (min-max units) overall and
per third of g/l (the rate of θ̈ = 3g/(2l)·sin θ + 3/(m l²)·u), and the R² of a quadratic ridge
read-out of the posterior mean d (fitted on 70 % of the windows, scored on the rest) for
log(3g/2l) and log(3/(m l²)), the two combinations the dynamics depend on. The first checkpoint
is the baseline; the ratio column is each RMSE over its.

    python benchmarks/bench_embedding_probe.py [--models DIR ...] [--episodes 1000] [--seed 12345]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from vcnode.evaluate.identify import _Runner, heldout_windows
from vcnode.models.checkpoint import load_checkpoint

DEFAULT = ["assets/models/mujoco-pendulum-vcnodeti-ensemble/members/ft1", "assets/models/mujoco-pendulum-vcnodeti"]


def quadratic_r2(d: np.ndarray, y: np.ndarray, train: int) -> float:
    """Held-out R² of a ridge fit of ``y (W,)`` on ``[1, d, d⊗d]`` from ``d (W, E)``."""
    feats = np.concatenate([d, (d[:, :, None] * d[:, None, :]).reshape(len(d), -1), np.ones((len(d), 1))], axis=1)
    a, b = feats[:train], y[:train]
    w = np.linalg.solve(a.T @ a + 1e-3 * np.eye(a.shape[1]), a.T @ b)
    res = y[train:] - feats[train:] @ w
    return float(1.0 - res.var() / y[train:].var())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", nargs="+", default=DEFAULT)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=12345)
    args = ap.parse_args()
    torch.set_num_threads(1)
    x, u, p, _ = heldout_windows(load_checkpoint(args.models[0]), args.episodes, args.seed)
    g, m, l = p.T
    third = np.digitize(g / l, np.quantile(g / l, [1 / 3, 2 / 3]))
    targets = (np.log(3 * g / (2 * l)), np.log(3 / (m * l * l)))
    train = int(0.7 * len(x))
    print(f"{len(x)} windows (seed {args.seed}); thirds of g/l split at {np.quantile(g / l, 1 / 3):.1f}, "
          f"{np.quantile(g / l, 2 / 3):.1f}")
    print(f"{'model':<62} {'rmse':>7} {'ratio':>6} {'slow':>7} {'near':>7} {'fast':>7} {'R2 a':>6} {'R2 b':>6}")
    base = None
    for path in args.models:
        runner = _Runner(load_checkpoint(path))
        pred = runner.predict_raw(x, u, p)
        sq = ((runner.x_norm.transform(x[:, 31:61]) - runner.x_norm.transform(pred)) ** 2).mean(axis=(1, 2))
        xt, ut, _ = runner.tensors(x, u, p)
        with torch.no_grad():
            d = runner.model.posterior(xt[:, :30], ut[:, :30])[0].double().numpy()
        rmse = float(np.sqrt(sq.mean()))
        base = rmse if base is None else base
        per = [float(np.sqrt(sq[third == k].mean())) for k in range(3)]
        r2 = [quadratic_r2(d, y, train) for y in targets]
        print(f"{path:<62} {rmse:7.4f} {rmse / base:6.3f} {per[0]:7.4f} {per[1]:7.4f} {per[2]:7.4f} {r2[0]:6.2f} {r2[1]:6.2f}")


if __name__ == "__main__":
    main()
