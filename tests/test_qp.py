"""The latent QP (real OSQP): equals finite-horizon LQR when no bound is active, respects
active bounds (checked against an independent bounded solver), and turns every failure
into the documented safe action."""

import numpy as np
import pytest
from scipy.optimize import minimize

from vcnode.mpc.condense import condense
from vcnode.mpc.qp import LatentQP

H = 24


def _system(nz: int, seed: int):
    rng = np.random.default_rng(seed)
    A = np.eye(nz) + 0.05 * rng.normal(size=(nz, nz))
    B = 0.1 * rng.normal(size=(nz, 1))
    M = rng.normal(size=(nz, nz))
    Q = M @ M.T / nz + 0.1 * np.eye(nz)
    R = np.array([[0.05]])
    Qf = 3.0 * np.eye(nz)
    return rng, A, B, Q, R, Qf


def _lqr_plan(A, B, Q, R, Qf, dz0):
    """Finite-horizon LQR by the backward Riccati recursion; returns the H controls."""
    P, gains = Qf, []
    for _ in range(H):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
        gains.append(K)
    gains.reverse()
    dz, us = dz0.copy(), []
    for K in gains:
        u = -K @ dz
        us.append(u)
        dz = A @ dz + B @ u
    return np.array(us)


def _cost(A, B, o, z0, zr, Q, R, Qf, U):
    z, c = z0, 0.0
    for k, u in enumerate(U):
        z = A @ z + B @ np.atleast_1d(u) + o
        W = Qf if k == H - 1 else Q
        u = np.atleast_1d(u)
        c += (z - zr) @ W @ (z - zr) + u @ R @ u
    return c


@pytest.mark.parametrize("nz,seed", [(4, 0), (16, 1)])
def test_qp_equals_finite_horizon_lqr_when_no_bound_is_active(nz, seed):
    rng, A, B, Q, R, Qf = _system(nz, seed)
    # a non-zero target that is an equilibrium under u = 0 through the offset o
    z_ref = rng.normal(size=nz)
    o = (np.eye(nz) - A) @ z_ref
    z0 = z_ref + 0.05 * rng.normal(size=nz)
    lqr = _lqr_plan(A, B, Q, R, Qf, z0 - z_ref)
    assert np.abs(lqr).max() < 2.0, "test setup: LQR must stay inside the ±2 bounds"
    sol = LatentQP(nz, 1, H).solve(A, B, o, z0, z_ref, Q, R, Qf)
    assert sol.solved and not sol.used_safe_action and sol.status == "solved"
    assert sol.u.shape == (H, 1) and sol.z.shape == (H + 1, nz)
    np.testing.assert_allclose(sol.u[0], lqr[0], atol=1e-4)
    np.testing.assert_allclose(sol.u, lqr, atol=1e-4)
    # predicted latents are the model's rollout of the plan
    z = z0
    for k in range(H):
        z = A @ z + B @ sol.u[k] + o
        np.testing.assert_allclose(sol.z[k + 1], z, atol=1e-9)


def test_active_bounds_are_respected_and_optimal():
    rng, A, B, Q, R, Qf = _system(6, 2)
    o = np.zeros(6)
    z0 = 8.0 * rng.normal(size=6)
    qp = LatentQP(6, 1, H, u_low=-0.5, u_high=0.5)
    sol = qp.solve(A, B, o, z0, np.zeros(6), Q, R, Qf)
    assert sol.solved
    assert np.all(sol.u >= -0.5 - 1e-9) and np.all(sol.u <= 0.5 + 1e-9)
    assert np.any(np.isclose(np.abs(sol.u), 0.5, atol=1e-6)), "the bound should be active here"
    # an independent bounded solver on the same objective agrees
    ref = minimize(lambda U: _cost(A, B, o, z0, np.zeros(6), Q, R, Qf, U), np.zeros(H),
                   method="L-BFGS-B", bounds=[(-0.5, 0.5)] * H, options=dict(maxiter=5000, ftol=1e-15, gtol=1e-12))
    assert _cost(A, B, o, z0, np.zeros(6), Q, R, Qf, sol.u[:, 0]) <= ref.fun * (1 + 1e-5)
    np.testing.assert_allclose(sol.u[:, 0], ref.x, atol=2e-3)


def test_state_bounds_hold_and_loose_ones_change_nothing():
    rng, A, B, Q, R, Qf = _system(4, 3)
    o, zr = np.zeros(4), np.zeros(4)
    z0 = 0.05 * rng.normal(size=4)
    free = LatentQP(4, 1, H).solve(A, B, o, z0, zr, Q, R, Qf)
    loose = LatentQP(4, 1, H).solve(A, B, o, z0, zr, Q, R, Qf, z_low=np.full(4, -1e3), z_high=np.full(4, 1e3))
    np.testing.assert_allclose(loose.u, free.u, atol=1e-4)
    # bound the first latent coordinate tighter than the unconstrained plan goes
    hi = np.full(4, np.inf)
    hi[0] = 0.9 * free.z[1:, 0].max() if free.z[1:, 0].max() > 0 else 0.0
    tight = LatentQP(4, 1, H, -5, 5).solve(A, B, o, z0, zr, Q, R, Qf, z_high=hi)
    if tight.solved:
        assert np.all(tight.z[1:, 0] <= hi[0] + 1e-3)
    else:  # the bound may be unreachable from z0: then the safe action is reported
        assert tight.used_safe_action


