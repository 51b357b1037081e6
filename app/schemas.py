"""Request and response bodies of the explorer API (pydantic).

The request fields are the types of :mod:`app.limits` (the one definition of the limits,
shared with a browser tab's controls): strict, bounded, finite. Parameters may go beyond the
training range (0.4–1.6 × nominal) up to :data:`PARAM_LIMITS` (0.2–2 × nominal); responses
say which are out of distribution.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from app.limits import (  # noqa: F401  (re-exported: the names the app used before app.limits)
    EXPLORER_RANGE,
    MAX_SAMPLES,
    MAX_SEED,
    PARAM_LIMITS,
    TRAINING_LIMITS,
    Excitation,
    ExcitationSteps,
    Gravity,
    Length,
    Mass,
    MPCSteps,
    Samples,
    Seed,
    Solver,
    WindowLength,
)
from app.scenario import DEFAULT_EXCITATION_STEPS, IdentifyResult, MPCResult


class PendulumParams(BaseModel):
    """The pendulum instance and the seed of its excitation."""

    model_config = ConfigDict(extra="forbid", strict=True)

    g: Gravity
    m: Mass
    l: Length  # noqa: E741
    seed: Seed = 0


class IdentifyRequest(PendulumParams):
    """``POST /api/identify``."""

    solver: Solver = Field("exact", description="ODE solver of the prediction")
    samples: Samples = 16
    window_length: WindowLength = 30


class MPCRequest(PendulumParams):
    """``POST /api/mpc``: a swing-up from hanging down at rest."""

    steps: MPCSteps = 200
    excitation: Excitation = Field(
        "pump", description="the first excitation_steps: energy pumping (model-free) or Perlin torques drawn from seed")
    excitation_steps: ExcitationSteps = DEFAULT_EXCITATION_STEPS


class Problem(BaseModel):
    """The body of every error answer (4xx, 5xx): one readable ``message``; ``detail`` is
    the list of validation errors (422) or the message again."""

    message: str
    detail: Any = None


class Complex(BaseModel):
    re: float | None
    im: float | None


def _complex(values: np.ndarray) -> list[Complex]:
    return [Complex(re=_num(float(z.real)), im=_num(float(z.imag))) for z in np.asarray(values).reshape(-1)]


def _list(a: np.ndarray) -> Any:
    """Nested lists of floats, non-finite values (a diverging prediction, plan steps that do
    not exist) as None: JSON has no NaN."""
    arr = np.asarray(a, dtype=np.float64)
    return np.where(np.isfinite(arr), arr, None).tolist()


def _num(v: float | None) -> float | None:
    return None if v is None or not np.isfinite(v) else float(v)


class Window(BaseModel):
    t: list[float | None] = Field(description="s, window steps at -30·dt … -dt")
    theta: list[float | None] = Field(description="rad, continuous")
    theta_dot: list[float | None] = Field(description="rad/s")
    u: list[float | None] = Field(description="N·m, applied at each window state")
    obs: list[list[float | None]] = Field(description="(30, 3) as (cos θ, sin θ, θ̇)")


class Prediction(BaseModel):
    t: list[float | None] = Field(description="s, dt … 30·dt after x0")
    u: list[float | None] = Field(description="N·m, the future controls (u[0] applied at x0)")
    mean: list[list[float | None]] = Field(description="(30, 3) predicted observations, posterior-mean embedding")
    samples: list[list[list[float | None]]] = Field(description="(K, 30, 3) predicted observations per posterior draw")
    theta_mean: list[float | None] = Field(description="rad, continuous with the window")
    theta_lo: list[float | None] = Field(description="rad, min over samples (the mean if K = 0)")
    theta_hi: list[float | None] = Field(description="rad, max over samples")


class Truth(BaseModel):
    obs: list[list[float | None]]
    theta: list[float | None]
    theta_dot: list[float | None]


class Eigenvalues(BaseModel):
    mean: list[Complex] = Field(description="eigenvalues of A_d for the posterior mean, |λ| descending")
    samples: list[list[Complex]] = Field(description="(K, nz) eigenvalues per posterior draw")
    dominant: Complex | None = Field(description="λ* of the dominant oscillatory mode (Im ≥ 0)")
    mode_amplitude: list[float | None] = Field(description="RMS (cos θ, sin θ) displacement each mode produces")


class Posterior(BaseModel):
    window_length: int = Field(description="N: identified from the last N of the window's 30 pairs")
    d_std: list[float | None] = Field(description="(E,) posterior std of the embedding d")
    width: float | None = Field(description="mean of d_std (vcnode.models.posterior_width.posterior_width)")
    eigenvalue_spread: float | None = Field(
        description="RMS distance of the samples' eigenvalues from the mean's nearest one (null for K = 0)")


class Frequency(BaseModel):
    identified_rad_s: float | None = Field(description="|arg λ*| / dt; null if every eigenvalue is real")
    true_rad_s: float = Field(description="sqrt(3 g / (2 l))")
    definition: str


class IdentifyResponse(BaseModel):
    g: float
    m: float
    l: float  # noqa: E741
    seed: int
    solver: str
    samples: int
    dt: float
    in_distribution: dict[str, bool]
    start_state: list[float]
    x0: list[float]
    window: Window
    prediction: Prediction
    truth: Truth
    eigenvalues: Eigenvalues
    posterior: Posterior
    frequency: Frequency
    rmse_theta: float | None = Field(description="rad (null if the prediction diverged)")
    timings_ms: dict[str, float]


FREQUENCY_DEFINITION = (
    "|arg λ*|/dt for the oscillatory eigenvalue λ* of A_d whose mode has the largest RMS (cos θ, sin θ) "
    "displacement over the encoded inference window (see app.scenario.dominant_frequency)"
)


def identify_response(r: IdentifyResult) -> IdentifyResponse:
    """Plain JSON of an :class:`IdentifyResult`."""
    samples = r.pred_theta_samples
    theta_mean = r.pred_theta
    lo = samples.min(axis=0) if len(samples) else theta_mean
    hi = samples.max(axis=0) if len(samples) else theta_mean
    dt = r.dt
    lam = r.dominant_eigenvalue
    return IdentifyResponse(
        g=r.g, m=r.m, l=r.l, seed=r.seed, solver=r.solver, samples=r.samples, dt=dt,
        in_distribution=r.in_distribution, start_state=_list(r.start_state), x0=_list(r.x0),
        window=Window(t=_list((np.arange(30) - 30) * dt), theta=_list(r.window_state[:, 0]),
                      theta_dot=_list(r.window_state[:, 1]), u=_list(r.window_u[:, 0]), obs=_list(r.window_obs)),
        prediction=Prediction(t=_list((np.arange(30) + 1) * dt), u=_list(r.u_future[:, 0]), mean=_list(r.pred_mean),
                              samples=_list(r.pred_samples), theta_mean=_list(theta_mean), theta_lo=_list(lo),
                              theta_hi=_list(hi)),
        truth=Truth(obs=_list(r.truth_obs), theta=_list(r.truth_state[:, 0]), theta_dot=_list(r.truth_state[:, 1])),
        eigenvalues=Eigenvalues(mean=_complex(r.eigenvalues),
                                samples=[_complex(row) for row in r.eigenvalue_samples],
                                dominant=None if lam is None else Complex(re=_num(lam.real), im=_num(lam.imag)),
                                mode_amplitude=_list(r.mode_amplitude)),
        posterior=Posterior(window_length=r.window_length, d_std=_list(r.d_std), width=_num(r.posterior_width),
                            eigenvalue_spread=_num(r.eigenvalue_spread)),
        frequency=Frequency(identified_rad_s=_num(r.identified_frequency), true_rad_s=r.true_frequency,
                            definition=FREQUENCY_DEFINITION),
        rmse_theta=_num(r.rmse_theta), timings_ms=dict(r.timings),
    )


class MPCResponse(BaseModel):
    g: float
    m: float
    l: float  # noqa: E741
    seed: int
    dt: float
    horizon: int
    excitation: str
    excitation_steps: int = Field(description="K: model-free steps before the MPC acted (its first plan is at step K)")
    in_distribution: dict[str, bool]
    states: list[list[float | None]] = Field(description="(T+1, 2) closed-loop (θ rad, θ̇ rad/s), start first")
    torques: list[float | None] = Field(description="(T,) applied torque, N·m")
    costs: list[float | None] = Field(description="(T,) stage cost θ² + 0.1 θ̇² + 0.001 u² (θ wrapped)")
    running_cost: list[float | None] = Field(description="(T,) cumulative cost")
    total_cost: float | None
    plans_theta: list[list[float | None]] = Field(description="(T, H+1) planned θ (rad) from each step's state")
    plans_torque: list[list[float | None]] = Field(description="(T, H) planned torques, N·m")
    success: bool
    success_rule: str
    used_safe_action: list[bool]
    solve_time_ms: list[float | None] = Field(description="identify + QP per controlled step (null: excitation)")
    posterior_width: list[float | None] = Field(
        description="(T,) mean posterior std of d of the identification behind each step (excitation: of the steps "
                    "so far; null at step 0)")
    posterior_window: list[int] = Field(description="(T,) observed pairs that identification read")
    timings_ms: dict[str, float | None]


def mpc_response(r: MPCResult) -> MPCResponse:
    """Plain JSON of an :class:`MPCResult`."""
    return MPCResponse(
        g=r.g, m=r.m, l=r.l, seed=r.seed, dt=r.dt, horizon=r.horizon, excitation=r.excitation,
        excitation_steps=int(r.excitation_steps), in_distribution=r.in_distribution, states=_list(r.states), torques=_list(r.torques[:, 0]), costs=_list(r.costs),
        running_cost=_list(np.cumsum(r.costs)), total_cost=_num(r.total_cost), plans_theta=_list(r.plans_theta),
        plans_torque=_list(r.plans_torque.reshape(len(r.plans_torque), -1)), success=r.success,
        success_rule=r.success_rule, used_safe_action=[bool(v) for v in r.used_safe_action],
        solve_time_ms=_list(np.asarray(r.solve_times) * 1000.0), posterior_width=_list(r.posterior_width),
        posterior_window=[int(v) for v in r.posterior_window],
        timings_ms={k: _num(v) for k, v in r.timings.items()},
    )


class ComputeStats(BaseModel):
    """The compute pool now (:mod:`app.compute`): its size and what it refused."""

    workers: int
    queue: int = Field(description="API computations that may wait for a worker")
    in_flight: int = Field(description="API computations running or waiting now")
    rejected: int = Field(description="answered 503 because the queue was full (since start)")
    timed_out: int = Field(description="answered 504 (since start)")
    abandoned: int = Field(description="dropped because the client disconnected (since start)")


class Health(BaseModel):
    status: Literal["ok"]
    model: str
    viser_port: int
    sessions: int
    recordings: bool
    compute: ComputeStats


class RecordingList(BaseModel):
    enabled: bool
    folder: str | None
    recordings: list[dict[str, Any]]
