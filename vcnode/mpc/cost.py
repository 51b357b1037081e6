"""The task's stage cost lifted into the latent space, and the terminal cost.

**Gauss–Newton lifting** (:func:`gauss_newton_factors`). The task's stage cost is
``‖r(x)‖²`` with the residual ``r = √w ⊙ diff(c(x), c⁰)`` on its coordinates ``c``
(:class:`vcnode.mpc.task.Task`). A fixed quadratic in z cannot follow it because the encoder
is nonlinear, so along the latent trajectory the model predicts for the current plan the
residual of the *decoded* state is linearised, ``r(decode(z)) ≈ r̄ + J (z - z̄)``, giving per
step ``Q_k = J_kᵀJ_k + ρ_k I`` (kept as its factors) and the target ``z_t,k`` where the
linearised residual vanishes: the latent cost equals the task cost at the linearisation points
and each QP stays convex.

**The residual's zero** ``c⁰``: by default the coordinates of ``decode(encode(x*))``
(:func:`decoded_target`), so the lifted target has exactly zero cost. Near the target the core
uses :func:`round_trip_target` instead, the autoencoder's round-trip error at the observed
state itself, so the lifted cost of ``encode(x)`` is the task cost of ``x``: a decoder that
reads a held state as nearer the target than it is would otherwise keep it there.

**Terminal cost** (:func:`riccati_terminal`): the identified system's LQR cost-to-go over
``2^doublings`` steps past the horizon, from the last stage's weights; only the learned model
is used. A task's extra scalar terminal term is merged into it by :func:`add_scalar_terminal`.
"""

from __future__ import annotations

import numpy as np

from vcnode.mpc.task import Task


def decoded_target(model, task: Task) -> np.ndarray:
    """``c⁰ (p,)``: the task coordinates of ``decode(encode(target))``, the autoencoder's
    reading of the target."""
    z_star = np.asarray(model.encode(task.target[None]), dtype=np.float32)
    x = np.asarray(model.decode(z_star), dtype=np.float64)
    return task.coordinates(x)[0][0]


def round_trip_target(model, task: Task, obs: np.ndarray) -> np.ndarray:
    """Per-instance zeros ``(E, p)``: ``c(target) + diff(c(decode(encode(obs))), c(obs))`` for
    ``obs (E, dx)``, the round-trip error at the observed state moved onto the target."""
    obs = np.asarray(obs, dtype=np.float64)
    x = np.asarray(model.decode(np.asarray(model.encode(obs), dtype=np.float32)), dtype=np.float64)
    error = task.difference(task.coordinates(x)[0], task.coordinates(obs)[0])
    return task.coordinates(task.target[None])[0] + error