def test_warm_started_resolves_match_a_fresh_solver():
    rng, A, B, Q, R, Qf = _system(16, 4)
    qp = LatentQP(16, 1, H)
    o = np.zeros(16)
    for step in range(5):
        A_s = A + 0.01 * rng.normal(size=A.shape)  # re-identified model changes every step
        z0 = 0.3 * rng.normal(size=16)
        warm = qp.solve(A_s, B, o, z0, np.zeros(16), Q, R, Qf)
        cold = LatentQP(16, 1, H).solve(A_s, B, o, z0, np.zeros(16), Q, R, Qf)
        assert warm.solved and cold.solved
        # bounds are active and the objective is flat in some directions here: both are OSQP
        # solutions within its tolerance, equal in objective, close in the controls
        np.testing.assert_allclose(warm.objective, cold.objective, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(warm.u, cold.u, atol=5e-3)


def test_failures_take_the_safe_action_and_report_it():
    _, A, B, Q, R, Qf = _system(4, 5)
    o, zr = np.zeros(4), np.zeros(4)
    z0 = np.array([0.3, -0.2, 0.1, 0.0])
    qp = LatentQP(4, 1, H)
    # first call fails (NaN model): no previous plan, so zero torque
    bad = A.copy()
    bad[0, 0] = np.nan
    s = qp.solve(bad, B, o, z0, zr, Q, R, Qf)
    assert not s.solved and s.used_safe_action and s.status.startswith("invalid_input")
    np.testing.assert_array_equal(s.u, np.zeros((H, 1)))
    good = qp.solve(A, B, o, z0, zr, Q, R, Qf)
    assert good.solved
    shifted = np.concatenate([good.u[1:], good.u[-1:]])
    # l > u in the state bounds: not passed to OSQP, previous plan shifted
    s = qp.solve(A, B, o, z0, zr, Q, R, Qf, z_low=np.full(4, 1.0), z_high=np.full(4, -1.0))
    assert s.used_safe_action and s.status.startswith("invalid_bounds")
    np.testing.assert_allclose(s.u, shifted)
    # primal infeasible: every latent pinned far away from where ±2 can take it
    s = qp.solve(A, B, o, z0, zr, Q, R, Qf, z_low=np.full(4, 50.0), z_high=np.full(4, 51.0))
    assert not s.solved and s.used_safe_action and "infeasible" in s.status
    np.testing.assert_allclose(s.u, shifted)
    # wrong shapes are reported too, not raised
    s = qp.solve(A[:3], B, o, z0, zr, Q, R, Qf)
    assert s.used_safe_action and "shape" in s.status
    # the workspace still solves afterwards
    assert qp.solve(A, B, o, z0, zr, Q, R, Qf).solved


@pytest.mark.parametrize("nu", [1, 2])
def test_condense_matches_rollout(nu):
    rng, A, _, Q, _, Qf = _system(5, 6)
    B = 0.1 * rng.normal(size=(5, nu))
    R = np.diag(rng.uniform(0.01, 0.1, nu))
    o = rng.normal(size=5) * 0.1
    z0 = rng.normal(size=5)
    zr = rng.normal(size=5)
    cq = condense(A[None], B[None], o[None], z0[None], zr, Q, R, Qf, H)
    U = rng.uniform(-2, 2, size=(H, nu))
    z, traj = z0, []
    for u in U:
        z = A @ z + B @ u + o
        traj.append(z)
    np.testing.assert_allclose(cq.free[0] + cq.gamma[0] @ U.reshape(-1), np.concatenate(traj), atol=1e-10)
    # ½UᵀPU + qᵀU equals the cost up to a constant
    c0 = _cost(A, B, o, z0, zr, Q, R, Qf, np.zeros((H, nu)))
    c1 = _cost(A, B, o, z0, zr, Q, R, Qf, U)
    Uf = U.reshape(-1)
    np.testing.assert_allclose(0.5 * Uf @ cq.P[0] @ Uf + cq.q[0] @ Uf, c1 - c0, rtol=1e-9)
    # and the Hessian is the explicit 2 (Γᵀ Q̄ Γ + R̄)
    Qbar = np.kron(np.eye(H), Q)
    Qbar[-5:, -5:] = Qf
    g = cq.gamma[0]
    np.testing.assert_allclose(cq.P[0], 2 * (g.T @ Qbar @ g + np.kron(np.eye(H), R)), rtol=1e-9, atol=1e-12)


def test_condense_with_per_step_weights_and_targets():
    rng, A, B, _, R, Qf = _system(4, 7)
    o = 0.05 * rng.normal(size=4)
    z0 = rng.normal(size=4)
    Ms = rng.normal(size=(H, 4, 4))
    Qk = Ms @ Ms.transpose(0, 2, 1) / 4
    zt = rng.normal(size=(H, 4))
    cq = condense(A[None], B[None], o[None], z0[None], zt[None], Qk[None], R, Qf, H)

    def cost(U):
        z, c = z0, 0.0
        for k in range(H):
            z = A @ z + B[:, 0] * U[k] + o
            W = Qf if k == H - 1 else Qk[k]
            c += (z - zt[k]) @ W @ (z - zt[k]) + R[0, 0] * U[k] ** 2
        return c

    U = rng.uniform(-2, 2, size=H)
    np.testing.assert_allclose(0.5 * U @ cq.P[0] @ U + cq.q[0] @ U, cost(U) - cost(np.zeros(H)), rtol=1e-9)


@pytest.mark.parametrize("nu,p", [(1, 2), (2, 3)])
def test_factored_condense_equals_the_dense_one(nu, p):
    """Stage weights J_kᵀJ_k + ρ_k I given as factors condense to the same P, q, Γ and free
    trajectory as the dense recursion, for a batch with per-instance systems."""
    from vcnode.mpc.cost import factored_weights
    from vcnode.mpc.condense import condense_factored

    rng = np.random.default_rng(11)
    E, nz = 3, 6
    A = np.eye(nz) + 0.1 * rng.normal(size=(E, nz, nz))
    B = rng.normal(size=(E, nz, nu))
    o, z0 = rng.normal(size=(E, nz)), rng.normal(size=(E, nz))
    J, rho, zt = rng.normal(size=(E, H, p, nz)), rng.uniform(1e-3, 1e-1, size=(E, H)), rng.normal(size=(E, H, nz))
    M = rng.normal(size=(E, nz, nz))
    Qf = M @ M.transpose(0, 2, 1)
    R = np.diag(rng.uniform(0.01, 0.1, nu))
    dense = condense(A, B, o, z0, zt, factored_weights(J, rho), R, Qf, H)
    fact = condense_factored(A, B, o, z0, zt, J, rho, R, Qf, H)
    for name in ("P", "q", "gamma", "free"):
        a, b = getattr(dense, name), getattr(fact, name)
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10 * np.abs(a).max(), err_msg=name)
    assert condense_factored(A, B, o, z0, zt, J, rho, R, Qf, H, with_gamma=False).gamma is None


