"""Planning a chunk of instances: sequential quadratic programming in the latent space, from
one or several starting plans, and the planned cost that picks among them.

One SQP (:meth:`SQPPlanner.sqp`) is ``iterations`` rounds of: roll the model out along the
current plan, linearise the task's residual through the decoder there (Gauss–Newton,
:func:`vcnode.mpc.cost.gauss_newton_factors`) with the Riccati terminal (plus a task's scalar
terminal term, :func:`vcnode.mpc.cost.add_scalar_terminal`), condense
(:func:`vcnode.mpc.condense.condense_lifted`) and solve the QP with OSQP; each round after the
first re-linearises along the previous round's plan. The dynamics are lifted once per chunk
(:func:`vcnode.mpc.condense.lift`): every round and start shares ``A, B, o, z_0``.

**Multi-start** (:meth:`SQPPlanner.plan`): the latent dynamics are linear and each QP convex,
but the decoded cost is not, so the answer depends on the plan the SQP starts from. The first
start is always the previous plan shifted by one step; ``"high"``, ``"low"`` and ``"zero"`` are
the constant plans at the upper bound, lower bound and zero. For the instances that explore,
every start runs all iterations and the plan of least planned cost
(:meth:`SQPPlanner.plan_cost`: what the QP minimises, at the plan's own linearisation) wins;
ties keep the earlier start. All starts of a chunk run as one batch of rows (one decoder call
and one condensing per round), each row warm-started from its own OSQP duals.

**Deadline**: with ``deadline`` (a ``time.perf_counter()`` value) a round starts only if the
last round's duration still fits before it; the rows then keep their latest plans (after no
round: the safe plan), and the multi-start comparison is skipped when it would not fit.

Shapes: a chunk of ``e`` instances, horizon ``H``, latent size ``nz``, ``nu`` controls;
``A (e,nz,nz)``, ``B (e,nz,nu)``, ``o (e,nz)``, ``z0 (e,nz)``, plans ``(e,H,nu)`` in raw
control units, the residual's zero ``zero (e,p)``, OSQP duals ``(e,H·nu)`` (NaN: none).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from vcnode.mpc.condense import LiftedDynamics, condense_lifted, lift
from vcnode.mpc.cost import add_scalar_terminal, factored_weights, gauss_newton_factors, riccati_terminal
from vcnode.mpc.qp import LatentQP
from vcnode.mpc.task import Task, TerminalTerm

#: names of the plans an SQP can start from
SQP_STARTS = ("shifted", "high", "low", "zero")
#: status of a row that the deadline stopped before its first round
OUT_OF_TIME = "time_budget: no round fitted before the deadline"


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
    plus its own solves), summed OSQP seconds ``osqp_s (e,)``, solve counts ``n_solves (e,)``,
    the plans' OSQP duals ``dual (e,H·nu)`` (NaN where unsolved), ``cut``: whether the
    deadline left out a round or the multi-start comparison, and the chunk's ``lifted`` dynamics."""

    u: np.ndarray
    solved: np.ndarray
    status: list[str]
    qp_s: np.ndarray
    osqp_s: np.ndarray
    n_solves: np.ndarray
    dual: np.ndarray
    cut: bool = False
    lifted: LiftedDynamics | None = None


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
        #: seconds per row of the last first round (the deadline's estimate before a step's first round)
        self.round_s_per_row = 0.0
        #: the clock deadlines are read on (seconds)
        self.clock = time.perf_counter

    def plan(self, A, B, o, z0, zero, shifted, prev, finite, explore=None, terminal: TerminalTerm | None = None,
             duals: np.ndarray | None = None, deadline: float | None = None) -> ChunkPlan:
        """The SQP from ``shifted`` (the previous plans shifted by one step) and, for the
        instances ``explore (e,)`` (default all), from each further start; per instance the
        cheapest solved plan. ``prev``: each instance's previous plan or None; ``finite (e,)``:
        instances whose model and state are finite (the others get the safe plan); ``duals``:
        each instance's duals to warm-start its shifted plan from. Times and solve counts are
        summed over all starts."""
        e, (H, nu) = len(A), shifted.shape[1:]
        tc = time.perf_counter()
        idx = np.arange(e) if explore is None else np.flatnonzero(explore)
        extra = self.starts[1:] if idx.size else ()
        src = np.concatenate([np.arange(e)] + [idx] * len(extra))  # row -> instance
        constant = {"high": self.qp.u_high, "low": self.qp.u_low, "zero": np.zeros(nu)}
        warm = np.concatenate([shifted] + [np.broadcast_to(constant[n], (idx.size, H, nu)) for n in extra])
        row_duals = np.full((len(src), H * nu), np.nan)
        if duals is not None:
            row_duals[:e] = duals
        lifted = lift(A, B, o, z0, H)
        rows = lifted.take(src) if extra else lifted
        term = None if terminal is None else (terminal.take(src) if extra else terminal)
        setup_s = time.perf_counter() - tc
        out = self.sqp(rows, A[src], B[src], zero[src], warm, [prev[i] for i in src], finite[src], term, row_duals,
                       deadline)
        best = ChunkPlan(u=out.u[:e].copy(), solved=out.solved[:e].copy(), status=list(out.status[:e]),
                         qp_s=np.zeros(e), osqp_s=np.zeros(e), n_solves=np.zeros(e), dual=out.dual[:e].copy(),
                         cut=out.cut, lifted=lifted)
        np.add.at(best.osqp_s, src, out.osqp_s)
        np.add.at(best.n_solves, src, out.n_solves)
        tc = time.perf_counter()
        if extra and not self._out_of_time(deadline, self.round_s_per_row * len(src)):
            pick = np.concatenate([idx, np.arange(e, len(src))])  # rows of the exploring instances, start by start
            cost = np.where(out.solved[pick], self._plan_cost(rows.take(pick), A[src[pick]], B[src[pick]],
                                                              out.u[pick], zero[src[pick]],
                                                              None if term is None else term.take(pick)), np.inf)
            best_cost = cost[: idx.size]
            for s in range(1, len(extra) + 1):
                cand = cost[s * idx.size:(s + 1) * idx.size]
                better = cand < best_cost  # NaN and ties keep the earlier start
                for j in np.flatnonzero(better):
                    i, r = idx[j], pick[s * idx.size + j]
                    best.u[i], best.solved[i], best.status[i], best.dual[i] = out.u[r], out.solved[r], out.status[r], out.dual[r]
                best_cost = np.where(better, cand, best_cost)
        elif extra:
            best.cut = True
        np.add.at(best.qp_s, src, out.qp_s + (setup_s + time.perf_counter() - tc) / len(src))
        return best

    def sqp(self, lifted: LiftedDynamics, A, B, zero, warm, prev, finite, terminal: TerminalTerm | None = None,
            duals: np.ndarray | None = None, deadline: float | None = None) -> ChunkPlan:
        """``iterations`` rounds of lift, condense and solve from the plans ``warm``, on
        ``lifted`` dynamics of ``A, B`` (see the module docstring for ``deadline``)."""
        H = self.qp.horizon
        e, nu = len(A), warm.shape[-1]
        out = ChunkPlan(u=np.empty((e, H, nu)), solved=np.zeros(e, dtype=bool), status=[OUT_OF_TIME] * e,
                        qp_s=np.zeros(e), osqp_s=np.zeros(e), n_solves=np.zeros(e),
                        dual=np.full((e, H * nu), np.nan) if duals is None else np.array(duals, dtype=np.float64))
        if deadline is not None:  # no round may fit: start from the safe plans
            for j in range(e):
                out.u[j] = self.qp.safe_plan(no_plan(prev[j], H, nu))
        needed = self.round_s_per_row * e  # linear in the rows: an overestimate, the per-call overhead dominates
        for it in range(self.iterations):
            if self._out_of_time(deadline, needed):
                out.cut = True
                break
            tc, started = time.perf_counter(), self.clock()
            Z = lifted.rollout(warm)
            J, rho, z_t = gauss_newton_factors(self.model, self.task, Z, self.ridge, zero)
            Qf = riccati_terminal(A, B, factored_weights(J[:, -1], rho[:, -1]), self.R, self.terminal_doublings)
            if terminal is not None and np.any(terminal.weight > 0):
                h, dh = terminal.fn(Z[:, -1], terminal.arg)
                Qf, z_t[:, -1] = add_scalar_terminal(Qf, z_t[:, -1], Z[:, -1], h, dh, terminal.weight)
            cq = condense_lifted(lifted, z_t, J, rho, self.R, Qf)
            out.qp_s += (time.perf_counter() - tc) / e
            for j in range(e):
                if not finite[j]:
                    out.u[j] = self.qp.safe_plan(no_plan(prev[j], H, nu))
                    out.status[j] = "invalid_input: non-finite identified model or latent state"
                    continue
                sol = self.qp.solve_condensed(cq.P[j], cq.q[j], None, cq.free[j], warm_plan=warm[j],
                                              previous_plan=no_plan(prev[j], H, nu), warm_dual=out.dual[j])
                out.u[j], out.solved[j], out.status[j] = sol.u, sol.solved, sol.status
                out.dual[j] = np.nan if sol.dual is None else sol.dual
                out.qp_s[j] += sol.solve_time_s
                out.osqp_s[j] += sol.solve_time_s
                out.n_solves[j] += 1
            warm = out.u.copy()
            needed = self.clock() - started
            if it == 0:
                self.round_s_per_row = needed / e
        return out

    def _out_of_time(self, deadline: float | None, needed: float) -> bool:
        return deadline is not None and self.clock() + needed > deadline

    def plan_cost(self, A, B, o, z0, U, zero, terminal: TerminalTerm | None = None) -> np.ndarray:
        """The planned objective ``(e,)`` of plans ``U`` linearised along their own rollout
        (what the QP minimises, at its solution): the stage residuals of z_1..z_{H-1} plus the
        ridge, the Riccati cost-to-go at z_H, ``Σ uᵀRu`` and the terminal term."""
        return self._plan_cost(lift(A, B, o, z0, U.shape[1]), A, B, U, zero, terminal)

    def _plan_cost(self, lifted: LiftedDynamics, A, B, U, zero, terminal: TerminalTerm | None) -> np.ndarray:
        Z = lifted.rollout(U)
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


__all__ = ["OUT_OF_TIME", "SQP_STARTS", "ChunkPlan", "SQPPlanner", "check_starts", "no_plan", "rollout"]
