"""Per-tab state of the explorer's cart-pole: a :class:`~app.session.Session` with the cart-pole's
parameters, simulator, model, results and recording.

The threading rules are the pendulum session's (:mod:`app.session`): every field under the
session's lock, computations single-flight with latest-wins coalescing, a running swing-up
cancelled as soon as anything newer is asked for (or the tab switches back to the pendulum:
:meth:`~app.session.Session.cancel`). A swing-up first solves the same episode with the true
dynamics (the energy + LQR reference, :func:`app.scenario.run_cartpole_reference`: about 0.2 s
for 500 steps, on the tab's reference simulator), kept for the last few parameter sets, so every
streamed step carries it whole. The tab's controller is built after its first identification.
The recording (``…-cartpole.rrd``) is opened by ``open_recorder()`` with the first result.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.limits import check_cartpole_controls
from app.scenario import (
    CARTPOLE_MPC_STEPS,
    CARTPOLE_NOMINAL,
    SOLVERS,
    CartPoleIdentifyResult,
    CartPoleMPCProgress,
    CartPoleMPCResult,
    CartPoleReferenceResult,
    CartPoleSim,
    cartpole_controller,
    run_cartpole_identify,
    run_cartpole_mpc,
    run_cartpole_reference,
)
from app.session import REFERENCE_CACHE, Cancelled, JobKind, Session, _Job
from app.views.cartpole_text import CARTPOLE_REFERENCE


@dataclass(frozen=True)
class CartPoleParams:
    """What a tab's cart-pole controls say: g (m/s²), m_cart (kg), m_pole (kg), l (m, the
    pole's half-length), the excitation seed, the prediction's solver and posterior samples.
    Checked against the API's limits (:class:`app.limits.CartPoleControls`) when made."""

    g: float = CARTPOLE_NOMINAL["g"]
    m_cart: float = CARTPOLE_NOMINAL["m_cart"]
    m_pole: float = CARTPOLE_NOMINAL["m_pole"]
    l: float = CARTPOLE_NOMINAL["l"]  # noqa: E741
    seed: int = 0
    solver: str = "exact"
    samples: int = 16

    def __post_init__(self) -> None:
        if isinstance(self.solver, str) and self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; choose one of {', '.join(SOLVERS)}")
        checked = check_cartpole_controls(dataclasses.asdict(self))
        for name, value in checked.model_dump().items():
            object.__setattr__(self, name, value)

    @property
    def physics(self) -> dict[str, float]:
        """The four parameters as the scenarios take them."""
        return {"g": self.g, "m_cart": self.m_cart, "m_pole": self.m_pole, "l": self.l}


def identify_key(p: CartPoleParams | CartPoleIdentifyResult) -> tuple:
    """What an identification depends on."""
    physics = p.physics if isinstance(p, CartPoleParams) else p.params
    return (*(physics[k] for k in ("g", "m_cart", "m_pole", "l")), p.seed, p.solver, p.samples)


def mpc_key(p: CartPoleParams) -> tuple:
    """What a swing-up depends on: the four parameters and the seed."""
    return (p.g, p.m_cart, p.m_pole, p.l, p.seed)


