"""Where the identified model errs on a swing-up: its prediction of a pendulum approaching upright.

Instances: the evaluation's (``draw_instances``, seed ``--seed``, Gymnasium starts, pumping
excitation) with m·g·l/2 in ``--bin`` (N·m), the first ``--take`` of them; or, with
``--failed OUTCOMES.npz`` (``evaluate control --outcomes``), the first ``--take`` in the bin
whose learned controller failed CaDM's rule from Gymnasium's starts in that run. Both the learned
latent MPC and the true-dynamics iLQR run them in closed loop; the table's first part says how
the episodes ended (:mod:`vcnode.evaluate.failure_modes`). Then, on each controller's own
episodes, every 2nd step from 30 to 180: the model identifies from the last 30 steps and
predicts the next 16 under the torques that were applied (what MPC relies on, with the plan
replaced by what happened). Scored at horizons h = 4, 8, 12, 16:

- ``|err| all``: mean absolute angle error over all these predictions (rad), the baseline;
- ``approach``: the predictions that start in the lower half (cos θ < 0.3) and whose true
  state at t + h is within 0.5 rad of upright, i.e. a swing arriving at the top. For these,
  ``along`` is the mean signed angle error along the direction of motion (negative: the model
  has the pendulum behind where it is, with less energy) and ``speed along`` the same for θ̇.

A model that is behind on the approach makes the MPC pump more than it should, and the
pendulum arrives too fast to be caught (``over_the_top``).

The last table is the model's torque authority (what ``PendulumSwingUp.swing_torque_scale``
compensates): from the same states, every 6th step, more than 0.5 rad from upright, the spread
of θ̇ between constant +2 and -2 N·m after k = 1, 4, 10 steps, the model's over the true
system's (median and quartiles; above 1: the model credits the torque with more effect than it has).
Run: ``python benchmarks/bench_approach_bias.py [--take 40 --seed 7 --bin 4,8] [--failed FILE.npz]``.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from vcnode.evaluate.breakdown import gravity_torque
from vcnode.evaluate.control import ControlEvalConfig, draw_instances, episode_excitation, make_controller
from vcnode.mpc.pendulum.success import success_cadm, success_strict
from vcnode.evaluate.failure_modes import MODES, episode_modes
from vcnode.models.predictor import Predictor
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.sqp import rollout
from vcnode.systems import get_system
from vcnode.systems.pendulum import angle_normalize as wrap

HORIZONS = (4, 8, 12, 16)
CONTEXT = 30


def prediction_errors(model: Predictor, system, state: np.ndarray, u: np.ndarray) -> dict[int, dict[str, float]]:
    """Errors of the model's 16-step predictions along episodes ``state (E, T+1, 2)``, ``u (E, T, 1)``."""
    obs = system.observe(state.reshape(-1, 2)).reshape(*state.shape[:2], -1)
    th, w = wrap(state[..., 0]), state[..., 1]
    rows: dict[int, dict[str, list]] = {h: {"all": [], "along": [], "speed": [], "abs": []} for h in HORIZONS}
    H = max(HORIZONS)
    for t in range(CONTEXT, state.shape[1] - 1 - H, 2):
        ident = model.identify(obs[:, t - CONTEXT:t], u[:, t - CONTEXT:t])
        z = rollout(*(np.asarray(a, dtype=np.float64) for a in (ident.A_d, ident.B_d, ident.o_d)),
                    np.asarray(model.encode(obs[:, t]), dtype=np.float64), u[:, t:t + H])
        x = model.decode(z.reshape(-1, z.shape[-1])).reshape(len(state), H, -1)
        pth, pw = np.arctan2(x[..., 1], x[..., 0]), x[..., 2]
        for h in HORIZONS:
            err = wrap(pth[:, h - 1] - th[:, t + h])
            rows[h]["all"].append(np.abs(err))
            arrive = (np.abs(th[:, t + h]) < 0.5) & (np.cos(th[:, t]) < 0.3)
            motion = np.where(np.abs(w[:, t + h]) > 0.3, np.sign(w[:, t + h]), np.sign(w[:, t]))
            rows[h]["along"].append((err * motion)[arrive])
            rows[h]["speed"].append(((pw[:, h - 1] - w[:, t + h]) * motion)[arrive])
            rows[h]["abs"].append(np.abs(err)[arrive])
    def mean(parts: list) -> float:
        a = np.concatenate(parts)
        return float(a.mean()) if len(a) else float("nan")

    return {h: {"n": len(np.concatenate(r["along"])), "all": mean(r["all"]), "along": mean(r["along"]),
                "speed": mean(r["speed"]), "abs": mean(r["abs"])} for h, r in rows.items()}


AUTHORITY_STEPS = (1, 4, 10)


