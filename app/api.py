"""HTTP routes: ``/api/*`` (JSON, documented at ``/docs``) and ``/recordings/<file>``.

Routes only translate: they validate the body (pydantic; a bad body is answered 422 by the
handler in :mod:`app.main`, with a message naming the field), call :mod:`vcnode.scenario`
and convert the result (:mod:`app.schemas`). The API has its own simulator, guarded by a
lock (browser tabs have theirs, see :mod:`app.session`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse

from app.recorder import list_recordings
from app.schemas import (
    Health,
    IdentifyRequest,
    IdentifyResponse,
    MPCRequest,
    MPCResponse,
    RecordingList,
    identify_response,
    mpc_response,
)
from vcnode.scenario import run_identify, run_mpc

router = APIRouter(prefix="/api", tags=["explorer"])
files = APIRouter(tags=["recordings"])


def _ctx(request: Request) -> Any:
    return request.app.state.ctx


@router.get("/health", response_model=Health)
def health(request: Request) -> Health:
    """Liveness, the viser port the page embeds and the number of open tabs."""
    ctx = _ctx(request)
    return Health(status="ok", model=str(ctx.settings.model), viser_port=ctx.viser_port,
                  sessions=len(ctx.explorer.sessions()), recordings=ctx.settings.recordings is not None)


@router.get("/model")
def model_card(request: Request) -> dict[str, Any]:
    """The model card: architecture summary, training system and the saved card."""
    ctx = _ctx(request)
    loaded = ctx.predictor.loaded
    cfg = loaded.config.get("model_config", {})
    card = loaded.card
    return {
        "model": loaded.kind,
        "path": str(ctx.settings.model),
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


def _training_summary(card: dict[str, Any]) -> str | None:
    """``"15859 steps, 38 min"`` from the card's ``training`` block, if it has one."""
    training = card.get("training")
    if not isinstance(training, dict):
        return card.get("created") or card.get("time")
    steps, seconds = training.get("steps"), training.get("time_s")
    parts = [f"{steps} steps" if steps is not None else None,
             f"{float(seconds) / 60:.0f} min" if isinstance(seconds, (int, float)) else None]
    return ", ".join(p for p in parts if p) or None


@router.post("/identify", response_model=IdentifyResponse)
def identify(body: IdentifyRequest, request: Request) -> IdentifyResponse:
    """Excite the pendulum for 30 steps (seeded Perlin torques), identify, predict the next
    30 steps under fresh seeded torques with K posterior samples, and compare with the truth."""
    ctx = _ctx(request)
    with ctx.api_lock:
        try:
            result = run_identify(ctx.predictor, ctx.api_sim, body.g, body.m, body.l, seed=body.seed,
                                  solver=body.solver, samples=body.samples)
        except ValueError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None
    return identify_response(result)


@router.post("/mpc", response_model=MPCResponse)
def mpc(body: MPCRequest, request: Request) -> MPCResponse:
    """Swing the pendulum up from hanging down with the latent MPC (24-step plans): the
    closed-loop trajectory, every plan, the running cost and success by the strict rule."""
    ctx = _ctx(request)
    with ctx.api_lock:
        try:
            result = run_mpc(ctx.predictor, ctx.api_sim, body.g, body.m, body.l, seed=body.seed, steps=body.steps,
                             excitation=body.excitation)
        except ValueError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None
    return mpc_response(result)


@router.get("/sessions")
def sessions(request: Request) -> list[dict[str, Any]]:
    """What every open browser tab currently shows (parameters, eigenvalues, prediction):
    for debugging and the browser test."""
    return [s.snapshot() for s in _ctx(request).explorer.sessions()]


@router.get("/recordings", response_model=RecordingList)
def recordings(request: Request) -> RecordingList:
    """The Rerun recordings on disk (one per browser tab), newest first."""
    ctx = _ctx(request)
    folder: Path | None = ctx.settings.recordings
    return RecordingList(enabled=folder is not None, folder=None if folder is None else str(folder),
                         recordings=list_recordings(folder, ctx.explorer.active_recordings()))


@files.get("/recordings/{name}", response_class=FileResponse)
def download_recording(name: str, request: Request) -> FileResponse:
    """Download one ``.rrd`` file by name (only files of the recordings folder)."""
    folder: Path | None = _ctx(request).settings.recordings
    if folder is None:
        raise HTTPException(status_code=404, detail="recording is off on this server")
    if Path(name).name != name or not name.endswith(".rrd"):
        raise HTTPException(status_code=404, detail=f"no recording named {name!r}")
    path = folder / name
    if not path.is_file():
        raise HTTPException(status_code=404, detail=f"no recording named {name!r}")
    return FileResponse(path, media_type="application/octet-stream", filename=name)
