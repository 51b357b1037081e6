"""What each cart-pole model identifies at upright, against the instance's true linearisation.

A balancing controller needs the local dynamics at upright right: the pole's unstable mode
(the true update's largest eigenvalue, |λ| ≈ 1.06–1.09 per 0.02 s step) and the sign and size
of the force's effect on θ̇. For ``--instances`` randomised cart-poles (seed ``--seed``) this
script runs the evaluation's 30-step excitation from ``CartPole-v1``'s starts (the nominal LQR
plus Perlin forces: the window the learned controller identifies a balancing pole from),
identifies each model from that window, and linearises the model's one-step map
``state -> decode(A encode(obs) + B F + o)`` at upright at rest by central differences.

Printed per model (medians over the instances): the largest |eigenvalue| of the learned and of
the true 4 × 4 Jacobian, ``∂θ̇'/∂θ`` and ``∂θ̇'/∂F`` of both, the share of instances whose
``∂θ̇'/∂F`` has the true sign, the learned map's θ̇ drift per step at upright with no force
(truth: 0), and its one-step error of θ̇ over the next 30 steps of the same excitation (each
step from the true state; the truth's row gives the size of the true per-step change of θ̇). Run: ``python benchmarks/bench_cartpole_upright.py [--instances 16] [--seed 99]
[--models DIR [DIR ...]]`` (models with a state encoder: not the CNODE-VAE).
"""

from __future__ import annotations

import argparse

import numpy as np

MODELS = ("assets/models/mujoco-cartpole-vcnodeti", "assets/models/mujoco-cartpole-vcnodeti-base",
          "assets/models/mujoco-cartpole-cnode")


class _NoForce:
    """Zero force after the excitation (only the excitation's window is used)."""

    name, needs_history = "zero", False

    def reset(self, n: int | None = None) -> None:
        pass

    def act_batch(self, obs_history, u_history, obs):
        return np.zeros((len(obs), 1)), {}


def balance_windows(n: int, seed: int):
    """The evaluation's instances ``params (n, 4)`` and 60 steps of its excitation from the
    balance starts (the first 30 are the window identified from): ``x (n, 61, 5)``, ``u (n, 60, 1)``."""
    from vcnode.evaluate.control_cartpole import draw_instances
    from vcnode.mpc.cartpole.excitation import CartPoleExcitation
    from vcnode.mpc.closed_loop import run_batch
    from vcnode.systems import get_system

    system = get_system("cartpole")
    params, starts, noise = draw_instances(system, n, seed, 60)
    ep = run_batch(system, params, starts["balance"], _NoForce(), steps=61,
                   excitation=CartPoleExcitation(n, 60, forces=noise), history=30)
    return params, ep.obs[:, :61], ep.u[:, :60]


def learned_jacobians(predictor, x: np.ndarray, u: np.ndarray, eps: float = 1e-3):
    """Identified from ``x[:, :30]``, ``u[:, :30]``: the one-step map's Jacobians at upright at
    rest, ``A (n, 4, 4)`` and ``B (n, 4)`` in state coordinates (x, ẋ, θ, θ̇), its drift there
    ``(n, 4)`` and its one-step |error| of θ̇ over steps 30..59 ``(n, 30)``."""
    from vcnode.mpc.cartpole.dynamics import state_from_obs

    ident = predictor.identify(x[:, :30], u[:, :30])
    n = len(x)
    z = predictor.encode(x[:, 30:60].reshape(-1, 5)).astype(np.float64).reshape(n, 30, -1)
    z = np.einsum("nij,nkj->nki", ident.A_d.astype(np.float64), z) + u[:, 30:60] * ident.B_d[:, None, :, 0] \
        + ident.o_d[:, None]
    ahead = predictor.decode(z.reshape(n * 30, -1).astype(np.float32)).reshape(n, 30, 5)
    one_step = np.abs(ahead[..., 4] - x[:, 31:61, 4])

    def step(i: int, s: np.ndarray, f: float) -> np.ndarray:
        obs = np.stack([s[:, 0], s[:, 1], np.cos(s[:, 2]), np.sin(s[:, 2]), s[:, 3]], axis=1)
        z = predictor.encode(obs).astype(np.float64)
        z = z @ ident.A_d[i].T.astype(np.float64) + f * ident.B_d[i][:, 0] + ident.o_d[i]
        return state_from_obs(predictor.decode(z.astype(np.float32)).astype(np.float64))[0]

    A, B, drift = np.empty((n, 4, 4)), np.empty((n, 4)), np.empty((n, 4))
    rest = np.zeros((1, 4))
    for i in range(n):
        for j in range(4):
            d = np.zeros((1, 4))
            d[0, j] = eps
            A[i, :, j] = (step(i, rest + d, 0.0) - step(i, rest - d, 0.0)) / (2 * eps)
        B[i] = (step(i, rest, eps) - step(i, rest, -eps)) / (2 * eps)
        drift[i] = step(i, rest, 0.0)
    return A, B, drift, one_step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=16)
    ap.add_argument("--seed", type=int, default=99)
    ap.add_argument("--models", nargs="+", default=list(MODELS))
    args = ap.parse_args()
    import torch

    from vcnode.models.predictor import Predictor
    from vcnode.mpc.cartpole.dynamics import upright_linearisation

    torch.set_num_threads(1)
    params, x, u = balance_windows(args.instances, args.seed)
    At, Bt = upright_linearisation(params)
    big = lambda A: np.abs(np.linalg.eigvals(A)).max(axis=1)  # noqa: E731
    print(f"{args.instances} cart-poles (seed {args.seed}), identified from the balance excitation's window; medians")
    print(f"{'model':44} {'max|λ|':>8} {'∂θ̇/∂θ':>8} {'∂θ̇/∂F':>8} {'sign ok':>8} {'θ̇ drift':>9} {'1-step θ̇':>9}")
    change = np.median(np.abs(np.diff(x[:, 30:61, 4], axis=1)))
    print(f"{'truth (the instance’s Euler update)':44} {np.median(big(At)):8.4f} {np.median(At[:, 3, 2]):8.4f} "
          f"{np.median(Bt[:, 3, 0]):8.4f} {'':>8} {0.0:9.4f} {change:9.4f}")
    for path in args.models:
        A, B, drift, one_step = learned_jacobians(Predictor.load(path), x, u)
        sign = np.mean(np.sign(B[:, 3]) == np.sign(Bt[:, 3, 0]))
        parts = path.rstrip("/").split("/")
        name = "/".join(parts[-2:]) if parts[-1] in ("best", "last") else parts[-1]
        print(f"{name:44} {np.median(big(A)):8.4f} {np.median(A[:, 3, 2]):8.4f} "
              f"{np.median(B[:, 3]):8.4f} {sign:8.0%} {np.median(drift[:, 3]):9.4f} {np.median(one_step):9.4f}")


if __name__ == "__main__":
    main()
