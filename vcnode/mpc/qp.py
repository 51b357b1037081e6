"""The latent MPC quadratic program, condensed and solved with OSQP.

Problem (one instance; latent dimension ``nz``, ``nu`` controls, horizon ``H``)::

    min_u   Σ_{k=1}^{H-1} (z_k - z_ref)ᵀ Q (z_k - z_ref) + (z_H - z_ref)ᵀ Qf (z_H - z_ref)
            + Σ_{k=0}^{H-1} u_kᵀ R u_k
    s.t.    z_{k+1} = A_d z_k + B_d u_k + o_d,   z_0 given
            u_low  ≤ u_k ≤ u_high                 k = 0 … H-1
            z_low  ≤ z_k ≤ z_high  (optional)     k = 1 … H

Condensed form (:mod:`vcnode.mpc.condense`): the states are eliminated, ``Z = [z_1 … z_H] = Γ U + free``, with
``free = Φ z_0 + Ω`` (the trajectory under zero control) and ``Γ`` block lower triangular
(``Γ[k-1, j] = A^{k-1-j} B`` for ``j < k``). The decision vector is ``U = [u_0 … u_{H-1}]``
(``H·nu`` numbers); OSQP sees ``½ Uᵀ P U + qᵀ U`` with

    P = 2 (Γᵀ Q̄ Γ + R̄),   q = 2 Γᵀ Q̄ (free - Z_ref),   Q̄ = blkdiag(Q, …, Q, Qf)

and the constraint matrix ``[I ; Γ]`` (the Γ rows only when state bounds are given).
The constant term ``(z_0 - z_ref)ᵀ Q (z_0 - z_ref)`` is left out: it does not depend on U.

One OSQP workspace is set up per structure (``nz, nu, H`` and whether state bounds are
used) and afterwards only its values are updated (``Px``, ``q``, ``Ax``, ``l``, ``u``) and
warm-started with the previous plan shifted by one step and, where the caller keeps them per
instance (``warm_dual``), that instance's own duals, so a solve does not depend on which
instance the shared workspace solved before it.

Failure handling (never raises into the control loop): non-finite inputs, ``l > u``, or any
OSQP status other than ``OSQP_SOLVED`` give ``solved=False``, ``used_safe_action=True`` and
the **safe plan**: the previous solved plan shifted by one step (last control repeated),
or, when there is none, zero torque clipped into the bounds. ``status`` names the reason.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from vcnode.mpc.condense import condense


#: OSQP's initial ADMM step size (its default), restored before every solve
RHO = 0.1
#: ADMM iterations between rho updates; OSQP's default (0) derives it from timing the setup,
#: which makes the iterates depend on the machine's speed
ADAPTIVE_RHO_INTERVAL = 25


@dataclass(frozen=True)
class QPSettings:
    """OSQP settings used for every solve."""

    #: absolute / relative tolerances (1e-6: plans agree to ~1e-5 with bounds active too)
    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    #: iteration cap; a solve that reaches it counts as failed (safe action)
    max_iter: int = 4000
    #: polish with the active set; off by default: OSQP 1.1 prints "Polishing not needed"
    #: to stdout even with verbose=False, and the tolerances above are already tight
    polish: bool = False
    #: seconds; 0 means no limit
    time_limit: float = 0.0


@dataclass
class QPSolution:
    """Result of one latent QP solve.

    ``u`` (H, nu) raw torques, ``z`` (H+1, nz) predicted latent states (z_0 first) under
    ``u``; ``status`` OSQP's status string or the reason a solve was skipped; ``solved``
    True only for ``OSQP_SOLVED``; ``used_safe_action`` True when ``u`` is the safe plan;
    ``solve_time_s`` wall time of the whole call in seconds (condensing + OSQP)."""

    u: np.ndarray
    z: np.ndarray
    status: str
    solved: bool
    used_safe_action: bool
    solve_time_s: float
    iterations: int = 0
    objective: float = float("nan")
    #: OSQP's duals (H·nu,) of a solved problem, else None
    dual: np.ndarray | None = None


def _upper_pattern(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of a dense upper triangle in CSC order (column-major, rows ascending)."""
    cols, rows = np.nonzero(np.tril(np.ones((n, n), dtype=bool)))  # (col, row) row-major = CSC of triu
    return rows, cols


