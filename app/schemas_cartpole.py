"""Request and response bodies of the cart-pole's API (``/api/cartpole/*``, pydantic).

The request fields are the types of :mod:`app.limits` (strict, bounded, finite), the same
limits a tab's cart-pole sliders have: each parameter 0.2–2 × nominal (nominal = Gymnasium's
CartPole-v1: g 9.8 m/s², m_cart 1 kg, m_pole 0.1 kg, l 0.5 m, the pole's half-length), trained
on 0.4–1.6 ×; responses say which are out of distribution.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from app.limits import CartGravity, CartMass, CartPoleSteps, PoleHalfLength, PoleMass, Samples, Seed, Solver
from app.scenario import CartPoleIdentifyResult, CartPoleMPCResult
from app.schemas import Complex, _complex, _list, _num


class CartPoleBody(BaseModel):
    """The cart-pole instance and the seed of its excitation."""

    model_config = ConfigDict(extra="forbid", strict=True)

    g: CartGravity
    m_cart: CartMass
    m_pole: PoleMass
    l: PoleHalfLength  # noqa: E741
    seed: Seed = 0

    def physics(self) -> dict[str, float]:
        return {"g": self.g, "m_cart": self.m_cart, "m_pole": self.m_pole, "l": self.l}


class CartPoleIdentifyRequest(CartPoleBody):
    """``POST /api/cartpole/identify``."""

    solver: Solver = Field("exact", description="ODE solver of the prediction")
    samples: Samples = 16


class CartPoleMPCRequest(CartPoleBody):
    """``POST /api/cartpole/mpc``: a swing-up from hanging down at the track's centre."""

    steps: CartPoleSteps = 500
    reference: Literal["energy_lqr", "ilqr", "none"] = Field(
        "energy_lqr", description="the true-dynamics reference run on the same episode (ilqr: about 30 ms a step)")


class CartPoleWindow(BaseModel):
    t: list[float | None] = Field(description="s, window steps at -30·dt … -dt")
    x: list[float | None] = Field(description="m, the cart")
    theta: list[float | None] = Field(description="rad from upright, continuous")
    u: list[float | None] = Field(description="N, the force applied at each window state")
    obs: list[list[float | None]] = Field(description="(30, 5) as (x, ẋ, cos θ, sin θ, θ̇)")


class CartPolePrediction(BaseModel):
    t: list[float | None] = Field(description="s, dt … 30·dt after x0")
    u: list[float | None] = Field(description="N, the forces applied from x0 (u[0] at x0)")
    mean: list[list[float | None]] = Field(description="(30, 5) predicted observations, posterior-mean embedding")
    samples: list[list[list[float | None]]] = Field(description="(K, 30, 5) per posterior draw")
    x_mean: list[float | None] = Field(description="m")
    theta_mean: list[float | None] = Field(description="rad, continuous with the window")


class CartPoleTruth(BaseModel):
    obs: list[list[float | None]]
    x: list[float | None]
    theta: list[float | None]


class CartPoleEigenvalues(BaseModel):
    mean: list[Complex] = Field(description="eigenvalues of A_d for the posterior mean, |λ| descending")
    samples: list[list[Complex]] = Field(description="(K, nz) eigenvalues per posterior draw")
    pole_frequency_rad_s: float = Field(description="ω₀ = √(g / (l (4/3 − m_pole/(m_cart + m_pole)))): "
                                                    "true pairs exp(±iω₀dt) hanging down, exp(±ω₀dt) upright")


class CartPoleIdentifyResponse(BaseModel):
    system: Literal["cartpole"] = "cartpole"
    params: dict[str, float]
    seed: int
    solver: str
    samples: int
    dt: float
    in_distribution: dict[str, bool]
    start_state: list[float]
    x0: list[float]
    window: CartPoleWindow
    prediction: CartPolePrediction
    truth: CartPoleTruth
    eigenvalues: CartPoleEigenvalues
    rmse_x: float | None = Field(description="m (null if the prediction diverged)")
    rmse_theta: float | None = Field(description="rad, wrapped")
    timings_ms: dict[str, float]