def torque_authority(model: Predictor, system, state: np.ndarray, u: np.ndarray, params: np.ndarray) -> dict[int, np.ndarray]:
    """Per k of :data:`AUTHORITY_STEPS`: ratios ``(n,)`` of the model's θ̇ spread between constant
    +2 and -2 N·m after k steps to the true system's, over the states of episodes ``state (E, T+1, 2)``,
    ``u (E, T, 1)`` (parameters ``params (E, P)``) more than 0.5 rad from upright."""
    obs = system.observe(state.reshape(-1, 2)).reshape(*state.shape[:2], -1)
    K = max(AUTHORITY_STEPS)
    ratios: dict[int, list] = {k: [] for k in AUTHORITY_STEPS}
    for t in range(CONTEXT + 10, state.shape[1] - 1, 6):
        ident = model.identify(obs[:, t - CONTEXT:t], u[:, t - CONTEXT:t])
        A, B, o = (np.asarray(a, dtype=np.float64) for a in (ident.A_d, ident.B_d, ident.o_d))
        z0 = np.asarray(model.encode(obs[:, t]), dtype=np.float64)
        spread = {}
        for torque in (2.0, -2.0):
            U = np.full((len(state), K, 1), torque)
            x = model.decode(rollout(A, B, o, z0, U).reshape(-1, z0.shape[1])).reshape(len(state), K, -1)
            true, s = [], state[:, t]
            for _ in range(K):
                s = system.step(s, U[:, 0], params)
                true.append(s[:, 1])
            spread[torque] = (x[..., 2], np.stack(true, axis=1))
        away = np.cos(state[:, t, 0]) < np.cos(0.5)
        for k in AUTHORITY_STEPS:
            m = spread[2.0][0][:, k - 1] - spread[-2.0][0][:, k - 1]
            tr = spread[2.0][1][:, k - 1] - spread[-2.0][1][:, k - 1]
            ok = away & (np.abs(tr) > 1e-6)
            ratios[k].append(m[ok] / tr[ok])
    return {k: np.concatenate(r) for k, r in ratios.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="assets/models/mujoco-pendulum-vcnodeti")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--take", type=int, default=40)
    ap.add_argument("--bin", default="4,8", help="m·g·l/2 range lo,hi in N·m")
    ap.add_argument("--failed", help="outcomes .npz of an evaluation: take its learned controller's CaDM failures")
    args = ap.parse_args()
    torch.set_num_threads(1)
    lo, hi = (float(v) for v in args.bin.split(","))
    system = get_system("pendulum")
    cfg = ControlEvalConfig(model=args.model)
    if args.failed:
        with np.load(args.failed, allow_pickle=False) as f:
            params, starts, failed = f["params"], {"gym": f["start_state__gym"]}, ~f["gym__vcnode__cadm"]
        perlin = np.zeros((len(params), cfg.excitation_steps, 1))  # unused by the pumping excitation
        source = f"learned-controller CaDM failures of {args.failed}"
    else:
        params, starts, perlin = draw_instances(system, 20 * args.take, args.seed, cfg.excitation_steps)
        failed = np.ones(len(params), dtype=bool)
        source = f"seed {args.seed}"
    tg = gravity_torque(params)
    pick = np.flatnonzero((tg >= lo) & (tg < hi) & failed)[:args.take]
    model = Predictor.load(args.model)
    print(f"{len(pick)} instances with m·g·l/2 in [{lo:g}, {hi:g}) N·m ({source}, gym starts) of {args.model}")
    print(f"{'controller':<11} {'CaDM':>6} " + " ".join(f"{m:>12}" for m in MODES))
    episodes = {}
    for name in ("vcnode", "ilqr"):
        ep = run_batch(system, params[pick], starts["gym"][pick], make_controller(name, params[pick], cfg),
                       steps=cfg.steps, excitation=episode_excitation(cfg, perlin[pick]), history=cfg.excitation_steps)
        cadm, strict = success_cadm(ep.theta), success_strict(ep.theta, ep.state[..., 1])
        modes = episode_modes(ep.theta, cadm, strict, ep.excitation_steps)
        print(f"{name:<11} {cadm.mean():6.1%} " + " ".join(f"{np.mean(modes == m):12.1%}" for m in MODES))
        episodes[name] = ep
    print()
    print(f"{'episodes of':<11} {'h':>3} {'|err| all':>10} {'n approach':>11} {'|err| approach':>15} {'along':>7} {'speed along':>12}")
    for name, ep in episodes.items():
        for h, r in prediction_errors(model, system, ep.state, ep.u).items():
            if r["n"]:
                print(f"{name:<11} {h:>3} {r['all']:>10.3f} {r['n']:>11d} {r['abs']:>15.3f} {r['along']:>+7.3f} {r['speed']:>+12.2f}")
            else:
                print(f"{name:<11} {h:>3} {r['all']:>10.3f} {0:>11d} {'-':>15} {'-':>7} {'-':>12}")
    print()
    print(f"{'episodes of':<11} {'k':>3} {'n':>6} {'authority model/true: median':>29} {'q25':>6} {'q75':>6}")
    for name, ep in episodes.items():
        for k, r in torque_authority(model, system, ep.state, ep.u, params[pick]).items():
            q25, q50, q75 = np.quantile(r, [0.25, 0.5, 0.75]) if len(r) else (np.nan,) * 3
            print(f"{name:<11} {k:>3} {len(r):>6} {q50:>29.2f} {q25:>6.2f} {q75:>6.2f}")


if __name__ == "__main__":
    main()
