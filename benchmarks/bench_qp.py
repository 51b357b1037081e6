"""Latent QP solve time: warm (one OSQP workspace, values updated, warm-started with the
previous plan shifted) vs cold (baseline: a fresh workspace set up for every solve).

Receding-horizon sequence on a random latent system (nz 16, nu 1, horizon 24, |u| ≤ 2):
every step the model is perturbed (as re-identification does), the QP is solved, the first
control applied to the model. Both variants solve the same problems; the table reports
wall time per solve (condensing + OSQP, median and p95), OSQP's own solve time, iterations,
and the cold/warm ratio; ``batched`` is the controller's path (one batched condensing for
all instances of a step, its per-instance share added; different start states, so no
warm start from the previous problem). Run: ``python benchmarks/bench_qp.py [--steps 300]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def problems(steps: int, nz: int, seed: int):
    rng = np.random.default_rng(seed)
    A0 = np.eye(nz) + 0.05 * rng.normal(size=(nz, nz))
    A0 *= 1.02 / np.abs(np.linalg.eigvals(A0)).max()  # mildly unstable, like upright
    B = 0.1 * rng.normal(size=(nz, 1))
    o = 0.01 * rng.normal(size=nz)
    M = rng.normal(size=(nz, 3))
    Q = M @ M.T + 1e-3 * np.eye(nz)
    R = np.array([[1e-3]])
    z = 2.0 * rng.normal(size=nz)
    for _ in range(steps):
        yield A0 + 0.002 * rng.normal(size=(nz, nz)), B, o, Q, R, 5 * Q, z
        z = None  # the caller feeds back the next state


def run(variant: str, steps: int, nz: int, horizon: int, seed: int) -> dict[str, np.ndarray]:
    from vcnode.mpc.qp import LatentQP

    qp = LatentQP(nz, 1, horizon)
    wall, osqp_t, iters, first = [], [], [], []
    z = None
    for A, B, o, Q, R, Qf, z_init in problems(steps, nz, seed):
        z = z_init if z is None else z
        if variant == "cold":
            qp = LatentQP(nz, 1, horizon)
        t0 = time.perf_counter()
        sol = qp.solve(A, B, o, z, np.zeros(nz), Q, R, Qf)
        wall.append(time.perf_counter() - t0)
        assert sol.solved, sol.status
        ws = qp._ws[False].solver  # the OSQP workspace's own timing of the last solve
        info = ws._derivative_cache["results"].info
        osqp_t.append(info.solve_time + (info.setup_time if variant == "cold" else info.update_time))
        iters.append(sol.iterations)
        first.append(sol.u[0, 0])
        z = A @ z + B[:, 0] * sol.u[0, 0] + o
    return {"wall": np.array(wall), "osqp": np.array(osqp_t), "iters": np.array(iters), "u0": np.array(first)}


def run_batched(steps: int, nz: int, horizon: int, seed: int) -> dict[str, np.ndarray]:
    """The controller's path: all problems condensed in one batched call (as E instances of
    one control step), then solved one by one on one warm workspace."""
    from vcnode.mpc.condense import condense
    from vcnode.mpc.qp import LatentQP

    probs = list(problems(steps, nz, seed))
    rng = np.random.default_rng(seed + 1)
    z0 = np.stack([p[6] if p[6] is not None else rng.normal(size=nz) for p in probs])
    A = np.stack([p[0] for p in probs])
    B, o, Q, R, Qf = probs[0][1], probs[0][2], probs[0][3], probs[0][4], probs[0][5]
    qp = LatentQP(nz, 1, horizon)
    E = len(probs)
    t0 = time.perf_counter()
    cq = condense(A, np.repeat(B[None], E, 0), np.repeat(o[None], E, 0), z0, np.zeros(nz), Q, R, Qf, horizon,
                  with_gamma=False)
    share = (time.perf_counter() - t0) / E
    wall, osqp_t, iters, first = [], [], [], []
    for i in range(E):
        sol = qp.solve_condensed(cq.P[i], cq.q[i], None, cq.free[i])
        assert sol.solved, sol.status
        info = qp._ws[False].solver._derivative_cache["results"].info
        wall.append(share + sol.solve_time_s)
        osqp_t.append(info.solve_time + info.update_time)
        iters.append(sol.iterations)
        first.append(sol.u[0, 0])
    return {"wall": np.array(wall), "osqp": np.array(osqp_t), "iters": np.array(iters), "u0": np.array(first)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--nz", type=int, default=16)
    parser.add_argument("--horizon", type=int, default=24)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    res = {v: run(v, args.steps, args.nz, args.horizon, args.seed) for v in ("cold", "warm")}
    res["batched"] = run_batched(args.steps, args.nz, args.horizon, args.seed)
    print(f"latent QP, nz {args.nz}, horizon {args.horizon}, {args.steps} receding-horizon solves (ms per solve)")
    print(f"{'variant':8} {'wall med':>9} {'wall p95':>9} {'osqp med':>9} {'iters med':>9}")
    for v, r in res.items():
        print(f"{v:8} {np.median(r['wall'])*1e3:9.3f} {np.percentile(r['wall'], 95)*1e3:9.3f} "
              f"{np.median(r['osqp'])*1e3:9.3f} {np.median(r['iters']):9.0f}")
    ratio_b = np.median(res["cold"]["wall"]) / np.median(res["batched"]["wall"])
    print(f"cold / batched-condensing per instance (the controller's path): wall {ratio_b:.2f}x")
    ratio = np.median(res["cold"]["wall"]) / np.median(res["warm"]["wall"])
    ratio_osqp = np.median(res["cold"]["osqp"]) / np.median(res["warm"]["osqp"])
    print(f"cold / warm (baseline / ours): wall {ratio:.2f}x, osqp {ratio_osqp:.2f}x; "
          f"max |Δu0| {np.abs(res['cold']['u0'] - res['warm']['u0']).max():.2e}")


if __name__ == "__main__":
    main()
