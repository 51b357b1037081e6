"""HTTP routes: ``/api/*`` (JSON, documented at ``/docs``) and ``/recordings/<file>``.

Routes only translate: they validate the body (pydantic, the types of :mod:`app.limits`; a
bad body is answered 422 by the handler in :mod:`app.main`, with a message naming the
field), call :mod:`app.scenario` and convert the result (:mod:`app.schemas`). Compute runs
on the bounded pool of :mod:`app.compute`, never on the event loop: ``/api/health`` and the
page answer at once while it works. Each request borrows its own simulator; the JSON of the
result is made on the worker too. A full queue is answered 503 with ``Retry-After``, a
request past its timeout 504 (a swing-up is stopped), and work whose client has gone is
dropped.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse, Response

from app.compute import Busy, ClientGone
from app.recorder import list_recordings, recording_file
from app.schemas import (
    ComputeStats,
    Health,
    IdentifyRequest,
    IdentifyResponse,
    MPCRequest,
    MPCResponse,
    Problem,
    RecordingList,
    identify_response,
    mpc_response,
)
from app.limits import SystemName
from app.scenario import run_identify, run_mpc

router = APIRouter(prefix="/api", tags=["explorer"])
files = APIRouter(tags=["recordings"])

#: the error answers of a computing route, as documented in the OpenAPI schema
COMPUTE_ERRORS: dict[int | str, dict[str, Any]] = {
    400: {"model": Problem, "description": "a body that is not UTF-8 JSON, or a bad Content-Length"},
    403: {"model": Problem, "description": "a foreign Host or Origin"},
    413: {"model": Problem, "description": "the body is larger than max_body_bytes"},
    422: {"model": Problem, "description": "a bad body: message names the field"},
    503: {"model": Problem, "description": "the compute queue is full (see Retry-After)"},
    504: {"model": Problem, "description": "no result within the request's timeout"},
}
READ_ERRORS: dict[int | str, dict[str, Any]] = {403: COMPUTE_ERRORS[403]}


def _ctx(request: Request) -> Any:
    return request.app.state.ctx


async def _compute(request: Request, job: Callable[[threading.Event], bytes], timeout_s: float) -> Response:
    """Run ``job`` on the pool and answer its JSON (see the module docstring for the errors)."""
    try:
        body = await _ctx(request).pool.run(job, timeout_s, client_gone=request.is_disconnected)
    except Busy as exc:
        raise HTTPException(status_code=503, detail=str(exc), headers={"Retry-After": str(exc.retry_after_s)}) from None
    except TimeoutError:
        raise HTTPException(status_code=504, detail=f"no result within {timeout_s:g} s (the server is loaded; "
                                                    "try again later)") from None
    except ClientGone:  # nobody reads this answer
        raise HTTPException(status_code=503, detail="the client disconnected") from None
    except ValueError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    return Response(content=body, media_type="application/json")


@router.get("/health", response_model=Health, responses=READ_ERRORS)
async def health(request: Request) -> Health:
    """Liveness, the viser port the page embeds and the number of open tabs (never waits on compute)."""
    ctx = _ctx(request)
    pool = ctx.pool
    compute = ComputeStats(workers=pool.workers, queue=pool.queue, in_flight=pool.in_flight, rejected=pool.rejected,
                           timed_out=pool.timed_out, abandoned=pool.abandoned)
    return Health(status="ok", model=str(ctx.settings.model), viser_port=ctx.viser_port,
                  sessions=len(ctx.explorer.sessions()), recordings=ctx.settings.recordings is not None,
                  compute=compute)


@router.get("/model", responses={**READ_ERRORS, 422: COMPUTE_ERRORS[422],
                                   503: {"model": Problem, "description": "the system's model cannot be loaded"}})
async def model_card(request: Request, system: SystemName = "pendulum") -> dict[str, Any]:
    """The model card of ``system`` (the pendulum's by default; the cart-pole's is loaded on
    first use): architecture summary, training system and the saved card."""
    ctx = _ctx(request)
    if system == "pendulum":
        predictor, path = ctx.predictor, ctx.settings.model
    else:
        predictor, path = await cartpole_predictor(ctx), ctx.settings.cartpole_model
    loaded = predictor.loaded
    cfg = loaded.config.get("model_config", {})
    card = loaded.card
    return {
        "model": loaded.kind,
        "path": str(path),
        "system": loaded.system,
        "dt": loaded.dt,
        "latent_dim": cfg.get("latent_dim"),
        "embed_dim": cfg.get("embed_dim"),
        "context_len": cfg.get("context_len"),
        "horizon": cfg.get("horizon"),
        "trained": _training_summary(card),
        "val_rmse": (card.get("metrics") or {}).get("val_rmse"),
        "model_config": cfg,
        "card": card,
    }


async def cartpole_predictor(ctx: Any) -> Any:
    """The cart-pole's model (loaded off the event loop on first use); 503 when it cannot be."""
    import asyncio

    from app.cartpole_backend import CartPoleUnavailable

    try:
        return await asyncio.to_thread(ctx.cartpole.predictor)
    except CartPoleUnavailable as exc:
        raise HTTPException(status_code=503, detail=str(exc)) from None


