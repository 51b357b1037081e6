"""Condensing the latent MPC problem: the states eliminated, a QP in the controls alone.

With the latent dynamics ``z_{k+1} = A z_k + B u_k + o`` the predicted latents are affine in
the plan, ``Z = [z_1 … z_H] = free + Γ U`` (:class:`LiftedDynamics`: ``free`` the trajectory
under zero control, ``Γ`` block lower triangular with ``Γ[k, j] = A^{k-j} B`` for ``j ≤ k``).
The stage costs ``(z_k - z_ref,k)ᵀ Q_k (z_k - z_ref,k)`` and ``Σ uᵀRu`` then become the QP
``½ Uᵀ P U + qᵀ U`` that :class:`vcnode.mpc.qp.LatentQP` solves, with
``P = 2 (Γᵀ Q̄ Γ + R̄)`` and ``q = 2 Γᵀ Q̄ (free - Z_ref)``, ``Q̄ = blkdiag(Q_1 … Q_H)``.

- :func:`condense`: dense weights, by a backward recursion (no ``Γ`` formed);
- :func:`condense_lifted`: weights given by factors ``Q_k = J_kᵀJ_k + ρ_k I`` (the
  Gauss–Newton lifting's), on dynamics lifted once per control step by :func:`lift`: the SQP
  re-condenses several times per step on the same ``A, B, o, z_0``, so ``Γ`` is built once
  and every condensing is a few batched products (``P/2 = R̄ + MᵀM + Γ_Hᵀ Qf Γ_H`` with ``M``
  the rows ``J_k Γ_k`` and ``√ρ_k Γ_k`` of all non-terminal stages stacked).

Float64 throughout; ``E`` instances, horizon ``H``, latent size ``nz``, ``nu`` controls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class CondensedQP:
    """Condensed matrices for a batch of ``E`` instances (see module docstring).

    ``P`` (E, H·nu, H·nu), ``q`` (E, H·nu), ``gamma`` (E, H·nz, H·nu) or None,
    ``free`` (E, H·nz): latent trajectory z_1..z_H under zero control."""

    P: np.ndarray
    q: np.ndarray
    gamma: np.ndarray | None
    free: np.ndarray


def condense(
    A_d: np.ndarray,
    B_d: np.ndarray,
    o_d: np.ndarray,
    z0: np.ndarray,
    z_ref: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    Qf: np.ndarray,
    horizon: int,
    with_gamma: bool = True,
) -> CondensedQP:
    """Condense the latent MPC problem for a batch of instances.

    Shapes: ``A_d (E,nz,nz)``, ``B_d (E,nz,nu)``, ``o_d (E,nz)``, ``z0 (E,nz)``,
    ``z_ref`` ``(nz,)``, ``(E,nz)`` or per step ``(E,H,nz)`` (targets of z_1..z_H),
    ``Q`` ``(nz,nz)``, ``(E,nz,nz)`` or per step ``(E,H,nz,nz)`` (weights of z_1..z_H; the
    last step always uses ``Qf``), ``Qf`` ``(E,nz,nz)`` or ``(nz,nz)``, ``R`` ``(E,nu,nu)`` or
    ``(nu,nu)``. Float64 throughout.

    ``P`` and ``q`` come from a backward recursion instead of forming ``Γᵀ Q̄ Γ``: with
    ``L_{H-1} = Qf``, ``L_j = Q + Aᵀ L_{j+1} A`` and ``m_{H-1} = Qf e_{H-1}``,
    ``m_j = Q e_j + Aᵀ m_{j+1}`` (``e_k = free_k - z_ref``), block ``(i, j ≤ …)`` is
    ``P_ij = 2 (A^{j-i} B)ᵀ L_j B`` for ``i ≤ j`` and ``q_j = 2 Bᵀ m_j``. ``gamma`` (needed
    only for state bounds) is built when ``with_gamma``, else it is ``None``."""
    A = np.asarray(A_d, dtype=np.float64)
    B = np.asarray(B_d, dtype=np.float64)
    E, nz, nu = B.shape
    H = horizon
    o = np.asarray(o_d, dtype=np.float64).reshape(E, nz)
    z0 = np.asarray(z0, dtype=np.float64).reshape(E, nz)
    zr = np.asarray(z_ref, dtype=np.float64)
    zr = zr if zr.ndim == 3 else np.broadcast_to(zr.reshape(-1, nz)[:, None, :], (E, H, nz))
    Q = np.asarray(Q, dtype=np.float64)
    Qk = Q if Q.ndim == 4 else np.broadcast_to(Q.reshape(-1, nz, nz)[:, None], (E, H, nz, nz))
    Qf = np.broadcast_to(np.asarray(Qf, dtype=np.float64), (E, nz, nz))
    R = np.broadcast_to(np.asarray(R, dtype=np.float64), (E, nu, nu))

    AkB, free = _powers_and_free(A, B, o, z0, H)
    err = free - zr

    # backward recursion: LB[j] = L_j B, m[j]
    At = A.transpose(0, 2, 1)
    LB = np.empty((E, H, nz, nu))
    m = np.empty((E, H, nz))
    L = np.array(Qf)
    mj = (Qf @ err[:, H - 1, :, None])[:, :, 0]
    for j in range(H - 1, -1, -1):
        if j < H - 1:
            L = Qk[:, j] + At @ L @ A
            mj = (Qk[:, j] @ err[:, j, :, None])[:, :, 0] + (At @ mj[:, :, None])[:, :, 0]
        LB[:, j] = L @ B
        m[:, j] = mj
    # C[d, j] = (A^d B)ᵀ L_j B for all d, j;  P_ij = C[j - i, j] for i ≤ j
    C = np.einsum("edna,ejnb->edjab", AkB, LB)
    ii, jj = np.triu_indices(H)
    blocks = C[:, jj - ii, jj]  # (E, n_pairs, nu, nu)
    P4 = np.zeros((E, H, H, nu, nu))
    P4[:, ii, jj] = blocks
    P4[:, jj, ii] = blocks.transpose(0, 1, 3, 2)
    P4[:, np.arange(H), np.arange(H)] += R[:, None]
    P = 2.0 * P4.transpose(0, 1, 3, 2, 4).reshape(E, H * nu, H * nu)
    P = 0.5 * (P + P.transpose(0, 2, 1))
    q = 2.0 * np.einsum("ena,ejn->eja", B, m).reshape(E, H * nu)

    gamma = _gamma(AkB) if with_gamma else None
    return CondensedQP(P=P, q=q, gamma=gamma, free=free.reshape(E, H * nz))


@dataclass
class LiftedDynamics:
    """``Z = free + Γ U`` for a chunk: ``gamma (E, H, nz, H·nu)`` (row block k is z_{k+1}),
    ``free (E, H, nz)``."""

    gamma: np.ndarray
    free: np.ndarray

    def rollout(self, U: np.ndarray) -> np.ndarray:
        """Latents z_1..z_H ``(E, H, nz)`` under plans ``U (E, H, nu)``."""
        E, H, nz, n = self.gamma.shape
        return self.free + (self.gamma.reshape(E, H * nz, n) @ U.reshape(E, n, 1)).reshape(E, H, nz)

    def take(self, rows: np.ndarray) -> "LiftedDynamics":
        """The instances ``rows`` (an index array, repeats allowed)."""
        return LiftedDynamics(self.gamma[rows], self.free[rows])


def lift(A_d: np.ndarray, B_d: np.ndarray, o_d: np.ndarray, z0: np.ndarray, horizon: int) -> LiftedDynamics:
    """:class:`LiftedDynamics` of ``A_d (E,nz,nz)``, ``B_d (E,nz,nu)``, ``o_d (E,nz)`` from ``z0 (E,nz)``."""
    A = np.asarray(A_d, dtype=np.float64)
    B = np.asarray(B_d, dtype=np.float64)
    E, nz, nu = B.shape
    AkB, free = _powers_and_free(A, B, np.asarray(o_d, dtype=np.float64).reshape(E, nz),
                                 np.asarray(z0, dtype=np.float64).reshape(E, nz), horizon)
    return LiftedDynamics(_gamma(AkB).reshape(E, horizon, nz, horizon * nu), free)


def condense_lifted(lifted: LiftedDynamics, z_ref: np.ndarray, J: np.ndarray, rho: np.ndarray, R: np.ndarray,
                    Qf: np.ndarray, with_gamma: bool = False) -> CondensedQP:
    """The QP of stage weights ``Q_k = J_kᵀ J_k + ρ_k I`` (``J (E,H,p,nz)``, ``ρ (E,H)`` for
    z_1..z_H, the last step using ``Qf (E,nz,nz)`` instead) and targets ``z_ref (E,H,nz)`` on
    ``lifted`` dynamics; ``R (nu,nu)`` or ``(E,nu,nu)``. With ``e_k = free_k - z_ref,k``::

        P / 2 = R̄ + Σ_{k<H} [(J_k Γ_k)ᵀ (J_k Γ_k) + ρ_k Γ_kᵀ Γ_k] + Γ_Hᵀ Qf Γ_H
        q / 2 = Σ_{k<H} [(J_k Γ_k)ᵀ J_k e_k + ρ_k Γ_kᵀ e_k] + Γ_Hᵀ Qf e_H
    """
    G, free = lifted.gamma, lifted.free
    E, H, nz, n = G.shape
    nu = n // H
    J = np.asarray(J, dtype=np.float64)
    err = free - np.asarray(z_ref, dtype=np.float64)  # z_ref (E, H, nz) or broadcastable to it
    root = np.sqrt(np.asarray(rho, dtype=np.float64)[:, : H - 1, None, None])
    rows = np.concatenate([J[:, : H - 1] @ G[:, : H - 1], root * G[:, : H - 1]], axis=2)  # (E, H-1, p+nz, n)
    res = np.concatenate([J[:, : H - 1] @ err[:, : H - 1, :, None], root * err[:, : H - 1, :, None]], axis=2)
    rows, res = rows.reshape(E, -1, n), res.reshape(E, -1, 1)
    Mt = rows.transpose(0, 2, 1)
    QG = np.asarray(Qf, dtype=np.float64) @ G[:, H - 1]  # (E, nz, n)
    P = Mt @ rows + G[:, H - 1].transpose(0, 2, 1) @ QG
    blocks = P.reshape(E, H, nu, H, nu)
    idx = np.arange(H)
    blocks[:, idx, :, idx, :] += np.asarray(R, dtype=np.float64)  # R̄ on the diagonal blocks: the view is (H, E, nu, nu)
    q = Mt @ res + QG.transpose(0, 2, 1) @ err[:, H - 1, :, None]
    P = P + P.transpose(0, 2, 1)  # = 2 · its symmetric part
    gamma = G.reshape(E, H * nz, n) if with_gamma else None
    return CondensedQP(P=P, q=2.0 * q[:, :, 0], gamma=gamma, free=free.reshape(E, H * nz))


def condense_factored(A_d: np.ndarray, B_d: np.ndarray, o_d: np.ndarray, z0: np.ndarray, z_ref: np.ndarray,
                      J: np.ndarray, rho: np.ndarray, R: np.ndarray, Qf: np.ndarray, horizon: int,
                      with_gamma: bool = True) -> CondensedQP:
    """:func:`condense_lifted` on ``lift(A_d, B_d, o_d, z0, horizon)`` (shapes as :func:`condense`;
    ``J (E,H,p,nz)``, ``ρ (E,H)``): the same problem as :func:`condense` with
    ``Q_k = J_kᵀ J_k + ρ_k I``, to rounding."""
    zr = np.broadcast_to(np.asarray(z_ref, dtype=np.float64), (len(J), horizon, np.shape(A_d)[-1]))
    return condense_lifted(lift(A_d, B_d, o_d, z0, horizon), zr, J, rho, R, Qf, with_gamma)


def _powers_and_free(A: np.ndarray, B: np.ndarray, o: np.ndarray, z0: np.ndarray, H: int):
    """``AkB (E,H,nz,nu)`` with ``AkB[:, k] = A^k B`` and ``free (E,H,nz)``, the latents
    z_1..z_H under zero control, k = 0 … H-1."""
    E, nz, nu = B.shape
    AkB = np.empty((E, H, nz, nu))
    free = np.empty((E, H, nz))
    AkB[:, 0] = B
    z = z0[:, :, None]
    for k in range(H):
        z = A @ z + o[:, :, None]
        free[:, k] = z[:, :, 0]
        if k > 0:
            AkB[:, k] = A @ AkB[:, k - 1]
    return AkB, free


def _gamma(AkB: np.ndarray) -> np.ndarray:
    """The condensed input matrix ``Γ (E, H·nz, H·nu)``: row block i is z_{i+1},
    ``Γ[i, j] = A^{i-j} B`` for ``j ≤ i``, from ``AkB (E,H,nz,nu)``."""
    E, H, nz, nu = AkB.shape
    lag = np.arange(H)[:, None] - np.arange(H)[None, :]  # i - j
    g = AkB[:, np.clip(lag, 0, None)] * (lag >= 0)[None, :, :, None, None]  # (E, i, j, nz, nu)
    return g.transpose(0, 1, 3, 2, 4).reshape(E, H * nz, H * nu)


__all__ = ["CondensedQP", "LiftedDynamics", "condense", "condense_factored", "condense_lifted", "lift"]
