"""Planning a chunk of instances: sequential quadratic programming in the latent space, from
one or several starting plans, and the planned cost that picks among them.

One SQP (:meth:`SQPPlanner.sqp`) is ``iterations`` rounds of: roll the model out along the
current plan, linearise the task's residual through the decoder there (Gauss–Newton,
:func:`vcnode.mpc.cost.gauss_newton_factors`) with the Riccati terminal (plus a task's scalar
terminal term, :func:`vcnode.mpc.cost.add_scalar_terminal`), condense
(:func:`vcnode.mpc.qp.condense_factored`) and solve the QP with OSQP; each round after the first
re-linearises along the previous round's plan.

**Multi-start** (:meth:`SQPPlanner.plan`): the latent dynamics are linear and each QP convex,
but the decoded cost is not, so the answer depends on the plan the SQP starts from. The first
start is always the previous plan shifted by one step; ``"high"``, ``"low"`` and ``"zero"`` are
the constant plans at the upper bound, lower bound and zero. For the instances that explore,
every start runs all iterations and the plan of least planned cost
(:meth:`SQPPlanner.plan_cost`: what the QP minimises, at the plan's own linearisation) wins;
ties keep the earlier start.

Shapes: a chunk of ``e`` instances, horizon ``H``, latent size ``nz``, ``nu`` controls;
``A (e,nz,nz)``, ``B (e,nz,nu)``, ``o (e,nz)``, ``z0 (e,nz)``, plans ``(e,H,nu)`` in raw
control units, the residual's zero ``zero (e,p)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vcnode.mpc.cost import add_scalar_terminal, factored_weights, gauss_newton_factors, riccati_terminal
from vcnode.mpc.qp import LatentQP, condense_factored
from vcnode.mpc.task import Task, TerminalTerm

#: names of the plans an SQP can start from
SQP_STARTS = ("shifted", "high", "low", "zero")


def check_starts(starts: str) -> tuple[str, ...]:
    """``"shifted,high,low"`` -> its names; ``ValueError`` unless ``shifted`` comes first and
    the rest are distinct names of :data:`SQP_STARTS`."""
    names = tuple(starts.split(","))
    if names[0] != "shifted" or len(set(names)) != len(names) or not set(names) <= set(SQP_STARTS):
        raise ValueError(f"sqp_starts must be 'shifted' followed by distinct names from {', '.join(SQP_STARTS[1:])}, "
                         f"comma-separated; got {starts!r}")
    return names


@dataclass
class ChunkPlan:
    """The planning result for a chunk: plans ``u (e,H,nu)``, ``solved (e,)``, solver
    ``status``, planning seconds ``qp_s (e,)`` (each instance's share of the batched work
    plus its own solves), summed OSQP seconds ``osqp_s (e,)`` and solve counts ``n_solves (e,)``."""

    u: np.ndarray
    solved: np.ndarray
    status: list[str]
    qp_s: np.ndarray
    osqp_s: np.ndarray
    n_solves: np.ndarray


def rollout(A: np.ndarray, B: np.ndarray, o: np.ndarray, z0: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Latents z_1..z_H ``(e,H,nz)`` of ``z' = A z + B u + o`` from ``z0`` under ``U (e,H,nu)``."""
    E, H, _ = U.shape
    out = np.empty((E, H, z0.shape[1]))
    z = z0
    for k in range(H):
        z = (A @ z[:, :, None])[:, :, 0] + (B @ U[:, k, :, None])[:, :, 0] + o
        out[:, k] = z
    return out


def no_plan(prev: np.ndarray | None, H: int, nu: int) -> np.ndarray:
    """The instance's own previous plan, or zeros (so the shared QP workspace's ``last_plan``
    is never used)."""
    return np.zeros((H, nu)) if prev is None else prev


