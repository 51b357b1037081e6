"""Latent solvers: exact ZOH, Euler, RK4 and Dopri5 agree on known linear systems and honour
piecewise-constant controls."""

import numpy as np
import pytest
import scipy.linalg
import torch

from vcnode.models.latent import LatentHeads, LatentSystem, eigenvalues, zoh_discretise
from vcnode.models.solvers import SOLVERS, rollout

DT = 0.05


def known_system(batch: int = 3, nz: int = 4, du: int = 2, seed: int = 0) -> LatentSystem:
    """Damped rotations plus a small random coupling: a stable, oscillating latent system."""
    g = torch.Generator().manual_seed(seed)
    F = torch.zeros(batch, nz, nz)
    for i in range(0, nz - 1, 2):
        w = 2.0 + i
        F[:, i, i + 1], F[:, i + 1, i] = w, -w
        F[:, i, i] = F[:, i + 1, i + 1] = -0.3
    F = F + 0.2 * torch.randn(batch, nz, nz, generator=g)
    G = torch.randn(batch, nz, du, generator=g)
    c = 0.5 * torch.randn(batch, nz, generator=g)
    return LatentSystem(F * DT, G * DT, c * DT, DT)


def bang_bang_controls(batch: int, horizon: int, du: int, seed: int = 1) -> torch.Tensor:
    """Controls that jump between ±1 at every step: any solver that reads u_{k+1} inside step k fails."""
    g = torch.Generator().manual_seed(seed)
    return torch.where(torch.rand(batch, horizon, du, generator=g) < 0.5, -1.0, 1.0)


def zoh_reference(system: LatentSystem, z0: torch.Tensor, u: torch.Tensor) -> np.ndarray:
    """Analytic ZOH solution in float64 with scipy's expm (van Loan block matrix)."""
    F, G, c = (t.double().numpy() for t in (system.F, system.G, system.c))
    out = np.zeros((u.shape[0], u.shape[1], z0.shape[1]))
    for b in range(u.shape[0]):
        nz, du = G[b].shape
        M = np.zeros((nz + du + 1, nz + du + 1))
        M[:nz, :nz], M[:nz, nz : nz + du], M[:nz, -1] = F[b], G[b], c[b]
        E = scipy.linalg.expm(M * DT)
        z = z0[b].double().numpy()
        for k in range(u.shape[1]):
            z = E[:nz, :nz] @ z + E[:nz, nz : nz + du] @ u[b, k].double().numpy() + E[:nz, -1]
            out[b, k] = z
    return out


def test_exact_matches_the_analytic_zero_order_hold_solution():
    sys = known_system()
    z0, u = torch.randn(3, 4, generator=torch.Generator().manual_seed(2)), bang_bang_controls(3, 30, 2)
    z = rollout(sys, z0, u, "exact")
    np.testing.assert_allclose(z.numpy(), zoh_reference(sys, z0, u), atol=2e-5)


@pytest.mark.parametrize("solver", ["rk4", "dopri5"])
def test_ode_solvers_agree_with_exact_under_jumping_controls(solver):
    sys = known_system()
    z0, u = torch.randn(3, 4, generator=torch.Generator().manual_seed(2)), bang_bang_controls(3, 30, 2)
    exact = rollout(sys, z0, u, "exact")
    other = rollout(sys, z0, u, solver)
    assert other.shape == exact.shape == (3, 30, 4)
    assert (other - exact).abs().max().item() < 1e-4


def test_euler_is_the_identity_plus_delta_recurrence():
    sys = known_system()
    z0, u = torch.randn(3, 4, generator=torch.Generator().manual_seed(2)), bang_bang_controls(3, 30, 2)
    A = torch.eye(4) + sys.delta
    assert torch.allclose(sys.A_euler, A)
    z, ref = z0, []
    for k in range(30):
        z = torch.einsum("bij,bj->bi", A, z) + torch.einsum("bij,bj->bi", sys.b, u[:, k]) + sys.o
        ref.append(z)
    assert torch.allclose(rollout(sys, z0, u, "euler"), torch.stack(ref, 1), atol=1e-6)


def test_rk4_equals_a_hand_written_rk4_holding_u_over_each_step():
    sys = known_system()
    z0, u = torch.randn(3, 4, generator=torch.Generator().manual_seed(2)), bang_bang_controls(3, 30, 2)

    def f(z, uk):
        return torch.einsum("bij,bj->bi", sys.F, z) + torch.einsum("bij,bj->bi", sys.G, uk) + sys.c

    z, ref = z0, []
    for k in range(30):
        k1 = f(z, u[:, k])
        k2 = f(z + DT / 3 * k1, u[:, k])
        k3 = f(z + DT * (k2 - k1 / 3), u[:, k])
        k4 = f(z + DT * (k1 - k2 + k3), u[:, k])
        z = z + DT * (k1 + 3 * (k2 + k3) + k4) / 8  # torchdiffeq's rk4 is the 3/8 rule
        ref.append(z)
    assert torch.allclose(rollout(sys, z0, u, "rk4"), torch.stack(ref, 1), atol=1e-6)


