"""Multi-start SQP (``sqp_starts="shifted,high,low"``: everywhere, and away from upright (the
default, the pendulum task's ``multi_start_away``)) against the single shifted-plan start
(the baseline), on the same control steps, in the same run.

Inputs: E randomised pendulums (seed 5, gym starts) run in closed loop by the single-start learned
controller; at steps 40, 80 and 120 the last 30 observed pairs and the current state, with
each instance's previous plan, are handed to a fresh controller of each variant (the same
previous plans, so all start from the same shifted plan). Printed per step and variant: the
planning time per instance and step (median over instances, ms, one thread: the ``qp``
latency of the evaluation; the median of 5 identical calls), its ratio to the baseline's, the share of instances whose plan differs from the
baseline's (another start won), and the median and lowest ratio of the applied plan's planned
cost to the baseline's. A second table runs whole episodes (``--episodes`` instances per start
set, seed 6, 200 steps) with each variant and gives the planning seconds per episode (the sum
of the ``qp`` latency over its controlled steps, median over the episodes; what a long
evaluation pays) and its ratio to the baseline's.
Run: ``python benchmarks/bench_multi_start.py [--model assets/models/mujoco-pendulum-vcnodeti] [--instances 64] [--episodes 32]``.
"""

from __future__ import annotations

import argparse
import numpy as np
import torch

from vcnode.data.randomize import sample_params
from vcnode.mpc.pendulum.success import success_cadm
from vcnode.models.ensemble import load_predictor
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.tasks import latent_mpc
from vcnode.mpc.excitation import make_excitation
from vcnode.systems.pendulum import Pendulum

STEPS = (40, 80, 120)
#: timed calls per variant and step
REPEATS = 5


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="assets/models/mujoco-pendulum-vcnodeti")
    ap.add_argument("--instances", type=int, default=64)
    ap.add_argument("--episodes", type=int, default=32)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_predictor(args.model)
    system = Pendulum()
    rng = np.random.default_rng(5)
    E = args.instances
    params = sample_params(system, E, rng)
    plans = {}
    base = {"sqp_starts": "shifted"}
    driver = latent_mpc(model, settings=base)

    def keep_plans(t: int) -> None:  # after step t: the previous plans of step t + 1
        if t + 1 in STEPS and driver.plans is not None:
            plans[t + 1] = driver.plans.copy()

    ep = run_batch(system, params, system.initial_state(rng, E, "gym"), driver, steps=max(STEPS) + 1,
                   excitation=make_excitation("pump", E, 0, 30), history=30, on_step=keep_plans)
    variants = {
        "single (baseline)": base,
        "multi": {"multi_start_away": False},
        "multi, away (default)": {},
    }
    probe = latent_mpc(model, settings={**base, "offset_steps": 0})
    print(f"{E} instances, model {args.model}; planning ms per instance and step (median)")
    print(f"{'step':>5} {'variant':>18} {'planning ms':>12} {'ratio':>6} {'won by another':>15} "
          f"{'cost ratio median':>18} {'best':>6}")
    for t in STEPS:
        xh, uh, obs = ep.obs[:, t - 30:t], ep.u[:, t - 30:t], ep.obs[:, t]
        # planned cost of each applied plan under the same identified models and targets
        ident = model.identify(xh, uh)
        A, B, o = (np.asarray(m, dtype=np.float64) for m in (ident.A_d, ident.B_d, ident.o_d))
        z0 = np.asarray(model.encode(obs), dtype=np.float64)
        target = np.broadcast_to(probe.zero, (E, len(probe.zero)))
        ref = None
        for name, cfg in variants.items():
            times = []
            for _ in range(REPEATS):  # same inputs, same plans; the median call's time
                ctrl = latent_mpc(model, settings=cfg)
                ctrl.plans = plans[t].copy() if t in plans else None
                _, info = ctrl.act_batch(xh, uh, obs)
                times.append(float(np.median(info.qp_s)) * 1e3)
            cost = probe.planner.plan_cost(A, B, o, z0, info.plan, target)
            ms = float(np.median(times))
            if ref is None:
                ref = (info.plan, cost, ms)
            won = np.mean(np.any(np.abs(info.plan - ref[0]) > 1e-3, axis=(1, 2)))
            ratio = cost / ref[1]
            print(f"{t:>5} {name:>18} {ms:>12.2f} {ms / ref[2]:>6.2f} {won:>15.2f} {np.median(ratio):>18.3f} "
                  f"{ratio.min():>6.3f}")
    print("(cost ratios: the planned cost under the identified model without the offset correction and "
          "with the target's own round trip, so for instances held near upright they are approximate)")
    episodes(model, system, variants, args.episodes)


def episodes(model, system, variants: dict, n: int) -> None:
    """The second table: whole episodes per variant, planning seconds per episode."""
    rng = np.random.default_rng(6)
    params = sample_params(system, n, rng)
    starts = {s: system.initial_state(np.random.default_rng(7), n, s) for s in ("gym", "down")}
    print(f"\nwhole episodes ({n} per start, seed 6, 200 steps): planning s per episode (median), ratio, CaDM-rule successes")
    print(f"{'start':>5} {'variant':>20} {'planning s':>11} {'ratio':>6} {'successes':>10}")
    for start, state0 in starts.items():
        ref = None
        for name, cfg in variants.items():
            ep = run_batch(system, params, state0, latent_mpc(model, settings=cfg), steps=200,
                           excitation=make_excitation("pump", n, 0, 30), history=30)
            per_episode = float(np.median(np.nansum(ep.qp_s, axis=1)))
            ref = per_episode if ref is None else ref
            print(f"{start:>5} {name:>20} {per_episode:>11.3f} {per_episode / ref:>6.2f} {int(success_cadm(ep.theta).sum()):>10}")


if __name__ == "__main__":
    main()
