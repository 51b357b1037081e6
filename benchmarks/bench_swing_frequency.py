"""Does the identified model get a pendulum's speed right, per g/l? The small-swing check.

Instances: ``--n`` pendulums (``sample_params``, seed ``--seed``), each hanging within 0.8 rad
of the bottom, driven 30 steps by uniform random torques in ±1 N·m (the context window), then
left to swing freely for 40 steps. The model identifies from the window and predicts the free
swing; the truth is the simulator's. Printed per tercile of g/l (the rate of the dynamics,
θ̈ = 3g/(2l)·sin θ + 3/(m l²)·u): the time scale s that best maps the prediction onto the
truth (least squares of θ_pred(k) against θ_true(s·k), k = 1 … 30, s on a grid 0.7 … 1.3;
> 1: the model runs fast). The baseline is the truth itself, s = 1.
Run: ``python benchmarks/bench_swing_frequency.py [--n 600 --seed 5]``.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from vcnode.data.randomize import sample_params
from vcnode.models.predictor import Predictor
from vcnode.mpc.sqp import rollout
from vcnode.systems import get_system

CONTEXT, FREE = 30, 40


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="assets/models/mujoco-pendulum-vcnodeti")
    ap.add_argument("--n", type=int, default=600)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    system = get_system("pendulum")
    model = Predictor.load(args.model)
    n = args.n
    params = sample_params(system, n, rng)
    state = np.stack([np.pi + rng.uniform(-0.8, 0.8, n), rng.uniform(-1, 1, n)], axis=1)
    u = np.zeros((n, CONTEXT + FREE, 1))
    u[:, :CONTEXT, 0] = rng.uniform(-1, 1, (n, CONTEXT))
    states = [state]
    for t in range(CONTEXT + FREE):
        state = system.step(state, u[:, t], params)
        states.append(state)
    states = np.stack(states, axis=1)  # (n, T+1, 2)
    obs = system.observe(states.reshape(-1, 2)).reshape(n, CONTEXT + FREE + 1, -1)
    ident = model.identify(obs[:, :CONTEXT], u[:, :CONTEXT])
    z = rollout(*(np.asarray(a, dtype=np.float64) for a in (ident.A_d, ident.B_d, ident.o_d)),
                np.asarray(model.encode(obs[:, CONTEXT]), dtype=np.float64), u[:, CONTEXT:])
    x = model.decode(z.reshape(-1, z.shape[-1])).reshape(n, FREE, -1)
    pred = np.unwrap(np.arctan2(x[..., 1], x[..., 0]) % (2 * np.pi), axis=1)  # around π: no wrap at the bottom
    true = np.unwrap(states[:, CONTEXT + 1:, 0] % (2 * np.pi), axis=1)
    grid, k = np.linspace(0.7, 1.3, 61), np.arange(1, 31)
    steps = np.arange(1, FREE + 1)
    scale = np.array([grid[np.argmin([np.mean((pred[i, k - 1] - np.interp(s * k, steps, true[i])) ** 2) for s in grid])]
                      for i in range(n)])
    rate = params[:, 0] / params[:, 2]
    edges = np.quantile(rate, [0, 1 / 3, 2 / 3, 1])
    print(f"{n} pendulums (seed {args.seed}) of {args.model}: time scale of the predicted free swing against the truth")
    print(f"{'g/l (1/s²)':<14} {'n':>4} {'median s':>9} {'mean s':>7} {'truth':>6}")
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (rate >= lo) & (rate <= hi)
        print(f"{lo:5.1f} – {hi:5.1f}  {sel.sum():>4} {np.median(scale[sel]):>9.3f} {scale[sel].mean():>7.3f} {1.0:>6.3f}")
    print(f"correlation of log s with log g/l: {np.corrcoef(np.log(scale), np.log(rate))[0, 1]:+.2f}")


if __name__ == "__main__":
    main()
