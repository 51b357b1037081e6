"""The latent MPC: identify, lift, solve a convex QP, apply the first control; batched.

At every control step, for each of ``E`` instances of a task (:class:`vcnode.mpc.task.Task`):

1. **Identify** the discrete latent system ``z' = A z + B u + o`` from the last ``history``
   observed ``(x, u)`` pairs (fewer, down to one, early in an episode, where the model reads
   any window length: :attr:`LatentMPC.min_history`) (one batched model call, the only call that is guarded: a failure
   gives every instance the safe action and is counted in :attr:`LatentMPC.model_failures`).
   A window in which nothing moves (:func:`context_excitation` below ``min_excitation``)
   identifies nothing, so such an instance is not identified and keeps the system from its last
   informative window.
2. **Correct the offset** where the instance has been in the task's near-target region for
   the last ``offset_steps`` observations: a constant input disturbance ``d̂``, the least-squares
   fit of the model's one-step latent residuals over those transitions, is added as ``B d̂`` to
   ``o`` (offset-free MPC); there the residual's zero is also the autoencoder's round-trip error
   at the observed state (:func:`vcnode.mpc.cost.round_trip_target`).
3. **Hold** the system over the task's ``stage_steps`` control steps per planning stage
   (:mod:`vcnode.mpc.stages`; 1 by default), then **lift** ``z_0 = encode(x)`` and **plan** by SQP (:class:`vcnode.mpc.sqp.SQPPlanner`):
   ``sqp_iterations`` rounds of Gauss–Newton lifting of the task's stage cost along the plan,
   the Riccati terminal over ``2^terminal_doublings`` steps, and the condensed QP on one OSQP
   workspace (set up once, warm-started from each instance's own plan and duals), from the
   shifted previous plan and, for the instances the task lets explore, from the constant plans
   in ``sqp_starts``, all starts in one batch.
   With ``time_budget_ms`` the step stops planning when the next round would not fit in it
   and keeps the plans found so far (counted in :attr:`LatentMPC.budget_cuts`).
4. **Apply** the first control; where a QP fails the instance takes the safe plan (its
   previous plan shifted), so repeated failures keep shifting it.

The task's shaping hooks (:class:`vcnode.mpc.task.Shaping`) may adjust the identification and
the planned system, add a terminal term, pick who explores and filter the applied action.
Sizes, bounds and costs come from the task; the core reads no observation index. A step
runs with one BLAS thread: its matrices are small, and on a busy machine BLAS's worker threads
only wait for cores (a 72-row decoder Jacobian once took 140 ms instead of 0.6).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from threadpoolctl import ThreadpoolController

from vcnode.mpc.cost import decoded_target, round_trip_target
from vcnode.mpc.qp import LatentQP, QPSettings
from vcnode.mpc.sqp import SQPPlanner, check_starts, no_plan
from vcnode.mpc.stages import held_system
from vcnode.mpc.task import Task


class IdentifyingModel(Protocol):
    """What the core needs from :class:`vcnode.models.predictor.Predictor`."""

    latent_dim: int

    def identify(self, x_hist: np.ndarray, u_hist: np.ndarray, d_shift: np.ndarray | None = None): ...

    def encode(self, x: np.ndarray) -> np.ndarray: ...

    def decode(self, z: np.ndarray) -> np.ndarray: ...

    def decode_with_jacobian(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class LatentMPCConfig:
    """Settings of :class:`LatentMPC` (the task's own settings live in its task)."""

    #: MPC horizon in control steps (the paper: 24)
    horizon: int = 24
    #: observed steps identified from (the model's context: 30)
    history: int = 30
    #: lift-and-solve rounds per step
    sqp_iterations: int = 3
    #: the SQP's starting plans, comma-separated: "shifted" first, then any of "high", "low", "zero"
    sqp_starts: str = "shifted,high,low"
    #: relative ridge of the Gauss–Newton stage weights
    ridge: float = 1e-3
    #: the terminal cost-to-go covers 2^this steps past the horizon (0: the last stage's weight)
    terminal_doublings: int = 4
    #: persistent-excitation gate: windows that move less than this keep the last informative model (0: off)
    min_excitation: float = 0.1
    #: offset-free correction from this many observed transitions in the near-target region (0: off)
    offset_steps: int = 5
    #: wall-clock budget of one step in ms (0: none); off by default, since with it a plan depends on the machine's speed
    time_budget_ms: float = 0.0
    qp: QPSettings = field(default_factory=QPSettings)

    def __post_init__(self) -> None:
        for name in ("horizon", "history", "sqp_iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in ("ridge", "terminal_doublings", "min_excitation", "offset_steps", "time_budget_ms"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and at least 0, got {value}")
        check_starts(self.sqp_starts)


@dataclass
class StepInfo:
    """Per-step diagnostics of a batch of E instances.

    ``identify_s``: wall time of identification and corrections (s); ``qp_s (E,)``: each
    instance's planning time (its share of the batched work plus its solves), s; ``solve_s (E,)``:
    mean time of one OSQP solve (NaN where none ran), s; ``solved``, ``used_safe_action (E,)``;
    ``status`` E strings; ``plan (E, H, nu)``; ``z_pred (E, H, nz)`` predicted z_1..z_H;
    ``reused_model (E,)``: kept model used (uninformative window); ``model_error``: the guarded
    model call's error this step, or None; ``budget_cut (E,)``: the time budget left out a
    round or the multi-start comparison of the instance."""

    identify_s: float
    qp_s: np.ndarray
    solve_s: np.ndarray
    solved: np.ndarray
    used_safe_action: np.ndarray
    status: list[str]
    plan: np.ndarray
    z_pred: np.ndarray
    reused_model: np.ndarray
    model_error: str | None = None
    budget_cut: np.ndarray | None = None


def context_excitation(obs_history: np.ndarray, u_history: np.ndarray) -> np.ndarray:
    """How much a window moves, per instance: ``sqrt(Σ_d var_t x_d) + sqrt(Σ_d var_t u_d)``
    over ``(E, N, ·)`` windows (raw units), shape (E,). Zero for a constant window."""
    x = np.asarray(obs_history, dtype=np.float64)
    u = np.asarray(u_history, dtype=np.float64)
    return np.sqrt(x.var(axis=1).sum(axis=-1)) + np.sqrt(u.var(axis=1).sum(axis=-1))


def _finite(*arrays: np.ndarray) -> np.ndarray:
    """(E,) rows finite in every array."""
    return np.logical_and.reduce([np.isfinite(a.reshape(len(a), -1)).all(axis=1) for a in arrays])


class LatentMPC:
    """Receding-horizon MPC of ``task`` in the latent space of ``model`` (see the module docstring)."""

    name = "vcnode"
    needs_history = True

    def __init__(self, model: IdentifyingModel, task: Task, config: LatentMPCConfig | None = None,
                 warm_up: bool = True, chunk: int = 512) -> None:
        """``warm_up``: run one step on a still window at the task's target and forget it, so
        that the first real step pays none of the one-off costs (OSQP's setup, torch's and
        BLAS's first calls), as a real-time loop needs. ``chunk``: instances planned together
        (memory: chunk · starts · (H·nz)·(H·nu) floats), a memory bound, not a control setting."""
        if chunk < 1:
            raise ValueError(f"chunk must be at least 1, got {chunk}")
        self.chunk = int(chunk)
        self.model, self.task = model, task
        self.config = cfg = config or LatentMPCConfig()
        self.nz, self.nu = int(model.latent_dim), int(task.act_dim)
        self.qp = LatentQP(self.nz, self.nu, cfg.horizon, task.u_low, task.u_high, settings=cfg.qp)
        self.planner = SQPPlanner(model, task, self.qp, cfg.sqp_iterations, cfg.sqp_starts, cfg.ridge,
                                  cfg.terminal_doublings)
        self.shaping = task.shaping(model)
        #: the shortest window it plans from: 1 where the model reads any window length (the
        #: window then grows from the first step), else the whole ``history``
        self.min_history = min(int(getattr(model, "min_context", cfg.history)), cfg.history)
        #: control steps per planning stage; with more than one a plan is kept, not shifted, between steps
        self.stage = int(getattr(task, "stage_steps", 1))
        #: (p,) the residual's zero away from the target (:func:`vcnode.mpc.cost.decoded_target`)
        self.zero = decoded_target(model, task)
        self.plans: np.ndarray | None = None  # (E, H, nu), NaN rows = no previous plan
        self.duals: np.ndarray | None = None  # (E, H·nu) OSQP duals of those plans, NaN = none
        self.models: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # kept (A, B, o)
        #: steps on which the guarded model call failed (every instance then took the safe action)
        self.model_failures = 0
        #: steps on which the time budget cut some instance's planning short
        self.budget_cuts = 0
        self._blas = ThreadpoolController()
        if warm_up:
            x = np.broadcast_to(np.asarray(task.target, dtype=np.float64), (1, cfg.history + 1, len(task.target)))
            self.act_batch(x[:, :-1], np.zeros((1, cfg.history, self.nu)), x[:, -1])
            self.reset()
            self.model_failures = self.budget_cuts = 0

    def reset(self, n: int | None = None) -> None:
        """Forget previous plans and kept models (start of new episodes)."""
        self.plans = None if n is None else np.full((n, self.config.horizon, self.nu), np.nan)
        self.duals = None
        self.models = None
        self.shaping.reset(n)

    def act_batch(self, obs_history: np.ndarray, u_history: np.ndarray,
                  obs: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        """First controls ``(E, nu)`` for the windows ``obs_history (E, N, dx)``, ``u_history
        (E, N, nu)`` (``u_history[:, k]`` applied at ``obs_history[:, k]``) and the current
        ``obs (E, dx)``, raw units. Raises ``ValueError`` for mismatched shapes only."""
        with self._blas.limit(limits=1, user_api="blas"):
            return self._act_batch(obs_history, u_history, obs)

    def _act_batch(self, obs_history, u_history, obs) -> tuple[np.ndarray, StepInfo]:
        cfg, task = self.config, self.task
        H, nz, nu = cfg.horizon, self.nz, self.nu
        obs = np.asarray(obs, dtype=np.float64)
        xh = np.asarray(obs_history, dtype=np.float64)
        uh = np.asarray(u_history, dtype=np.float64)
        E = len(obs)
        if xh.ndim != 3 or uh.ndim != 3 or len(xh) != E or len(uh) != E:
            raise ValueError(f"expected obs_history (E,N,dx), u_history (E,N,du) with E={E}; got {xh.shape}, {uh.shape}")
        if self.plans is None or len(self.plans) != E:
            self.plans = np.full((E, H, nu), np.nan)
        if self.duals is None or len(self.duals) != E:
            self.duals = np.full((E, H * nu), np.nan)
        duals = np.full((E, H * nu), np.nan)
        cut = np.zeros(E, dtype=bool)
        plans = np.empty((E, H, nu))
        z_pred = np.full((E, H, nz), np.nan)
        qp_s, osqp_s, n_solves = np.zeros(E), np.zeros(E), np.zeros(E)
        solved = np.zeros(E, dtype=bool)
        status = ["not_run"] * E

        t0 = time.perf_counter()
        deadline = self.planner.clock() + cfg.time_budget_ms / 1e3 if cfg.time_budget_ms > 0 else None
        # non-finite inputs never reach the model: their system stays NaN and they take the safe action
        ok = _finite(xh, uh, obs)
        A, B = np.full((E, nz, nz), np.nan), np.full((E, nz, nu), np.nan)
        o, z0 = np.full((E, nz), np.nan), np.full((E, nz), np.nan)
        error = None
        self.shaping.window(xh.shape[1], cfg.history)
        reused = self._reuses(xh, uh)
        new = ok & ~reused  # the gate keeps the others' models: identifying them would be thrown away
        if ok.any():
            try:
                ident = self.shaping.identify(self.model, xh, uh, new) if new.any() else None
                z_ok = self.model.encode(obs[ok])
            except Exception as exc:  # noqa: BLE001 - the guarded model call; counted and reported
                error = f"model_error: {type(exc).__name__}: {exc}"
                self.model_failures += 1
            else:
                if ident is not None:
                    A[new], B[new], o[new] = ident.A_d, ident.B_d, ident.o_d
                z0[ok] = z_ok
        A, B, o = self._gate(A, B, o, reused)
        self.shaping.identified(A, B, o)
        k = min(cfg.offset_steps, xh.shape[1])
        near = np.all(task.near_target(np.concatenate([xh[:, xh.shape[1] - k:], obs[:, None]], axis=1)), axis=1)
        if cfg.offset_steps > 0 and near.any():
            o = o.copy()
            o[near] += self._offset_correction(xh[near, -k:], uh[near, -k:], obs[near], A[near], B[near], o[near])
        B, o = self.shaping.adjust(obs, A, B, o, near)
        A, B, o = held_system(A, B, o, self.stage)
        identify_s = time.perf_counter() - t0

        if error is not None:
            reused = np.zeros(E, dtype=bool)
            for i in range(E):
                plans[i] = self.qp.safe_plan(no_plan(self._previous(i), H, nu))
                status[i] = error
        else:
            zero = np.broadcast_to(self.zero, (E, len(self.zero))).copy()
            if near.any():
                zero[near] = round_trip_target(self.model, task, obs[near])
            explore = self.shaping.explore(obs)
            terminal = self.shaping.terminal(obs)
            chunks = []
            for lo in range(0, E, self.chunk):
                sl = slice(lo, min(E, lo + self.chunk))
                tc = time.perf_counter()
                finite = _finite(A[sl], B[sl], o[sl], z0[sl])
                Ac, Bc = np.where(finite[:, None, None], A[sl], 0.0), np.where(finite[:, None, None], B[sl], 0.0)
                oc, zc = np.where(finite[:, None], o[sl], 0.0), np.where(finite[:, None], z0[sl], 0.0)
                prev = [self._previous(i) for i in range(sl.start, sl.stop)]
                keep = self.stage > 1  # a stage outlasts a step: the plan still starts where it did
                shifted = np.stack([p_ if keep and p_ is not None else self.qp.safe_plan(no_plan(p_, H, nu)) for p_ in prev])
                qp_s[sl] += (time.perf_counter() - tc) / (sl.stop - sl.start)
                shifted_duals = self.duals[sl] if keep else np.concatenate([self.duals[sl, nu:], self.duals[sl, -nu:]], axis=1)
                best = self.planner.plan(Ac, Bc, oc, zc, zero[sl], shifted, prev, finite, explore=explore[sl],
                                         terminal=None if terminal is None else terminal.take(sl),
                                         duals=shifted_duals, deadline=deadline)
                plans[sl], solved[sl], status[sl], duals[sl], cut[sl] = best.u, best.solved, best.status, best.dual, best.cut
                qp_s[sl] += best.qp_s
                osqp_s[sl] += best.osqp_s
                n_solves[sl] += best.n_solves
                chunks.append((sl, finite, best.lifted))
            plans[:, 0] = self.shaping.filter_action(plans[:, 0], obs)
            for sl, finite, lifted in chunks:  # the chunk's lifted dynamics: no second rollout loop
                z_pred[sl] = np.where(finite[:, None, None], lifted.rollout(plans[sl]), np.nan)
        self.plans, self.duals = plans, duals
        self.budget_cuts += int(cut.any())
        info = StepInfo(identify_s=identify_s, qp_s=qp_s,
                        solve_s=np.where(n_solves > 0, osqp_s / np.maximum(n_solves, 1), np.nan),
                        solved=solved, used_safe_action=~solved, status=status, plan=plans, z_pred=z_pred,
                        reused_model=reused, model_error=error, budget_cut=cut)
        return plans[:, 0, :].copy(), info

    def act(self, obs_history: np.ndarray, u_history: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, dict]:
        """One instance: ``obs_history (N, dx)``, ``u_history (N, nu)``, ``obs (dx,)`` ->
        ``(u (nu,), info)``, info keys ``identify_s, qp_s, solved, used_safe_action, status,
        plan (H, nu), reused_model``."""
        if self.plans is not None and len(self.plans) != 1:
            self.plans = None
        u, info = self.act_batch(np.asarray(obs_history)[None], np.asarray(u_history)[None], np.asarray(obs)[None])
        return u[0], {"identify_s": info.identify_s, "qp_s": float(info.qp_s[0]), "solved": bool(info.solved[0]),
                      "used_safe_action": bool(info.used_safe_action[0]), "status": info.status[0],
                      "plan": info.plan[0], "reused_model": bool(info.reused_model[0])}

    def _offset_correction(self, xh, uh, obs, A, B, o) -> np.ndarray:
        """``B d̂ (e, nz)``: ``d̂`` the least-squares input disturbance of the model's mean latent
        one-step residual ``z_{j+1} - (A z_j + B u_j + o)`` over the transitions of ``xh (e,k,dx)``,
        ``uh (e,k,nu)`` (the last one ends at ``obs``); zero where unavailable."""
        e, nz = o.shape
        d = np.zeros((e, nz))
        x_seq = np.concatenate([xh, obs[:, None]], axis=1)  # (e, k+1, dx)
        ok = _finite(x_seq, A)
        if not ok.any():
            return d
        z = np.asarray(self.model.encode(x_seq[ok]), dtype=np.float64)  # (e, k+1, nz)
        b = B[ok]
        pred = np.einsum("eij,ekj->eki", A[ok], z[:, :-1]) + np.einsum("eij,ekj->eki", b, uh[ok]) + o[ok, None]
        residual = (z[:, 1:] - pred).mean(axis=1)
        btb = np.einsum("eij,eik->ejk", b, b) + 1e-9 * np.eye(b.shape[-1])
        dhat = np.linalg.solve(btb, np.einsum("eij,ei->ej", b, residual)[..., None])[..., 0]
        d[ok] = np.einsum("eij,ej->ei", b, dhat)
        return d

    def _reuses(self, xh, uh) -> np.ndarray:
        """(E,) the instances whose window is uninformative (the persistent-excitation gate) and
        that have a kept model to plan with instead."""
        E = len(xh)
        if self.models is None or len(self.models[0]) != E or self.config.min_excitation <= 0:
            return np.zeros(E, dtype=bool)
        return (context_excitation(xh, uh) < self.config.min_excitation) & _finite(self.models[0])

    def _gate(self, A, B, o, reuse):
        """The systems to plan with: the kept ones where ``reuse (E,)``, else the new ones,
        which are kept where finite (all of them on an episode's first step)."""
        if self.models is None or len(self.models[0]) != len(A):
            self.models = (A.copy(), B.copy(), o.copy())
            return A, B, o
        kA, kB, ko = self.models
        keep = ~reuse & _finite(A, B, o)
        kA[keep], kB[keep], ko[keep] = A[keep], B[keep], o[keep]
        A = np.where(reuse[:, None, None], kA, A)
        B = np.where(reuse[:, None, None], kB, B)
        o = np.where(reuse[:, None], ko, o)
        return A, B, o

    def _previous(self, i: int) -> np.ndarray | None:
        p = self.plans[i] if self.plans is not None and i < len(self.plans) else None
        return None if p is None or not np.all(np.isfinite(p)) else p


__all__ = ["IdentifyingModel", "LatentMPC", "LatentMPCConfig", "StepInfo", "context_excitation"]