class CartPoleSession(Session):
    """The cart-pole's state of one browser tab (see the module docstring). ``open_recorder()``
    (optional) returns the tab's cart-pole recording (a
    :class:`vcnode.recording.session.SessionRecording`); it is called once, with the first result."""

    def __init__(self, session_id: str, predictor: Any, sim: CartPoleSim,
                 open_recorder: Callable[[], Any] | None = None,
                 submit: Callable[[Callable[[], None]], Any] | None = None,
                 reference_sim: CartPoleSim | None = None) -> None:
        super().__init__(session_id, predictor, sim, None, submit=submit, reference_sim=reference_sim)
        self._params = CartPoleParams()  # type: ignore[assignment]
        self._open_recorder = open_recorder
        self._cartpole_references: dict[tuple, CartPoleReferenceResult] = {}

    def reset(self) -> CartPoleParams:  # type: ignore[override]
        """Back to the nominal cart-pole, seed 0 and the default solver and samples."""
        with self._lock:
            self._params = CartPoleParams()  # type: ignore[assignment]
            return self._params  # type: ignore[return-value]

    def controller(self) -> Any:
        """This tab's cart-pole controller (:func:`app.scenario.cartpole_controller`), built on first use."""
        if self._controller is None:
            self._controller = cartpole_controller(self._predictor)
        return self._controller

    def _compute(self, job: _Job, generation: int) -> CartPoleIdentifyResult | CartPoleMPCResult:
        p: CartPoleParams = job.params  # type: ignore[assignment]
        if job.kind == "identify":
            result = run_cartpole_identify(self._predictor, self._sim, p.physics, seed=p.seed, solver=p.solver,
                                           samples=p.samples)
            with self._lock:
                self.identify_result = result  # type: ignore[assignment]
                self.identify_count += 1
            return result

        def should_stop() -> bool:
            with self._lock:
                return self._generation != generation or self._closed

        reference = self._reference(p, should_stop)

        def progress(step: CartPoleMPCProgress) -> None:
            step.reference = reference
            if job.progress is not None:
                job.progress(step)

        mpc = run_cartpole_mpc(self._predictor, self._sim, p.physics, seed=p.seed, steps=CARTPOLE_MPC_STEPS,
                               should_stop=should_stop, controller=self.controller(), on_progress=progress)
        if mpc.cancelled:
            raise Cancelled
        mpc.reference = reference
        with self._lock:
            self.mpc_result = mpc  # type: ignore[assignment]
            self.mpc_count += 1
        return mpc

    def _reference(self, p: CartPoleParams, should_stop: Callable[[], bool]) -> CartPoleReferenceResult | None:
        """The true-dynamics reference of this swing-up, kept per parameter set; None if it failed."""
        key = mpc_key(p)
        with self._lock:
            kept = self._cartpole_references.get(key)
        if kept is not None:
            return kept
        try:
            ref = run_cartpole_reference(self._reference_sim, p.physics, seed=p.seed, steps=CARTPOLE_MPC_STEPS,
                                         controller=CARTPOLE_REFERENCE, should_stop=should_stop)
        except Exception as exc:  # the swing-up still runs: the reference is a comparison
            with self._lock:
                self.last_error = f"reference: {type(exc).__name__}: {exc}"
            return None
        if ref.cancelled:
            raise Cancelled
        with self._lock:
            self._cartpole_references[key] = ref
            while len(self._cartpole_references) > REFERENCE_CACHE:
                self._cartpole_references.pop(next(iter(self._cartpole_references)))
        return ref

    def _record(self, kind: JobKind, result: Any) -> None:
        with self._lock:
            opener = self._open_recorder if self._recorder is None and not self._closed else None
            self._open_recorder = None if opener is not None else self._open_recorder
        if opener is not None:
            try:
                recorder = opener()
            except Exception as exc:  # a bad recordings folder must not break the explorer
                with self._lock:
                    self.last_error = f"recording: {exc}"
                recorder = None
            with self._lock:
                closed = self._closed
                if not closed:
                    self._recorder = recorder
            if closed and recorder is not None:
                recorder.close()
        super()._record(kind, result)

    @property
    def recording_path(self) -> Any:
        """The path of this tab's cart-pole recording, None before the first result or without one."""
        recorder = self._recorder
        return None if recorder is None else recorder.path

    def snapshot(self) -> dict[str, Any]:
        """JSON-safe summary of what this tab's cart-pole shows (for ``GET /api/sessions``)."""
        with self._lock:
            params, ident, mpc = self._params, self.identify_result, self.mpc_result
            out: dict[str, Any] = {
                "params": dataclasses.asdict(params), "busy": self._busy, "identify_count": self.identify_count,
                "mpc_count": self.mpc_count, "last_error": self.last_error,
                "last_latency_ms": (self.latencies[-1][1] * 1000.0) if self.latencies else None,
                "view": dict(self._view),
            }
        if isinstance(ident, CartPoleIdentifyResult):
            out["identify"] = {
                **ident.params, "seed": ident.seed, "solver": ident.solver, "samples": ident.samples,
                "eigenvalues": [[float(z.real), float(z.imag)] for z in ident.eigenvalues],
                "pred_x": [float(v) for v in ident.pred_mean[:, 0]], "pred_theta": [float(v) for v in ident.pred_theta],
                "rmse_x": ident.rmse_x, "rmse_theta": ident.rmse_theta, "pole_frequency": ident.pole_frequency,
                "timings_ms": dict(ident.timings),
            }
        if isinstance(mpc, CartPoleMPCResult):
            out["mpc"] = {**mpc.params, "seed": mpc.seed, "success": mpc.success, "total_cost": mpc.total_cost,
                          "steps": int(len(mpc.forces)), "inside_track": mpc.inside_track}
            ref = mpc.reference
            if ref is not None:
                out["mpc"]["reference"] = {"controller": ref.controller, **ref.params, "seed": ref.seed,
                                           "success": ref.success, "total_cost": ref.total_cost,
                                           "steps": int(len(ref.forces))}
        return out


__all__ = ["CartPoleParams", "CartPoleSession", "identify_key", "mpc_key"]