@pytest.mark.parametrize("solver", sorted(SOLVERS))
def test_rollout_is_causal_in_the_controls(solver):
    """Changing u[k+1:] leaves z after steps 0..k untouched: step k reads only u[k]."""
    sys = known_system()
    z0, u = torch.randn(3, 4, generator=torch.Generator().manual_seed(2)), bang_bang_controls(3, 12, 2)
    base = rollout(sys, z0, u, solver)
    for k in (0, 5, 10):
        changed = u.clone()
        changed[:, k + 1 :] *= -3.0
        z = rollout(sys, z0, changed, solver)
        tol = 1e-6 if solver == "dopri5" else 0.0
        assert (z[:, : k + 1] - base[:, : k + 1]).abs().max().item() <= tol
        assert (z[:, k + 1] - base[:, k + 1]).abs().max().item() > 1e-3


@pytest.mark.parametrize("solver", sorted(SOLVERS))
def test_gradients_reach_delta_b_and_o(solver):
    sys = known_system()
    params = [sys.delta.requires_grad_(), sys.b.requires_grad_(), sys.o.requires_grad_()]
    z0 = torch.randn(3, 4, generator=torch.Generator().manual_seed(2)).requires_grad_()
    rollout(sys, z0, bang_bang_controls(3, 10, 2), solver).square().sum().backward()
    for p in [*params, z0]:
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0


@pytest.mark.parametrize("solver", sorted(SOLVERS))
def test_uncontrolled_system_runs_with_zero_action_dim(solver):
    sys = known_system(du=0)
    z0 = torch.randn(3, 4, generator=torch.Generator().manual_seed(2))
    z = rollout(sys, z0, torch.zeros(3, 20, 0), solver)
    if solver == "euler":
        ref = [z0]
        for _ in range(20):
            ref.append(torch.einsum("bij,bj->bi", sys.A_euler, ref[-1]) + sys.o)
        expected = torch.stack(ref[1:], 1).numpy()
    else:
        expected = zoh_reference(sys, z0, torch.zeros(3, 20, 0))
    np.testing.assert_allclose(z.numpy(), expected, atol=1e-4)


def test_zoh_matrices_and_eigenvalues():
    sys = known_system()
    disc = zoh_discretise(sys)
    np.testing.assert_allclose(disc.A_d.numpy(), torch.linalg.matrix_exp(sys.delta).numpy(), atol=1e-6)
    lam = eigenvalues(disc.A_d)
    mu = torch.linalg.eigvals(sys.F)  # continuous eigenvalues: λ = exp(μ dt)
    expected = torch.exp(mu * DT)
    for b in range(3):
        got = np.sort_complex(lam[b].numpy())
        np.testing.assert_allclose(got, np.sort_complex(expected[b].numpy()), atol=1e-5)
        assert np.all(np.diff(np.abs(lam[b].numpy())) <= 1e-7)  # sorted by |λ| descending


def test_rank_one_heads_give_identity_plus_outer_product():
    heads = LatentHeads(embed_dim=5, latent_dim=4, action_dim=1, rank_one=True, delta_init_scale=0.5)
    d = torch.randn(2, 5, generator=torch.Generator().manual_seed(0))
    delta, b, o = heads(d)
    r, v = heads.delta(d).chunk(2, dim=-1)
    assert torch.allclose(delta, r[:, :, None] * v[:, None, :])
    assert torch.linalg.matrix_rank(delta).tolist() == [1, 1]
    sys = LatentSystem(delta, b, o, DT)
    z0, u = torch.randn(2, 4), torch.randn(2, 1, 1)
    step = rollout(sys, z0, u, "euler")[:, 0]
    A = torch.eye(4) + r[:, :, None] * v[:, None, :]
    assert torch.allclose(step, torch.einsum("bij,bj->bi", A, z0) + b[:, :, 0] * u[:, 0] + o, atol=1e-6)


def test_bad_solver_name_and_shapes_raise_clearly():
    sys = known_system()
    with pytest.raises(ValueError, match="unknown solver 'rk5'"):
        rollout(sys, torch.zeros(3, 4), torch.zeros(3, 5, 2), "rk5")
    with pytest.raises(ValueError, match="expected z0"):
        rollout(sys, torch.zeros(4), torch.zeros(3, 5, 2), "exact")