class SQPPlanner:
    """Plans chunks of instances of one model and task on one QP workspace."""

    def __init__(self, model, task: Task, qp: LatentQP, iterations: int = 3, starts: str = "shifted",
                 ridge: float = 1e-3, terminal_doublings: int = 4) -> None:
        if iterations < 1:
            raise ValueError(f"sqp_iterations must be at least 1, got {iterations}")
        self.model, self.task, self.qp = model, task, qp
        self.iterations, self.starts = int(iterations), check_starts(starts)
        self.ridge, self.terminal_doublings = float(ridge), int(terminal_doublings)
        self.R = np.asarray(task.control_weight, dtype=np.float64)

    def plan(self, A, B, o, z0, zero, shifted, prev, finite, explore=None,
             terminal: TerminalTerm | None = None) -> ChunkPlan:
        """The SQP from ``shifted`` (the previous plans shifted by one step) and, for the
        instances ``explore (e,)`` (default all), from each further start; per instance the
        cheapest solved plan. ``prev``: each instance's previous plan or None; ``finite (e,)``:
        instances whose model and state are finite (the others get the safe plan). Times and
        solve counts are summed over all starts."""
        best = self.sqp(A, B, o, z0, zero, shifted, prev, finite, terminal)
        idx = np.arange(len(A)) if explore is None else np.flatnonzero(explore)
        if len(self.starts) == 1 or idx.size == 0:
            return best
        constant = {"high": self.qp.u_high, "low": self.qp.u_low, "zero": np.zeros(self.qp.nu)}
        sub = (A[idx], B[idx], o[idx], z0[idx], zero[idx])
        sub_term = None if terminal is None else terminal.take(idx)
        tc = time.perf_counter()
        best_cost = np.where(best.solved[idx], self.plan_cost(*sub[:4], best.u[idx], sub[4], sub_term), np.inf)
        best.qp_s[idx] += (time.perf_counter() - tc) / idx.size
        for name in self.starts[1:]:
            start = np.broadcast_to(constant[name], shifted[idx].shape).copy()
            cand = self.sqp(*sub, start, [prev[i] for i in idx], finite[idx], sub_term)
            tc = time.perf_counter()
            cost = np.where(cand.solved, self.plan_cost(*sub[:4], cand.u, sub[4], sub_term), np.inf)
            better = cost < best_cost  # NaN and ties keep the earlier start
            rows = idx[better]
            best.u[rows], best.solved[rows] = cand.u[better], cand.solved[better]
            for j, i in zip(np.flatnonzero(better), rows):
                best.status[i] = cand.status[j]
            best_cost = np.where(better, cost, best_cost)
            best.qp_s[idx] += cand.qp_s + (time.perf_counter() - tc) / idx.size
            best.osqp_s[idx] += cand.osqp_s
            best.n_solves[idx] += cand.n_solves
        return best

    def sqp(self, A, B, o, z0, zero, warm, prev, finite, terminal: TerminalTerm | None = None) -> ChunkPlan:
        """``iterations`` rounds of lift, condense and solve from the plans ``warm``."""
        H = self.qp.horizon
        e, nu = len(A), warm.shape[-1]
        out = ChunkPlan(u=np.empty((e, H, nu)), solved=np.zeros(e, dtype=bool), status=["not_run"] * e,
                        qp_s=np.zeros(e), osqp_s=np.zeros(e), n_solves=np.zeros(e))
        for _ in range(self.iterations):
            tc = time.perf_counter()
            Z = rollout(A, B, o, z0, warm)
            J, rho, z_t = gauss_newton_factors(self.model, self.task, Z, self.ridge, zero)
            Qf = riccati_terminal(A, B, factored_weights(J[:, -1], rho[:, -1]), self.R, self.terminal_doublings)
            if terminal is not None and np.any(terminal.weight > 0):
                h, dh = terminal.fn(Z[:, -1], terminal.arg)
                Qf, z_t[:, -1] = add_scalar_terminal(Qf, z_t[:, -1], Z[:, -1], h, dh, terminal.weight)
            cq = condense_factored(A, B, o, z0, z_t, J, rho, self.R, Qf, H, with_gamma=False)
            out.qp_s += (time.perf_counter() - tc) / e
            for j in range(e):
                if not finite[j]:
                    out.u[j] = self.qp.safe_plan(no_plan(prev[j], H, nu))
                    out.status[j] = "invalid_input: non-finite identified model or latent state"
                    continue
                sol = self.qp.solve_condensed(cq.P[j], cq.q[j], None, cq.free[j], warm_plan=warm[j],
                                              previous_plan=no_plan(prev[j], H, nu))
                out.u[j], out.solved[j], out.status[j] = sol.u, sol.solved, sol.status
                out.qp_s[j] += sol.solve_time_s
                out.osqp_s[j] += sol.solve_time_s
                out.n_solves[j] += 1
            warm = out.u.copy()
        return out

    def plan_cost(self, A, B, o, z0, U, zero, terminal: TerminalTerm | None = None) -> np.ndarray:
        """The planned objective ``(e,)`` of plans ``U`` linearised along their own rollout
        (what the QP minimises, at its solution): the stage residuals of z_1..z_{H-1} plus the
        ridge, the Riccati cost-to-go at z_H, ``Σ uᵀRu`` and the terminal term."""
        Z = rollout(A, B, o, z0, U)
        control = np.einsum("ekn,nm,ekm->e", U, self.R, U)
        J, rho, z_t = gauss_newton_factors(self.model, self.task, Z, self.ridge, zero)
        d = Z - z_t
        r = np.einsum("ekpn,ekn->ekp", J, d)  # the linearised residual at its own point: r̄
        stage = (r[:, :-1] ** 2).sum(axis=(1, 2)) + (rho[:, :-1] * (d[:, :-1] ** 2).sum(axis=-1)).sum(axis=1)
        Qf = riccati_terminal(A, B, factored_weights(J[:, -1], rho[:, -1]), self.R, self.terminal_doublings)
        total = stage + np.einsum("ei,eij,ej->e", d[:, -1], Qf, d[:, -1]) + control
        if terminal is not None and np.any(terminal.weight > 0):
            h, _ = terminal.fn(Z[:, -1], terminal.arg)
            total = total + np.where(terminal.weight > 0, terminal.weight * np.nan_to_num(h) ** 2, 0.0)
        return total


__all__ = ["SQP_STARTS", "ChunkPlan", "SQPPlanner", "check_starts", "no_plan", "rollout"]