def _csc_pattern(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of ``mask``'s True entries in CSC order."""
    cols, rows = np.nonzero(mask.T)
    return rows, cols


@dataclass
class _Workspace:
    solver: osqp.OSQP
    p_rows: np.ndarray
    p_cols: np.ndarray
    a_rows: np.ndarray | None  # CSC pattern of A = [I; Γ]; None without state bounds
    a_cols: np.ndarray | None


class LatentQP:
    """Condensed latent MPC QP for a fixed structure (nz, nu, horizon); see module docstring.

    ``u_low``/``u_high`` (nu,) are raw torque bounds (default ±2 N·m)."""

    def __init__(
        self,
        nz: int,
        nu: int = 1,
        horizon: int = 24,
        u_low: np.ndarray | float = -2.0,
        u_high: np.ndarray | float = 2.0,
        settings: QPSettings | None = None,
    ) -> None:
        if nz < 1 or nu < 1 or horizon < 1:
            raise ValueError(f"nz, nu and horizon must be positive, got {nz}, {nu}, {horizon}")
        self.nz, self.nu, self.horizon = int(nz), int(nu), int(horizon)
        self.u_low = np.broadcast_to(np.asarray(u_low, dtype=np.float64), (nu,)).copy()
        self.u_high = np.broadcast_to(np.asarray(u_high, dtype=np.float64), (nu,)).copy()
        if not np.all(self.u_low <= self.u_high):
            raise ValueError(f"u_low {self.u_low} must not exceed u_high {self.u_high}")
        self.settings = settings or QPSettings()
        self._l_box = np.tile(self.u_low, horizon)
        self._u_box = np.tile(self.u_high, horizon)
        self._ws: dict[bool, _Workspace] = {}
        #: previous solved plan (H, nu) and OSQP duals, for warm start and the safe action
        self.last_plan: np.ndarray | None = None
        self._last_dual: dict[bool, np.ndarray] = {}

    # ------------------------------------------------------------------ public
    @property
    def n_var(self) -> int:
        """Length of the decision vector U = [u_0 … u_{H-1}]."""
        return self.horizon * self.nu

    def reset(self) -> None:
        """Forget the previous plan (start of a new episode)."""
        self.last_plan = None
        self._last_dual.clear()

    def safe_plan(self, previous: np.ndarray | None = None) -> np.ndarray:
        """The documented safe plan (H, nu): ``previous`` shifted one step with its last
        control repeated, else zero torque clipped into the bounds."""
        prev = self.last_plan if previous is None else previous
        if prev is not None and np.all(np.isfinite(prev)):
            plan = np.concatenate([prev[1:], prev[-1:]], axis=0)
        else:
            plan = np.zeros((self.horizon, self.nu))
        return np.clip(plan, self.u_low, self.u_high)

    def solve(
        self,
        A_d: np.ndarray,
        B_d: np.ndarray,
        o_d: np.ndarray,
        z0: np.ndarray,
        z_ref: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        Qf: np.ndarray,
        z_low: np.ndarray | None = None,
        z_high: np.ndarray | None = None,
    ) -> QPSolution:
        """Solve one instance. ``A_d (nz,nz)``, ``B_d (nz,nu)``, ``o_d (nz,)``, ``z0, z_ref
        (nz,)``, ``Q, Qf (nz,nz)``, ``R (nu,nu)``, optional ``z_low, z_high (nz,)`` (±inf
        allowed). Warm-starts from and updates :attr:`last_plan`. Never raises."""
        t0 = time.perf_counter()
        H, nz, nu = self.horizon, self.nz, self.nu
        try:
            arrays = [np.asarray(a, dtype=np.float64) for a in (A_d, B_d, o_d, z0, z_ref, Q, R, Qf)]
            shapes = [(nz, nz), (nz, nu), (nz,), (nz,), (nz,), (nz, nz), (nu, nu), (nz, nz)]
            for a, s, name in zip(arrays, shapes, ("A_d", "B_d", "o_d", "z0", "z_ref", "Q", "R", "Qf")):
                if a.shape != s:
                    return self._fail(f"invalid_input: {name} has shape {a.shape}, expected {s}", z0, t0)
            if not all(np.all(np.isfinite(a)) for a in arrays):
                return self._fail("invalid_input: non-finite value in the model, state or cost", z0, t0)
            bounded = z_low is not None or z_high is not None
            cq = condense(*(a[None] for a in arrays[:5]), arrays[5], arrays[6], arrays[7], H, with_gamma=bounded)
            gamma = None if cq.gamma is None else cq.gamma[0]
            sol = self.solve_condensed(cq.P[0], cq.q[0], gamma, cq.free[0], z_low, z_high, t0=t0)
        except Exception as exc:  # noqa: BLE001 - the control loop must keep running
            return self._fail(f"error: {type(exc).__name__}: {exc}", z0, t0)
        sol.z = self._rollout(arrays[0], arrays[1], arrays[2], arrays[3], sol.u)
        return sol

    def solve_condensed(
        self,
        P: np.ndarray,
        q: np.ndarray,
        gamma: np.ndarray | None,
        free: np.ndarray,
        z_low: np.ndarray | None = None,
        z_high: np.ndarray | None = None,
        warm_plan: np.ndarray | None = None,
        previous_plan: np.ndarray | None = None,
        t0: float | None = None,
        warm_dual: np.ndarray | None = None,
    ) -> QPSolution:
        """Solve an already condensed instance (``P (n,n)``, ``q (n,)``, ``gamma (H·nz, n)``
        or None (then no state bounds and no predicted ``z``), ``free (H·nz,)``, see
        :func:`condense`). Uses :attr:`last_plan` for the warm start and
        safe plan unless ``warm_plan``/``previous_plan`` (H, nu) are given (the batched
        controller keeps one per instance); ``warm_dual (n_constraints,)``: the duals to start
        from (zeros where NaN) instead of the workspace's last ones. ``z`` of the result holds only ``free``-based
        predictions z_1..z_H prefixed by NaN for z_0 (callers with z_0 fill it). Never raises."""
        t0 = time.perf_counter() if t0 is None else t0
        H, nz, nu = self.horizon, self.nz, self.nu
        prev = self.last_plan if previous_plan is None else previous_plan
        state_bounds = z_low is not None or z_high is not None
        try:
            if not (np.isfinite(P).all() and np.isfinite(q).all()):
                return self._fail("invalid_input: non-finite value in the condensed QP", None, t0, prev)
            l_u, u_u = self._l_box, self._u_box
            if state_bounds and gamma is None:
                return self._fail("invalid_input: state bounds need the condensed gamma", None, t0, prev)
            if state_bounds:
                zl = np.full(nz, -np.inf) if z_low is None else np.asarray(z_low, dtype=np.float64).reshape(nz)
                zh = np.full(nz, np.inf) if z_high is None else np.asarray(z_high, dtype=np.float64).reshape(nz)
                if np.any(np.isnan(zl)) or np.any(np.isnan(zh)):
                    return self._fail("invalid_input: NaN in state bounds", None, t0, prev)
                if np.any(zl > zh):
                    return self._fail("invalid_bounds: z_low > z_high", None, t0, prev)
                l_all = np.concatenate([l_u, np.tile(zl, H) - free])
                u_all = np.concatenate([u_u, np.tile(zh, H) - free])
            else:
                l_all, u_all = l_u, u_u
            ws = self._workspace(state_bounds, P, q, gamma, l_all, u_all)
            Px = P[ws.p_rows, ws.p_cols]
            if state_bounds:
                Ax = self._a_values(gamma, ws.a_rows, ws.a_cols)
                ws.solver.update(Px=Px, q=q, Ax=Ax, l=l_all, u=u_all)
            else:  # the box bounds never change: only the cost is updated
                ws.solver.update(Px=Px, q=q)
            # OSQP adapts rho during a solve and keeps it: start every solve from the same rho, so
            # a plan does not depend on what the workspace solved before it
            ws.solver.update_settings(rho=RHO)
            warm = self.safe_plan(prev) if warm_plan is None else warm_plan
            y = self._last_dual.get(state_bounds)
            if warm_dual is not None:
                y0 = np.asarray(warm_dual, dtype=np.float64)
                ws.solver.warm_start(x=warm.reshape(-1), y=np.where(np.isfinite(y0), y0, 0.0))
            elif y is not None and previous_plan is None:
                ws.solver.warm_start(x=warm.reshape(-1), y=y)
            else:
                ws.solver.warm_start(x=warm.reshape(-1))
            res = ws.solver.solve(raise_error=False)
        except Exception as exc:  # noqa: BLE001
            return self._fail(f"error: {type(exc).__name__}: {exc}", None, t0, prev)
        status = str(res.info.status)
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED and np.isfinite(res.x).all()
        if not ok:
            return self._fail(status, None, t0, prev, iterations=int(res.info.iter))
        plan = np.clip(np.asarray(res.x, dtype=np.float64).reshape(H, nu), self.u_low, self.u_high)
        if previous_plan is None:
            self.last_plan = plan
            self._last_dual[state_bounds] = np.asarray(res.y, dtype=np.float64).copy()
        z = np.full((H + 1, nz), np.nan)
        if gamma is not None:
            z[1:] = (free + gamma @ plan.reshape(-1)).reshape(H, nz)
        return QPSolution(
            u=plan,
            z=z,
            status=status,
            solved=True,
            used_safe_action=False,
            solve_time_s=time.perf_counter() - t0,
            iterations=int(res.info.iter),
            objective=float(res.info.obj_val),
            dual=np.asarray(res.y, dtype=np.float64).copy(),
        )

    # ----------------------------------------------------------------- private
    def _workspace(self, state_bounds: bool, P, q, gamma, l_all, u_all) -> _Workspace:
        ws = self._ws.get(state_bounds)
        if ws is not None:
            return ws
        n = self.n_var
        p_rows, p_cols = _upper_pattern(n)
        P_csc = sp.csc_matrix((P[p_rows, p_cols], (p_rows, p_cols)), shape=(n, n))
        a_rows = a_cols = None
        if state_bounds:
            H, nz, nu = self.horizon, self.nz, self.nu
            # A = [I; Γ]; Γ is block lower triangular (z_{i+1} depends on u_0 … u_i)
            mask = np.vstack(
                [np.eye(n, dtype=bool), np.kron(np.tril(np.ones((H, H), dtype=bool)), np.ones((nz, nu), dtype=bool))]
            )
            a_rows, a_cols = _csc_pattern(mask)
            A_csc = sp.csc_matrix((self._a_values(gamma, a_rows, a_cols), (a_rows, a_cols)), shape=mask.shape)
        else:
            A_csc = sp.identity(n, format="csc")
        s = self.settings
        solver = osqp.OSQP()
        extra = {"time_limit": s.time_limit} if s.time_limit > 0 else {}
        solver.setup(
            P_csc,
            q,
            A_csc,
            l_all,
            u_all,
            verbose=False,
            warm_starting=True,
            rho=RHO,
            adaptive_rho_interval=ADAPTIVE_RHO_INTERVAL,
            polishing=s.polish,
            eps_abs=s.eps_abs,
            eps_rel=s.eps_rel,
            max_iter=s.max_iter,
            **extra,
        )
        ws = _Workspace(solver, p_rows, p_cols, a_rows, a_cols)
        self._ws[state_bounds] = ws
        return ws

    def _fail(self, status, z0, t0, prev=None, iterations: int = 0) -> QPSolution:
        plan = self.safe_plan(prev)
        z = np.full((self.horizon + 1, self.nz), np.nan)
        if z0 is not None:
            z0a = np.asarray(z0, dtype=np.float64).reshape(-1)
            if z0a.shape == (self.nz,):
                z[0] = z0a
        return QPSolution(
            u=plan,
            z=z,
            status=str(status),
            solved=False,
            used_safe_action=True,
            solve_time_s=time.perf_counter() - t0,
            iterations=iterations,
        )

    def _a_values(self, gamma: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Values of A = [I; Γ] at the CSC pattern (rows, cols)."""
        n = self.n_var
        out = np.empty(len(rows))
        eye = rows < n
        out[eye] = (rows[eye] == cols[eye]).astype(np.float64)
        out[~eye] = gamma[rows[~eye] - n, cols[~eye]]
        return out

    @staticmethod
    def _rollout(A, B, o, z0, plan) -> np.ndarray:
        z = np.empty((len(plan) + 1, len(z0)))
        z[0] = z0
        for k, u in enumerate(plan):
            z[k + 1] = A @ z[k] + B @ u + o
        return z


__all__ = ["LatentQP", "QPSettings", "QPSolution"]
