"""The learned latent MPC's planning for a chunk of instances: sequential quadratic
programming from one or several starting plans, and the planned cost that picks among them.

One SQP (:meth:`SQPPlanner.sqp`): ``sqp_iterations`` rounds of lifting the task cost along
the model's rollout of the current plan (Gauss–Newton, :func:`vcnode.mpc.cost.gauss_newton_factors`,
with the Riccati terminal :func:`vcnode.mpc.cost.riccati_terminal`), condensing
(:func:`vcnode.mpc.qp.condense_factored`) and solving the QP with OSQP; each round after the
first re-linearises along the previous round's plan. With the terminal energy term
(``terminal_energy_weight``) the energy deficit of the rollout's last state is linearised there
too and merged into the terminal (:func:`vcnode.mpc.cost.add_energy_terminal`).

**Multi-start** (``sqp_starts``, ``sqp_starts_max_cos``, :meth:`SQPPlanner.plan`). The latent dynamics are linear and
each QP convex, but the decoded cost is not, so the SQP's answer depends on the plan it
starts from, the previous plan shifted by one step. With ``sqp_starts="shifted,high,low"``
the SQP also runs from the constant torques ``u_high`` and ``u_low`` (push either way
throughout), and the plan of least planned cost (:meth:`SQPPlanner.plan_cost`: what the QP
minimises, at the plan's own linearisation) is applied; ties keep the earlier start, so the
shifted plan wins unless another is strictly cheaper. Planning costs as many times as there
are starts for the instances that explore (the controller's default: those more than 0.2 rad
from upright, ``sqp_starts_max_cos=0.98``); one OSQP solve does not change.

Shapes: a chunk of ``e`` instances, horizon ``H``, latent size ``nz``, ``nu`` controls;
``A (e,nz,nz)``, ``B (e,nz,nu)``, ``o (e,nz)``, ``z0 (e,nz)``, plans ``(e,H,nu)`` in N·m, the
Gauss–Newton residual's zero ``target (e,2)`` as ``(θ*, θ̇*)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vcnode.mpc.cost import (LatentCost, add_energy_terminal, energy_deficit, factored_weights, gauss_newton_factors,
                              move_cost, move_terms, riccati_terminal)
from vcnode.mpc.qp import LatentQP, condense, condense_factored

if TYPE_CHECKING:
    from vcnode.mpc.controllers import LatentMPCConfig

#: names of the plans an SQP can start from (see ``LatentMPCConfig.sqp_starts``)
SQP_STARTS = ("shifted", "high", "low", "zero")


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
    """``previous_plan`` argument for :meth:`LatentQP.solve_condensed`: the instance's own
    previous plan, or zeros (so the shared workspace's ``last_plan`` is never used)."""
    return np.zeros((H, nu)) if prev is None else prev


class SQPPlanner:
    """Plans a chunk of instances for :class:`vcnode.mpc.controllers.LatentMPCController`
    (which owns the model, the lifted cost, the QP workspace and the settings it passes in)."""

    def __init__(self, model, cost: LatentCost, qp: LatentQP, config: LatentMPCConfig,
                 z_bounds: tuple[np.ndarray | None, np.ndarray | None] = (None, None)) -> None:
        self.model, self.cost, self.qp, self.config, self.z_bounds = model, cost, qp, config, z_bounds

    def plan(self, A, B, o, z0, target, shifted, prev, finite, explore=None, move=None, energy=None) -> ChunkPlan:
        """The SQP from ``shifted`` (the previous plans shifted by one step) and, for the
        instances ``explore (e,)`` (default all), one from each further start of
        ``sqp_starts``; per instance the cheapest solved plan (see the module docstring).
        ``prev``: each instance's previous plan or None; ``finite (e,)``: instances whose
        model and state are finite (the others, zeroed, get the safe plan). ``move``: None or
        ``(weight (e,), u_last (e,nu))``, the move suppression of :func:`vcnode.mpc.cost.move_terms`
        (part of the QP and of the planned cost). ``energy``: None or ``(weight (e,), accel (e,))``,
        the terminal energy term of :func:`vcnode.mpc.cost.add_energy_terminal` (weight 0: none).
        The times and solve counts are summed over all starts."""
        cfg = self.config
        names = cfg.sqp_starts.split(",")
        best = self.sqp(A, B, o, z0, target, shifted, prev, finite, move, energy)
        idx = np.arange(len(A)) if explore is None else np.flatnonzero(explore)
        if len(names) == 1 or idx.size == 0:
            return best
        constant = {"high": cfg.u_high, "low": cfg.u_low, "zero": 0.0}
        sub = (A[idx], B[idx], o[idx], z0[idx], target[idx])
        sub_move = None if move is None else (move[0][idx], move[1][idx])
        sub_energy = None if energy is None else (energy[0][idx], energy[1][idx])
        tc = time.perf_counter()
        best_cost = np.where(best.solved[idx], self.plan_cost(*sub[:4], best.u[idx], sub[4], sub_move, sub_energy), np.inf)
        best.qp_s[idx] += (time.perf_counter() - tc) / idx.size
        for name in names[1:]:
            cand = self.sqp(*sub, np.full_like(shifted[idx], constant[name]), [prev[i] for i in idx], finite[idx],
                            sub_move, sub_energy)
            tc = time.perf_counter()
            cost = np.where(cand.solved, self.plan_cost(*sub[:4], cand.u, sub[4], sub_move, sub_energy), np.inf)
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

    def sqp(self, A, B, o, z0, target, warm, prev, finite, move=None, energy=None) -> ChunkPlan:
        """``sqp_iterations`` rounds of lift, condense and solve from the plans ``warm``
        (``move``, ``energy``: see :meth:`plan`)."""
        cfg, H = self.config, self.config.horizon
        e, nu = len(A), warm.shape[-1]
        out = ChunkPlan(u=np.empty((e, H, nu)), solved=np.zeros(e, dtype=bool), status=["not_run"] * e,
                        qp_s=np.zeros(e), osqp_s=np.zeros(e), n_solves=np.zeros(e))
        zl, zh = self.z_bounds
        R = self.cost.R
        iterations = cfg.sqp_iterations if cfg.cost_mode == "gauss_newton" else 1
        dP, dq = move_terms(*move, H) if move is not None else (None, None)
        for _ in range(iterations):
            tc = time.perf_counter()
            if cfg.cost_mode == "gauss_newton":
                Z = rollout(A, B, o, z0, warm)
                J, rho, z_t = gauss_newton_factors(self.model, Z, cfg.ridge, speed_weight=cfg.speed_weight,
                                                   target=target)
                Qf = riccati_terminal(A, B, factored_weights(J[:, -1], rho[:, -1]), R, cfg.terminal_doublings)
                if energy is not None and np.any(energy[0] > 0):
                    h, dh = energy_deficit(self.model, Z[:, -1], energy[1])
                    Qf, z_t[:, -1] = add_energy_terminal(Qf, z_t[:, -1], Z[:, -1], h, dh, energy[0])
                cq = condense_factored(A, B, o, z0, z_t, J, rho, R, Qf, H, with_gamma=cfg.state_bounds)
            else:
                Qf = riccati_terminal(A, B, self.cost.Q, R, cfg.terminal_doublings)
                cq = condense(A, B, o, z0, self.cost.z_ref, self.cost.Q, R, Qf, H, with_gamma=cfg.state_bounds)
            P, q = cq.P, cq.q
            if dP is not None:
                P, q = P + dP, q + dq.reshape(q.shape)
            out.qp_s += (time.perf_counter() - tc) / e
            for j in range(e):
                if not finite[j]:
                    out.u[j] = self.qp.safe_plan(no_plan(prev[j], H, nu))
                    out.status[j] = "invalid_input: non-finite identified model or latent state"
                    continue
                sol = self.qp.solve_condensed(
                    P[j], q[j], None if cq.gamma is None else cq.gamma[j], cq.free[j], zl, zh,
                    warm_plan=warm[j], previous_plan=no_plan(prev[j], H, nu),
                )
                out.u[j], out.solved[j], out.status[j] = sol.u, sol.solved, sol.status
                out.qp_s[j] += sol.solve_time_s
                out.osqp_s[j] += sol.solve_time_s
                out.n_solves[j] += 1
            warm = out.u.copy()
        return out

    def plan_cost(self, A, B, o, z0, U, target, move=None, energy=None) -> np.ndarray:
        """The planned objective ``(e,)`` of plans ``U`` linearised along their own rollout —
        what the QP minimises, evaluated at its solution: the decoded stage residuals
        ``wrap(θ - θ*)² + w (θ̇ - θ̇*)²`` of z_1..z_{H-1} (plus the ridge), the Riccati
        cost-to-go at z_H and ``0.001 Σ u²``, plus the move suppression ``move`` and the terminal
        energy term ``weight · h(z_H)²`` of ``energy`` (see :meth:`plan`).
        In ``cost_mode="fixed"`` the fixed quadratic."""
        cfg = self.config
        Z = rollout(A, B, o, z0, U)
        R = self.cost.R
        torque = np.einsum("ekn,nm,ekm->e", U, R, U)
        if move is not None:
            torque = torque + move_cost(*move, U)
        if cfg.cost_mode != "gauss_newton":
            Qf = riccati_terminal(A, B, self.cost.Q, R, cfg.terminal_doublings)
            d = Z - self.cost.z_ref
            return (np.einsum("eki,ij,ekj->e", d[:, :-1], self.cost.Q, d[:, :-1])
                    + np.einsum("ei,eij,ej->e", d[:, -1], Qf, d[:, -1]) + torque)
        J, rho, z_t = gauss_newton_factors(self.model, Z, cfg.ridge, speed_weight=cfg.speed_weight, target=target)
        d = Z - z_t
        r = np.einsum("ekpn,ekn->ekp", J, d)  # the linearised residual at its own point: r̄
        stage = (r[:, :-1] ** 2).sum(axis=(1, 2)) + (rho[:, :-1] * (d[:, :-1] ** 2).sum(axis=-1)).sum(axis=1)
        Qf = riccati_terminal(A, B, factored_weights(J[:, -1], rho[:, -1]), R, cfg.terminal_doublings)
        total = stage + np.einsum("ei,eij,ej->e", d[:, -1], Qf, d[:, -1]) + torque
        if energy is not None and np.any(energy[0] > 0):
            h, _ = energy_deficit(self.model, Z[:, -1], energy[1])
            total = total + np.where(energy[0] > 0, energy[0] * np.nan_to_num(h) ** 2, 0.0)
        return total


__all__ = ["SQP_STARTS", "ChunkPlan", "SQPPlanner", "no_plan", "rollout"]