def gauss_newton_factors(model, task: Task, z_bar: np.ndarray, ridge: float,
                         zero: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The task cost linearised along latent trajectories ``z_bar (E, K, nz)``.

    ``zero``: the residual's zero, ``(p,)``, ``(E, p)`` (per instance) or ``(E, K, p)``.
    Returns ``J (E,K,p,nz)`` (``∂r/∂x · ∂decode/∂z``), ``ρ (E,K)`` (the relative ridge
    ``ridge · ‖J‖²_F / nz``) and ``z_t (E,K,nz) = z̄ - Jᵀ (J Jᵀ)⁻¹ r̄``, float64."""
    zb = np.asarray(z_bar, dtype=np.float64)
    E, K, nz = zb.shape
    flat = zb.reshape(-1, nz).astype(np.float32)
    x, Jd = model.decode_with_jacobian(flat)  # (M, dx), (M, dx, nz)
    x, Jd = np.asarray(x, dtype=np.float64), np.asarray(Jd, dtype=np.float64)
    c, dc = task.coordinates(x)
    p = c.shape[1]
    z0 = np.asarray(zero, dtype=np.float64)
    z0 = np.broadcast_to(z0[:, None] if z0.ndim == 2 else z0, (E, K, p)).reshape(-1, p)
    sw = np.sqrt(task.weights)
    r = sw * task.difference(c, z0)  # (M, p)
    J = (sw[:, None] * dc) @ Jd  # (M, p, nz)
    ridge_k = ridge * np.maximum(np.einsum("mij,mij->m", J, J), 1e-12) / nz
    JJt = J @ J.transpose(0, 2, 1) + 1e-9 * np.eye(p)
    zt = flat.astype(np.float64) - (J.transpose(0, 2, 1) @ np.linalg.solve(JJt, r[:, :, None]))[:, :, 0]
    return J.reshape(E, K, p, nz), ridge_k.reshape(E, K), zt.reshape(E, K, nz)


def factored_weights(J: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """``Q = JᵀJ + ρ I``: ``J (..., p, nz)``, ``ρ (...)`` -> ``(..., nz, nz)``."""
    Q = np.swapaxes(J, -1, -2) @ J
    diag = np.arange(Q.shape[-1])
    Q[..., diag, diag] += rho[..., None]  # in place: no (..., nz, nz) temporaries
    return Q


def riccati_terminal(A_d: np.ndarray, B_d: np.ndarray, Q: np.ndarray, R: np.ndarray, doublings: int = 4,
                     max_ratio: float = 1e6) -> np.ndarray:
    """Terminal weights ``Qf (E, nz, nz)``: LQR cost-to-go of ``(A_d (E,nz,nz), B_d (E,nz,nu))``
    over ``2^doublings`` steps with stage cost ``zᵀQz + uᵀRu``, from ``2^doublings - 1`` steps
    of ``X ← Q + Aᵀ X A - Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A`` from ``X = Q`` (what the doubling
    algorithm reaches in ``doublings`` steps; for a few controls the batched recursion needs
    only products and nu × nu solves, the faster of the two). Instances whose result is
    non-finite or exceeds ``max_ratio · ‖Q‖`` get ``Qf = Q``."""
    A = np.asarray(A_d, dtype=np.float64)
    B = np.asarray(B_d, dtype=np.float64)
    E, nz, nu = B.shape
    Qb = np.broadcast_to(np.asarray(Q, dtype=np.float64), (E, nz, nz))
    R = np.asarray(R, dtype=np.float64)
    X = Qb.copy()
    At, Bt = A.transpose(0, 2, 1), B.transpose(0, 2, 1)
    with np.errstate(all="ignore"):
        for _ in range(2 ** max(doublings, 0) - 1):
            XA = X @ A
            BtXA = Bt @ XA  # (E, nu, nz)
            S = R + Bt @ (X @ B)
            gain = BtXA / S if nu == 1 else np.linalg.solve(S, BtXA)  # one control: a division, no LAPACK call
            X = Qb + At @ XA - BtXA.transpose(0, 2, 1) @ gain
        X = 0.5 * (X + X.transpose(0, 2, 1))
    norm_q = np.linalg.norm(Qb, axis=(1, 2))
    bad = ~(np.linalg.norm(X, axis=(1, 2)) <= max_ratio * norm_q)  # NaN and inf norms are bad too
    X[bad] = Qb[bad]
    return X


def add_scalar_terminal(Qf: np.ndarray, z_f: np.ndarray, z_bar: np.ndarray, h: np.ndarray,
                        grad: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The terminal ``(z - z_f)ᵀ Qf (z - z_f)`` plus ``weight · (h + ∂h (z - z̄))²`` (a scalar
    term linearised at ``z̄``) as one quadratic ``(z - z_f')ᵀ Qf' (z - z_f')`` + const:
    ``Qf' = Qf + w ∂hᵀ∂h``, ``z_f' = Qf'⁻¹ (Qf z_f + w ∂hᵀ (∂h z̄ - h))``. ``Qf (E,nz,nz)``
    positive definite, ``z_f, z_bar, grad (E,nz)``, ``h, weight (E,)``; an instance with
    weight 0 or a non-finite term keeps its ``Qf, z_f``."""
    w = np.where(np.isfinite(h) & np.all(np.isfinite(grad), axis=1), weight, 0.0)
    g = np.nan_to_num(grad)
    Qn = Qf + w[:, None, None] * g[:, :, None] * g[:, None, :]
    rhs = np.einsum("eij,ej->ei", Qf, z_f) + (w * (np.einsum("en,en->e", g, z_bar) - np.nan_to_num(h)))[:, None] * g
    return Qn, np.linalg.solve(Qn, rhs[..., None])[..., 0]


__all__ = ["add_scalar_terminal", "decoded_target", "factored_weights", "gauss_newton_factors", "riccati_terminal",
           "round_trip_target"]