def _training_summary(card: dict[str, Any]) -> str | None:
    """``"15859 steps, 38 min"`` from the card's ``training`` block, if it has one."""
    training = card.get("training")
    if not isinstance(training, dict):
        return card.get("created") or card.get("time")
    steps, seconds = training.get("steps"), training.get("time_s")
    parts = [f"{steps} steps" if steps is not None else None,
             f"{float(seconds) / 60:.0f} min" if isinstance(seconds, (int, float)) else None]
    return ", ".join(p for p in parts if p) or None


@router.post("/identify", response_model=IdentifyResponse, responses=COMPUTE_ERRORS)
async def identify(body: IdentifyRequest, request: Request) -> Response:
    """Excite the pendulum for 30 steps (seeded Perlin torques), identify from the last
    ``window_length`` of them, predict the next 30 steps under fresh seeded torques with K
    posterior samples, and compare with the truth."""
    ctx = _ctx(request)

    def job(_cancel: threading.Event) -> bytes:
        with ctx.sims.borrow() as sim:
            result = run_identify(ctx.predictor, sim, body.g, body.m, body.l, seed=body.seed,
                                  solver=body.solver, samples=body.samples, window_length=body.window_length)
        return identify_response(result).model_dump_json().encode()

    return await _compute(request, job, ctx.settings.identify_timeout_s)


@router.post("/mpc", response_model=MPCResponse, responses=COMPUTE_ERRORS)
async def mpc(body: MPCRequest, request: Request) -> Response:
    """Swing the pendulum up from hanging down with the latent MPC (24-step plans) after
    ``excitation_steps`` of model-free excitation (below 30 it identifies from the window it has,
    which grows; a model that reads only whole windows answers 422 for K < 30): the closed-loop
    trajectory, every plan, the running cost and success by the strict rule."""
    ctx = _ctx(request)

    def job(cancel: threading.Event) -> bytes:
        with ctx.sims.borrow() as sim:
            result = run_mpc(ctx.predictor, sim, body.g, body.m, body.l, seed=body.seed, steps=body.steps,
                             excitation=body.excitation, excitation_steps=body.excitation_steps,
                             should_stop=cancel.is_set)
        if result.cancelled:
            raise ClientGone("stopped")
        return mpc_response(result).model_dump_json().encode()

    return await _compute(request, job, ctx.settings.mpc_timeout_s)


@router.get("/sessions", responses=READ_ERRORS)
async def sessions(request: Request) -> list[dict[str, Any]]:
    """What every open browser tab currently shows (parameters, eigenvalues, prediction; the
    shown ``system`` and, once shown, the ``cartpole``'s): for debugging and the browser tests."""
    return _ctx(request).explorer.snapshots()


@router.get("/recordings", response_model=RecordingList, responses=READ_ERRORS)
def recordings(request: Request) -> RecordingList:
    """The Rerun recordings on disk (one per browser tab), newest first."""
    ctx = _ctx(request)
    folder: Path | None = ctx.settings.recordings
    return RecordingList(enabled=folder is not None, folder=None if folder is None else str(folder),
                         recordings=list_recordings(folder, ctx.explorer.active_recordings()))


@files.get("/recordings/{name}", response_class=FileResponse,
           responses={**READ_ERRORS, 404: {"model": Problem, "description": "no such recording"}})
def download_recording(name: str, request: Request) -> FileResponse:
    """Download one ``.rrd`` file by name (only regular files of the recordings folder; a
    symbolic link is never followed)."""
    folder: Path | None = _ctx(request).settings.recordings
    if folder is None:
        raise HTTPException(status_code=404, detail="recording is off on this server")
    path = recording_file(folder, name)
    if path is None:
        raise HTTPException(status_code=404, detail=f"no recording named {name[:80]!r}")
    return FileResponse(path, media_type="application/octet-stream", filename=name)