def cartpole_identify_response(r: CartPoleIdentifyResult) -> CartPoleIdentifyResponse:
    """Plain JSON of a :class:`~app.scenario.CartPoleIdentifyResult`."""
    dt = r.dt
    return CartPoleIdentifyResponse(
        params=dict(r.params), seed=r.seed, solver=r.solver, samples=r.samples, dt=dt,
        in_distribution=r.in_distribution, start_state=_list(r.start_state), x0=_list(r.x0),
        window=CartPoleWindow(t=_list((np.arange(30) - 30) * dt), x=_list(r.window_state[:, 0]),
                              theta=_list(r.window_state[:, 2]), u=_list(r.window_u[:, 0]), obs=_list(r.window_obs)),
        prediction=CartPolePrediction(t=_list((np.arange(30) + 1) * dt), u=_list(r.u_future[:, 0]),
                                      mean=_list(r.pred_mean), samples=_list(r.pred_samples),
                                      x_mean=_list(r.pred_mean[:, 0]), theta_mean=_list(r.pred_theta)),
        truth=CartPoleTruth(obs=_list(r.truth_obs), x=_list(r.truth_state[:, 0]), theta=_list(r.truth_state[:, 2])),
        eigenvalues=CartPoleEigenvalues(mean=_complex(r.eigenvalues),
                                        samples=[_complex(row) for row in r.eigenvalue_samples],
                                        pole_frequency_rad_s=r.pole_frequency),
        rmse_x=_num(r.rmse_x), rmse_theta=_num(r.rmse_theta), timings_ms=dict(r.timings),
    )


class CartPoleReferenceBody(BaseModel):
    controller: str
    states: list[list[float | None]] = Field(description="(T+1, 4) (x, ẋ, θ, θ̇)")
    forces: list[float | None]
    costs: list[float | None]
    total_cost: float | None
    success: bool


class CartPoleMPCResponse(BaseModel):
    system: Literal["cartpole"] = "cartpole"
    params: dict[str, float]
    seed: int
    dt: float
    horizon: int = Field(description="planning stages")
    plan_dt: float = Field(description="s per planning stage")
    in_distribution: dict[str, bool]
    states: list[list[float | None]] = Field(description="(T+1, 4) closed-loop (x m, ẋ m/s, θ rad, θ̇ rad/s)")
    forces: list[float | None] = Field(description="(T,) applied force, N")
    costs: list[float | None] = Field(description="(T,) wrap(θ)² + 0.1 x² + 0.01 θ̇² + 0.001 F² before each step")
    running_cost: list[float | None]
    total_cost: float | None
    plans_x: list[list[float | None]] = Field(description="(T, H+1) planned x (m) from each step's state")
    plans_theta: list[list[float | None]] = Field(description="(T, H+1) planned θ (rad)")
    plans_force: list[list[float | None]] = Field(description="(T, H) planned forces per stage, N")
    success: bool
    balance: bool
    inside_track: bool
    up_s: float | None
    success_rule: str
    used_safe_action: list[bool]
    solve_time_ms: list[float | None] = Field(description="identify + plan per controlled step (null: excitation)")
    timings_ms: dict[str, float | None]
    reference: CartPoleReferenceBody | None


def cartpole_mpc_response(r: CartPoleMPCResult) -> CartPoleMPCResponse:
    """Plain JSON of a :class:`~app.scenario.CartPoleMPCResult`."""
    ref = r.reference
    reference = None if ref is None else CartPoleReferenceBody(
        controller=ref.controller, states=_list(ref.states), forces=_list(ref.forces[:, 0]), costs=_list(ref.costs),
        total_cost=_num(ref.total_cost), success=ref.success)
    return CartPoleMPCResponse(
        params=dict(r.params), seed=r.seed, dt=r.dt, horizon=r.horizon, plan_dt=r.plan_dt,
        in_distribution=r.in_distribution, states=_list(r.states), forces=_list(r.forces[:, 0]), costs=_list(r.costs),
        running_cost=_list(np.cumsum(r.costs)), total_cost=_num(r.total_cost), plans_x=_list(r.plans_x),
        plans_theta=_list(r.plans_theta), plans_force=_list(r.plans_force.reshape(len(r.plans_force), -1)),
        success=r.success, balance=r.balance, inside_track=r.inside_track, up_s=_num(r.up_s),
        success_rule=r.success_rule, used_safe_action=[bool(v) for v in r.used_safe_action],
        solve_time_ms=_list(np.asarray(r.solve_times) * 1000.0), timings_ms={k: _num(v) for k, v in r.timings.items()},
        reference=reference,
    )