@pytest.mark.parametrize("doublings", [0, 1, 4])
def test_riccati_terminal_is_the_lqr_cost_to_go(doublings):
    """Qf is the optimal cost of 2^doublings steps: z₀ᵀ Qf z₀ = min over u of
    Σ_{k<N} (z_kᵀ Q z_k + u_kᵀ R u_k) + z_Nᵀ Q z_N with N = 2^doublings - 1 controls, found here
    by least squares over the stacked controls (an independent route)."""
    from vcnode.mpc.cost import riccati_terminal

    rng, A, B, Q, R, _ = _system(5, 12)
    N = 2**doublings - 1
    Qf = riccati_terminal(A[None], B[None], Q, R, doublings)[0]
    np.testing.assert_allclose(Qf, Qf.T, atol=1e-12)
    for _ in range(3):
        z0 = rng.normal(size=5)
        if N == 0:
            np.testing.assert_allclose(z0 @ Qf @ z0, z0 @ Q @ z0, rtol=1e-12)
            continue
        # z_k = A^k z0 + Σ_{j<k} A^{k-1-j} B u_j, k = 0 … N: rows of (Φ z0 + G U)
        Phi = np.stack([np.linalg.matrix_power(A, k) @ z0 for k in range(N + 1)])
        G = np.zeros((N + 1, 5, N))
        for k in range(N + 1):
            for j in range(k):
                G[k, :, j] = (np.linalg.matrix_power(A, k - 1 - j) @ B)[:, 0]
        Lq = np.linalg.cholesky(Q).T  # ‖Lq z‖² = zᵀ Q z
        rows = np.concatenate([np.einsum("ij,kjn->kin", Lq, G).reshape(-1, N), np.sqrt(R[0, 0]) * np.eye(N)])
        rhs = np.concatenate([-(Phi @ Lq.T).reshape(-1), np.zeros(N)])
        U, *_ = np.linalg.lstsq(rows, rhs, rcond=None)
        best = np.sum((rows @ U - rhs) ** 2)
        np.testing.assert_allclose(z0 @ Qf @ z0, best, rtol=1e-8)
