"""Planning pieces of the learned controller's Gauss–Newton step: ours against the previous
implementation (the baseline), on the same inputs, in the same run.

For E instances of one control step (real identifications of random pendulum windows,
horizon 24) and a model of latent size nz (the shipped model: 16; the shipped ensemble of
three: 48), it times

- **decoder Jacobian** along the 24 predicted latents: ``MLP.value_and_jacobian`` (one
  forward pass, masks, reverse products) vs ``torch.func`` ``vmap(jacrev)`` plus a separate
  decode (baseline);
- **stage costs + condensing**: ``condense_factored`` from the Gauss–Newton factors
  (``Q_k = J_kᵀ J_k + ρ_k I`` never formed) vs forming every ``Q_k`` and the dense backward
  recursion ``condense`` (baseline);
- **terminal cost**: ``riccati_terminal`` (15 steps of the Riccati recursion, products only)
  vs the structure-preserving doubling algorithm in 4 doublings (baseline, kept in this file),
  both the LQR cost-to-go over 16 steps.

Each row gives the median wall time (ms, one thread), the baseline / ours ratio and the
largest relative difference of the results. Run:
``python benchmarks/bench_planning.py [--model assets/models/mujoco-pendulum-vcnodeti] [--instances 250]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def doubling_terminal(A_d: np.ndarray, B_d: np.ndarray, Q: np.ndarray, R: np.ndarray, doublings: int) -> np.ndarray:
    """Baseline: the doubling algorithm (``A ← A (I + G H)⁻¹ A``, ``G ← G + A (I + G H)⁻¹ G Aᵀ``,
    ``H ← H + Aᵀ H (I + G H)⁻¹ A`` from ``A = A_d``, ``G = B R⁻¹ Bᵀ``, ``H = Q``)."""
    A, B = A_d.copy(), B_d
    E, nz, _ = B.shape
    G = B @ np.linalg.inv(R) @ B.transpose(0, 2, 1)
    Hm = np.broadcast_to(Q, (E, nz, nz)).copy()
    for _ in range(doublings):
        W = np.linalg.solve(np.eye(nz) + G @ Hm, np.concatenate([A, G], axis=2))
        WA, WG = W[:, :, :nz], W[:, :, nz:]
        At = A.transpose(0, 2, 1)
        A, G, Hm = A @ WA, G + A @ WG @ At, Hm + At @ Hm @ WA
        Hm = 0.5 * (Hm + Hm.transpose(0, 2, 1))
    return Hm


def timed(fn, repeats: int):
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times)) * 1e3


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))


def inputs(model, E: int, horizon: int, seed: int):
    """Identified systems, current latents and a predicted latent trajectory per instance."""
    from vcnode.data.randomize import sample_params
    from vcnode.systems import get_system

    system = get_system("pendulum")
    rng = np.random.default_rng(seed)
    params = sample_params(system, E, rng)
    state = system.initial_state(rng, E, "gym")
    xs, us = [], []
    for _ in range(31):
        u = rng.uniform(-2, 2, size=(E, 1))
        xs.append(system.observe(state))
        us.append(u)
        state = system.step(state, u, params)
    x_hist, u_hist = np.stack(xs[:30], 1), np.stack(us[:30], 1)
    ident = model.identify(x_hist, u_hist)
    A, B, o = (np.asarray(v, dtype=np.float64) for v in (ident.A_d, ident.B_d, ident.o_d))
    z0 = np.asarray(model.encode(xs[30]), dtype=np.float64)
    U = rng.uniform(-2, 2, size=(E, horizon, 1))
    z_bar, z = np.empty((E, horizon, len(z0[0]))), z0
    for k in range(horizon):
        z = np.einsum("eij,ej->ei", A, z) + B[:, :, 0] * U[:, k] + o
        z_bar[:, k] = z
    return A, B, o, z0, z_bar


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+",
                        default=["assets/models/mujoco-pendulum-vcnodeti", "assets/models/mujoco-pendulum-vcnodeti-ensemble"])
    parser.add_argument("--instances", type=int, default=250)
    parser.add_argument("--horizon", type=int, default=24)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    import torch
    from torch.func import jacrev, vmap

    from vcnode.models.ensemble import load_predictor
    from vcnode.mpc.cost import decoded_target, factored_weights, gauss_newton_factors, riccati_terminal
    from vcnode.mpc.pendulum import PendulumSwingUp
    from vcnode.mpc.condense import condense, condense_factored

    torch.set_num_threads(1)
    task = PendulumSwingUp()
    R = task.control_weight
    H, E = args.horizon, args.instances
    print(f"planning pieces of one Gauss–Newton step, {E} instances, horizon {H}, one thread (ms, median of {args.repeats})")
    print(f"{'model':48} {'nz':>3} {'piece':26} {'baseline':>9} {'ours':>8} {'ratio':>6} {'max rel diff':>12}")
    for path in args.models:
        model = load_predictor(path)
        members = getattr(model, "members", [model])
        A, B, o, z0, z_bar = inputs(model, E, H, args.seed)
        nz = z0.shape[1]
        flat = z_bar.reshape(-1, nz).astype(np.float32)

        cuts = np.cumsum([0] + [m.latent_dim for m in members])

        def autograd_jacobian():  # the baseline: each member's decode, then vmap(jacrev) of it
            xs, js = [], []
            for m, a, b in zip(members, cuts[:-1], cuts[1:]):
                with torch.no_grad():
                    jac = vmap(jacrev(m.model.decode))(torch.as_tensor(flat[:, a:b]))
                scale = torch.as_tensor(m.x_norm.scale, dtype=torch.float32)[:, None]
                xs.append(m.decode(flat[:, a:b]))
                js.append((jac * scale).numpy() / len(members))
            return np.mean(xs, axis=0), np.concatenate(js, axis=-1)

        (x0, j0), t_base = timed(autograd_jacobian, args.repeats)
        (x1, j1), t_ours = timed(lambda: model.decode_with_jacobian(flat), args.repeats)
        rows = [("decoder Jacobian", t_base, t_ours, max(rel(j0, j1), rel(x0, x1)))]

        J, rho, z_t = gauss_newton_factors(model, task, z_bar, 1e-3, decoded_target(model, task))
        Qf = riccati_terminal(A, B, factored_weights(J[:, -1], rho[:, -1]), R, 4)
        dense, t_base = timed(lambda: condense(A, B, o, z0, z_t, factored_weights(J, rho), R, Qf, H, with_gamma=False),
                              args.repeats)
        fact, t_ours = timed(lambda: condense_factored(A, B, o, z0, z_t, J, rho, R, Qf, H, with_gamma=False),
                             args.repeats)
        rows.append(("stage costs + condensing", t_base, t_ours, max(rel(dense.P, fact.P), rel(dense.q, fact.q))))

        Q_last = factored_weights(J[:, -1], rho[:, -1])
        qd, t_base = timed(lambda: doubling_terminal(A, B, Q_last, R, 4), args.repeats)
        qr, t_ours = timed(lambda: riccati_terminal(A, B, Q_last, R, 4), args.repeats)
        rows.append(("terminal cost (16 steps)", t_base, t_ours, rel(qd, qr)))

        total_b, total_o = sum(r[1] for r in rows), sum(r[2] for r in rows)
        for name, tb, to, d in rows + [("sum of the three", total_b, total_o, float("nan"))]:
            print(f"{path:48} {nz:3d} {name:26} {tb:9.1f} {to:8.1f} {tb / to:6.2f} {d:12.1e}")


if __name__ == "__main__":
    main()
