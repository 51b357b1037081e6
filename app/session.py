"""Per-browser-tab state of the explorer, safe under viser's callback thread pool.

Decision: **state is per tab**. Every viser client (one browser tab) gets its own
:class:`Session`: its own parameters (g, m, l, seed, solver, samples), its own simulator, its
own results and its own recording. A learner moving a slider in one tab never changes what
another tab shows, and each tab's view is consistent with its own controls. Shared between
tabs (read-only): the :class:`~vcnode.models.predictor.Predictor` (torch inference under
``no_grad`` does not mutate the model, so concurrent calls from several threads are safe).

Concurrency within a tab. viser runs GUI callbacks on a thread pool, so two callbacks of the
same tab can run at once (a slider dragged quickly fires many). Two rules keep them from
racing:

1. Every field of a session is read and written under ``Session._lock`` (a short critical
   section; never held while computing).
2. Computations are *single-flight with latest-wins coalescing*: :meth:`Session.request`
   records the wanted job (replacing any not-yet-started one) and returns at once if a
   computation is running; the thread that is computing picks the newest wanted job when it
   finishes. So at most one computation runs per tab (the simulator is stateful), results
   are shown in order, and a slider swept over 20 values computes the first and the last,
   never a backlog of 18 stale ones. A running MPC episode is cancelled (checked every
   control step) as soon as anything newer is requested.

A swing-up job also solves the same task with the true dynamics (the iLQR reference,
:func:`app.scenario.run_reference`) on a helper thread with its own simulator, in lockstep
with the learned MPC (:class:`app.lockstep.Lockstep`): after MPC step k is streamed (while the
view draws it and waits to keep real time) the reference takes its step k + 1, and the MPC
computes its next step only once that is done, so the two never compete for the GIL; each
streamed step carries the reference up to the same step, the finished result carries it
whole. The reference depends on (g, m, l, seed, excitation, excitation steps) only, so it is
kept for the last few of them (a kept one is carried whole from the first step). The tab's controller is built
and warmed up once, after its first identification (:meth:`Session.controller`), so a swing-up
starts streaming at once.

Results are published by the computing thread through the ``show`` callback given with the
request (the explorer's view update), still inside the single flight, so the GUI of a tab
is only ever written by one thread at a time. With a ``submit`` function (the server's
:meth:`app.compute.ComputePool.submit_tab`), the single flight runs on the shared compute
workers instead of the requesting thread.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from app.limits import check_controls
from app.lockstep import Lockstep
from vcnode.models.predictor import Predictor
from vcnode.mpc.excitation import check_excitation
from app.scenario import (
    DEFAULT_EXCITATION_STEPS,
    NOMINAL,
    SOLVERS,
    IdentifyResult,
    MPCProgress,
    MPCResult,
    PendulumSim,
    ReferenceResult,
    run_identify,
    run_mpc,
    run_reference,
    swing_up_controller,
)

JobKind = Literal["identify", "mpc"]


@dataclass(frozen=True)
class ExplorerParams:
    """What a tab's controls say: g (m/s²), m (kg), l (m), the excitation seed, the solver of
    the prediction, the number of posterior samples, the swing-up's excitation
    (``pump`` or ``perlin``, :mod:`vcnode.mpc.excitation`), the window length N (identify
    from the last N of the window's 30 pairs) and the swing-up's excitation steps K (model-free
    steps before the MPC acts, 1 … 30)."""

    g: float = NOMINAL["g"]
    m: float = NOMINAL["m"]
    l: float = NOMINAL["l"]  # noqa: E741
    seed: int = 0
    solver: str = "exact"
    samples: int = 16
    excitation: str = "pump"
    window_length: int = 30
    excitation_steps: int = DEFAULT_EXCITATION_STEPS

    def __post_init__(self) -> None:
        if isinstance(self.solver, str) and self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; choose one of {', '.join(SOLVERS)}")
        if isinstance(self.excitation, str):
            check_excitation(self.excitation)
        # the API's limits and strict types (app.limits): a tab may send anything over its websocket
        checked = check_controls(dataclasses.asdict(self))
        for name, value in checked.model_dump().items():  # as checked: 4.0 samples become 4
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class _Job:
    kind: JobKind
    params: ExplorerParams
    requested_at: float
    """``time.perf_counter()`` when the control changed (for the latency benchmark)"""
    show: Callable[[Any], None]
    progress: Callable[[Any], None] | None = None
    """for ``mpc``: called with each :class:`app.scenario.MPCProgress` while the loop runs"""


class Cancelled(Exception):
    """A computation was abandoned because something newer was requested."""


#: true-dynamics references kept per session (by g, m, l, seed, excitation, excitation steps)
REFERENCE_CACHE = 8
#: the longest a finished swing-up waits for its reference (s)
REFERENCE_WAIT_S = 120.0


class Session:
    """State of one browser tab (see the module docstring for the threading rules).

    ``recorder``: optional :class:`vcnode.recording.session.SessionRecording` (anything with
    ``log_identify(result)``, ``log_mpc(result)``, ``close()``), called from the computing thread.
    """

    def __init__(self, session_id: str, predictor: Predictor, sim: PendulumSim, recorder: Any | None = None,
                 submit: Callable[[Callable[[], None]], Any] | None = None,
                 reference_sim: PendulumSim | None = None) -> None:
        self.session_id = session_id
        self._submit = submit
        self.created = time.time()
        self._predictor = predictor
        self._sim = sim
        self._reference_sim = reference_sim
        self._references: dict[tuple, ReferenceResult] = {}
        self._reference_lock = threading.Lock()
        self._recorder = recorder
        self._controller: Any = None  # the swing-up controller, built once (see controller())
        self._lock = threading.Lock()
        self._params = ExplorerParams()
        self._wanted: _Job | None = None
        self._busy = False
        self._generation = 0  # bumped by every request; a running MPC stops when it moves on
        self._closed = False
        self.identify_result: IdentifyResult | None = None
        self.mpc_result: MPCResult | None = None
        self.identify_count = 0
        self.mpc_count = 0
        self.last_error: str | None = None
        self._view: dict[str, Any] = {}
        #: seconds from a control change to its result being shown, newest last
        self.latencies: deque[tuple[JobKind, float]] = deque(maxlen=1000)

    # -- parameters ----------------------------------------------------------------------------
    @property
    def params(self) -> ExplorerParams:
        with self._lock:
            return self._params

    def update(self, **changes: Any) -> ExplorerParams:
        """Change some controls (``g=9.0``, ``seed=3``…) and return the new parameters.

        Raises ``ValueError`` (naming the control) for a value outside the API's limits or of
        the wrong type (:mod:`app.limits`); the parameters are then unchanged."""
        with self._lock:
            self._params = dataclasses.replace(self._params, **changes)
            return self._params

    def reset(self) -> ExplorerParams:
        """Back to the nominal pendulum, seed 0 and the default solver and samples."""
        with self._lock:
            self._params = ExplorerParams()
            return self._params

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._busy

    # -- computing -----------------------------------------------------------------------------
    def request(self, kind: JobKind, show: Callable[[Any], None], progress: Callable[[Any], None] | None = None) -> None:
        """Ask for a computation with the current parameters; ``show(result)`` publishes it
        and ``progress(MPCProgress)`` (MPC only, optional) each step while it runs.

        Returns at once when another computation of this tab is running (that thread picks
        up the newest request when done); otherwise computes here, in the caller's thread,
        or hands the computation to ``submit`` if the session has one.
        """
        with self._lock:
            if self._closed:
                return
            self._generation += 1
            self._wanted = _Job(kind, self._params, time.perf_counter(), show, progress)
            if self._busy:
                return
            self._busy = True
        if self._submit is None:
            self._drain()
            return
        try:
            self._submit(self._drain)
        except RuntimeError:  # the pool is shut down: the server is stopping
            with self._lock:
                self._busy = False

    def _drain(self) -> None:
        while True:
            with self._lock:
                job, self._wanted = self._wanted, None
                if job is None or self._closed:
                    self._busy = False
                    return
                generation = self._generation
            try:
                result = self._compute(job, generation)
                # Record before showing: whatever a tab (or /api/sessions) has seen is in the .rrd,
                # even if the server is stopped right after.
                self._record(job.kind, result)
                job.show(result)
                with self._lock:
                    self.latencies.append((job.kind, time.perf_counter() - job.requested_at))
                    self.last_error = None
                if job.kind == "identify":
                    self._prepare_controller()  # once the tab shows its identification: before "Run MPC"
            except Cancelled as exc:
                try:
                    job.show(exc)  # the view says the episode was abandoned
                except Exception:
                    pass
                continue
            except Exception as exc:  # a failed computation must not wedge the tab
                with self._lock:
                    self.last_error = f"{type(exc).__name__}: {exc}"
                try:
                    job.show(exc)
                except Exception:
                    pass

    def _compute(self, job: _Job, generation: int) -> IdentifyResult | MPCResult:
        p = job.params
        if job.kind == "identify":
            result = run_identify(self._predictor, self._sim, p.g, p.m, p.l, seed=p.seed, solver=p.solver,
                                  samples=p.samples, window_length=p.window_length)
            with self._lock:
                self.identify_result = result
                self.identify_count += 1
            return result

        def should_stop() -> bool:
            with self._lock:
                return self._generation != generation or self._closed

        key = (p.g, p.m, p.l, p.seed, p.excitation, p.excitation_steps)
        with self._lock:
            cached = self._references.get(key)

        def solve_reference(report: Callable[[int, Any], None]) -> ReferenceResult:
            with self._reference_lock:  # one run at a time on the reference simulator
                return run_reference(self._reference_sim, p.g, p.m, p.l, seed=p.seed, excitation=p.excitation,
                                     excitation_steps=p.excitation_steps, should_stop=should_stop, on_progress=lambda r: report(len(r.torques), r))

        reference = None if cached is not None else Lockstep(solve_reference, name=f"reference-{self.session_id}")

        def progress(step: MPCProgress) -> None:
            if reference is None:
                step.reference = cached
            else:  # the reference's step k + 1 runs while the view draws step k and keeps to real time
                step.reference = reference.advance(step.k)
                reference.allow(step.k + 1)
            if job.progress is not None:
                job.progress(step)
            if reference is not None:  # and is done before the MPC computes again: never both at once
                reference.advance(step.k + 1)

        try:
            mpc = run_mpc(self._predictor, self._sim, p.g, p.m, p.l, seed=p.seed, should_stop=should_stop,
                          excitation=p.excitation, excitation_steps=p.excitation_steps, on_progress=progress,
                          controller=self.controller())
        except BaseException:
            if reference is not None:
                reference.stop()  # never left waiting for a turn
            raise
        if mpc.cancelled:
            if reference is not None:
                reference.stop()  # it sees the same stop signal and ends
            raise Cancelled
        mpc.reference = cached if reference is None else reference.finish(REFERENCE_WAIT_S)
        if reference is not None and reference.error is not None:
            with self._lock:
                self.last_error = f"reference: {type(reference.error).__name__}: {reference.error}"
        ref = mpc.reference
        if ref is not None and ref.cancelled:
            mpc.reference = None
        elif ref is not None:
            with self._lock:
                self._references[key] = ref
                while len(self._references) > REFERENCE_CACHE:
                    self._references.pop(next(iter(self._references)))
        with self._lock:
            self.mpc_result = mpc
            self.mpc_count += 1
        return mpc

    def controller(self) -> Any:
        """This tab's swing-up controller (:func:`app.scenario.swing_up_controller`), built and
        warmed up on first use; used by one computation at a time (the single flight)."""
        if self._controller is None:
            self._controller = swing_up_controller(self._predictor)
        return self._controller

    def _prepare_controller(self) -> None:
        """Build the controller ahead of the first swing-up; a failure is noted (``last_error``)
        and met again, and shown, when a swing-up is asked for."""
        try:
            self.controller()
        except Exception as exc:
            with self._lock:
                self.last_error = f"controller: {type(exc).__name__}: {exc}"

    def _record(self, kind: JobKind, result: Any) -> None:
        recorder = self._recorder
        if recorder is None:
            return
        try:
            if kind == "identify":
                recorder.log_identify(result)
            else:
                recorder.log_mpc(result)
        except Exception as exc:  # recording is best effort: never break the explorer
            with self._lock:
                self.last_error = f"recording: {exc}"

    def cancel(self) -> None:
        """Drop the wanted computation and stop a running swing-up (checked every control step),
        e.g. when the tab switches to another system; the session stays open."""
        with self._lock:
            self._wanted = None
            self._generation += 1

    def close(self) -> None:
        """Stop accepting work and close (flush) the recording. Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._generation += 1
            recorder, self._recorder = self._recorder, None
        if recorder is not None:
            recorder.close()

    # -- inspection ----------------------------------------------------------------------------
    def note_view(self, **values: Any) -> None:
        """Let the view report what it shows (e.g. the MPC playback step) for :meth:`snapshot`."""
        with self._lock:
            self._view.update(values)

    def snapshot(self) -> dict[str, Any]:
        """JSON-safe summary for ``GET /api/sessions`` (what this tab currently shows)."""
        with self._lock:
            params, ident, mpc = self._params, self.identify_result, self.mpc_result
            out: dict[str, Any] = {
                "id": self.session_id,
                "params": dataclasses.asdict(params),
                "busy": self._busy,
                "identify_count": self.identify_count,
                "mpc_count": self.mpc_count,
                "last_error": self.last_error,
                "last_latency_ms": (self.latencies[-1][1] * 1000.0) if self.latencies else None,
                "view": dict(self._view),
            }
        if ident is not None:
            out["identify"] = {
                "g": ident.g, "m": ident.m, "l": ident.l, "seed": ident.seed, "solver": ident.solver,
                "samples": ident.samples, "window_length": ident.window_length,
                "posterior_width": _finite(ident.posterior_width),
                "eigenvalue_spread": _finite(ident.eigenvalue_spread),
                "eigenvalues": [[float(z.real), float(z.imag)] for z in ident.eigenvalues],
                "pred_theta": [float(v) for v in ident.pred_theta],
                "identified_frequency": ident.identified_frequency,
                "true_frequency": ident.true_frequency,
                "rmse_theta": ident.rmse_theta,
                "timings_ms": dict(ident.timings),
            }
        if mpc is not None:
            out["mpc"] = {"g": mpc.g, "m": mpc.m, "l": mpc.l, "success": mpc.success,
                          "total_cost": mpc.total_cost, "steps": int(len(mpc.torques)),
                          "excitation": mpc.excitation, "excitation_steps": int(mpc.excitation_steps),
                          "posterior_width": [_finite(v) for v in mpc.posterior_width],
                          "posterior_window": [int(v) for v in mpc.posterior_window]}
            ref = mpc.reference
            if ref is not None:
                out["mpc"]["reference"] = {"controller": ref.controller, "g": ref.g, "m": ref.m, "l": ref.l,
                                           "seed": ref.seed, "excitation": ref.excitation,
                                           "excitation_steps": int(ref.excitation_steps), "success": ref.success,
                                           "total_cost": ref.total_cost, "steps": int(len(ref.torques))}
        return out


def _finite(value: float) -> float | None:
    """``value`` as a float, None if it is not finite (JSON has no NaN)."""
    return float(value) if np.isfinite(value) else None


def latency_summary(latencies: list[float]) -> dict[str, float]:
    """Median and p95 (ms) of latencies given in seconds."""
    arr = np.asarray(latencies, dtype=np.float64) * 1000.0
    if arr.size == 0:
        return {"n": 0, "median_ms": float("nan"), "p95_ms": float("nan")}
    return {"n": int(arr.size), "median_ms": float(np.median(arr)), "p95_ms": float(np.percentile(arr, 95))}
