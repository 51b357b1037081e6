"""HTTP routes of the cart-pole (``/api/cartpole/*``) and the list of systems (``/api/systems``).

As :mod:`app.api`: routes only translate (the bodies of :mod:`app.schemas_cartpole`, the
scenarios of :mod:`app.scenario`), compute on the bounded pool (503 when full, 504 past the
timeout, a swing-up stopped when its client goes), each request on a simulator of its own. The
cart-pole's model loads on first use (:mod:`app.cartpole_backend`); a server without a usable
one answers 503 with the reason.
"""

from __future__ import annotations

import threading
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.api import COMPUTE_ERRORS, READ_ERRORS, _compute, _ctx, cartpole_predictor
from app.compute import ClientGone
from app.limits import CARTPOLE_LIMITS, CARTPOLE_TRAINING_LIMITS, PARAM_LIMITS, SYSTEM_LABELS, TRAINING_LIMITS
from app.scenario import (
    CARTPOLE_NOMINAL,
    CARTPOLE_UNITS,
    NOMINAL,
    run_cartpole_identify,
    run_cartpole_mpc,
    run_cartpole_reference,
)
from app.schemas import Problem
from app.schemas_cartpole import (
    CartPoleIdentifyRequest,
    CartPoleIdentifyResponse,
    CartPoleMPCRequest,
    CartPoleMPCResponse,
    cartpole_identify_response,
    cartpole_mpc_response,
)

cartpole_router = APIRouter(prefix="/api", tags=["cart-pole"])
CARTPOLE_ERRORS: dict[int | str, dict[str, Any]] = {
    **COMPUTE_ERRORS, 503: {"model": Problem, "description": "the compute queue is full (see Retry-After), or the "
                                                            "server has no usable cart-pole model"}}


@cartpole_router.get("/systems", responses=READ_ERRORS)
async def systems(request: Request) -> list[dict[str, Any]]:
    """The systems a tab's selector offers: name, label, parameters with their nominal values,
    units, allowed and trained ranges, the checkpoint and whether it is loaded."""
    ctx = _ctx(request)
    units = {"g": "m/s²", "m": "kg", "l": "m"}
    rows = [("pendulum", NOMINAL, units, PARAM_LIMITS, TRAINING_LIMITS, ctx.settings.model, True, 0.05),
            ("cartpole", CARTPOLE_NOMINAL, CARTPOLE_UNITS, CARTPOLE_LIMITS, CARTPOLE_TRAINING_LIMITS,
             ctx.settings.cartpole_model, ctx.cartpole.loaded, 0.02)]
    return [{"name": name, "label": SYSTEM_LABELS[name], "dt": dt,
             "params": {k: {"nominal": v, "unit": u[k], "allowed": list(limits[k]), "trained": list(trained[k])}
                        for k, v in nominal.items()},
             "model": None if model is None else str(model), "loaded": bool(loaded)}
            for name, nominal, u, limits, trained, model, loaded, dt in rows]


@cartpole_router.post("/cartpole/identify", response_model=CartPoleIdentifyResponse, responses=CARTPOLE_ERRORS)
async def cartpole_identify(body: CartPoleIdentifyRequest, request: Request) -> Response:
    """Excite the cart-pole for 30 steps (seeded Perlin forces through the track feedback),
    identify, predict the next 30 steps with K posterior samples and compare with the truth."""
    ctx = _ctx(request)
    predictor = await cartpole_predictor(ctx)

    def job(_cancel: threading.Event) -> bytes:
        with ctx.cartpole.sims.borrow() as sim:
            result = run_cartpole_identify(predictor, sim, body.physics(), seed=body.seed, solver=body.solver,
                                           samples=body.samples)
        return cartpole_identify_response(result).model_dump_json().encode()

    return await _compute(request, job, ctx.settings.identify_timeout_s)


@cartpole_router.post("/cartpole/mpc", response_model=CartPoleMPCResponse, responses=CARTPOLE_ERRORS)
async def cartpole_mpc(body: CartPoleMPCRequest, request: Request) -> Response:
    """Swing the cart-pole up from hanging down with the learned latent MPC (50 stages of
    0.04 s), beside the same episode solved with the true dynamics (``reference``): the
    closed loop, every plan, the costs and success by the swing-up rule."""
    ctx = _ctx(request)
    predictor = await cartpole_predictor(ctx)

    def job(cancel: threading.Event) -> bytes:
        with ctx.cartpole.sims.borrow() as sim:
            result = run_cartpole_mpc(predictor, sim, body.physics(), seed=body.seed, steps=body.steps,
                                      should_stop=cancel.is_set)
            if result.cancelled:
                raise ClientGone("stopped")
            if body.reference != "none":
                ref = run_cartpole_reference(sim, body.physics(), seed=body.seed, steps=body.steps,
                                             controller=body.reference, should_stop=cancel.is_set)
                if ref.cancelled:
                    raise ClientGone("stopped")
                result.reference = ref
        return cartpole_mpc_response(result).model_dump_json().encode()

    return await _compute(request, job, ctx.settings.mpc_timeout_s)
