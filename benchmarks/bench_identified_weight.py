"""How well the identified model knows a pendulum's weight (:mod:`vcnode.mpc.pendulum.heaviness`).

Instances: the evaluation's (``draw_instances``, ``--instances`` of seed ``--seed``), from
``--start`` (``down`` or ``gym``) with the evaluation's pumping excitation for 30 steps. From that
window the shipped model identifies (A, B, o), and
:func:`~vcnode.mpc.pendulum.heaviness.identified_gravity_torque` reads the gravity torque off it. The
baseline is the truth, m·g·l/2 (N·m). The table gives the correlation and, per bin of the true
value, the median and the 10th and 90th percentiles of the estimate. It is what
``LatentMPCConfig.swing_torque_min_gravity`` gates on.

Run: ``python benchmarks/bench_identified_weight.py [--instances 400 --seed 777 --start down]``
(about 10 s).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from vcnode.evaluate.breakdown import gravity_torque
from vcnode.evaluate.control import draw_instances
from vcnode.models.predictor import Predictor
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.energy_lqr import EnergyLQRController
from vcnode.mpc.excitation import make_excitation
from vcnode.mpc.pendulum.heaviness import identified_gravity_torque
from vcnode.systems import get_system

BINS = ((0, 3), (3, 4), (4, 5), (5, 6), (6, 8), (8, np.inf))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="assets/models/mujoco-pendulum-vcnodeti")
    ap.add_argument("--instances", type=int, default=400)
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--start", choices=("down", "gym"), default="down")
    args = ap.parse_args()
    torch.set_num_threads(1)
    system = get_system("pendulum")
    params, starts, _ = draw_instances(system, args.instances, args.seed, 30)
    true = gravity_torque(params)
    model = Predictor.load(args.model)
    # 30 pumping steps; the controller never acts (the episode ends with the excitation)
    ep = run_batch(system, params, starts[args.start], EnergyLQRController(params), steps=30,
                   excitation=make_excitation("pump", len(params), 0, 30), history=30)
    ident = model.identify(ep.obs[:, :30], ep.u[:, :30])
    est = identified_gravity_torque(model, ident.A_d, ident.B_d, ident.o_d)
    ok = np.isfinite(est)
    print(f"{args.instances} instances, seed {args.seed}, {args.start} starts, model {args.model}")
    print(f"correlation with the true m·g·l/2: {np.corrcoef(est[ok], true[ok])[0, 1]:.3f} "
          f"({(~ok).sum()} without an estimate)")
    print("| true m·g·l/2 (N·m) | n | estimate median | 10th | 90th |")
    print("|---|---|---|---|---|")
    for lo, hi in BINS:
        m = ok & (true >= lo) & (true < hi)
        if m.any():
            q10, q50, q90 = np.quantile(est[m], [0.1, 0.5, 0.9])
            print(f"| {lo}–{hi if np.isfinite(hi) else ''} | {m.sum()} | {q50:.2f} | {q10:.2f} | {q90:.2f} |")


if __name__ == "__main__":
    main()
