"""The FastAPI application factory: page, API, and (in the lifespan) model, viser and simulators.

``create_app(settings)`` returns an app whose lifespan

1. loads the checkpoint (``vcnode.models.checkpoint.load_checkpoint``) into a ``Predictor``
   (unless one is passed in) and warms it up with one identification;
2. starts the viser server on ``settings.viser_port`` (0: a free port) with the explorer,
   which gives every browser tab its own session, simulator and recording;
3. on shutdown closes every session (flushing its ``.rrd``) and stops viser.

Bad requests are answered 422 with ``{"message": "<field>: <what is wrong>", "detail": [...]}``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.settings import STATIC_DIR, Settings


def _mount_offline_docs(app: FastAPI) -> None:
    """Serve Swagger UI at ``/docs`` from the ``swagger-ui-bundle`` wheel instead of a CDN."""
    import swagger_ui_bundle
    from fastapi.openapi.docs import get_swagger_ui_html

    app.mount("/docs-assets", StaticFiles(directory=swagger_ui_bundle.swagger_ui_path), name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    def docs() -> Response:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=f"{app.title} - API docs",
            swagger_js_url="/docs-assets/swagger-ui-bundle.js",
            swagger_css_url="/docs-assets/swagger-ui.css",
            swagger_favicon_url="/docs-assets/favicon-32x32.png",
        )


@dataclass
class AppContext:
    """Everything the routes need, built in the lifespan (``app.state.ctx``)."""

    settings: Settings
    predictor: Any
    viser: Any
    viser_port: int
    explorer: Any
    api_sim: Any
    api_lock: threading.Lock


def make_sim(system: str) -> Any:
    """A fresh single-instance simulator of the true system."""
    if system != "mujoco-pendulum":
        raise ValueError(f"the explorer simulates 'mujoco-pendulum' only, not {system!r}")
    from vcnode.systems.mujoco_pendulum import MujocoPendulumSim

    return MujocoPendulumSim(mode="compatible")


def _field(loc: tuple[Any, ...]) -> str:
    parts = [str(p) for p in loc if p not in ("body", "query", "path")]
    return ".".join(parts) or "body"


def validation_message(errors: list[dict[str, Any]]) -> str:
    """One readable line per problem: ``g: Input should be less than or equal to 20 (got 50)``."""
    lines = []
    for err in errors:
        where = _field(tuple(err.get("loc", ())))
        got = f" (got {err['input']!r})" if "input" in err and err.get("type") != "missing" and not isinstance(
            err["input"], dict) else ""
        lines.append(f"{where}: {err.get('msg', 'invalid')}{got}")
    return "; ".join(lines)


def _json_safe(value: Any) -> Any:
    """Non-finite floats (a NaN sent by the client) as strings: JSON has no NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


async def _on_validation_error(_: Request, exc: RequestValidationError) -> JSONResponse:
    errors = list(exc.errors())
    return JSONResponse(status_code=422, content={"message": validation_message(errors),
                                                  "detail": _json_safe(jsonable_encoder(errors))})


async def _on_http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
    detail = exc.detail
    body: dict[str, Any] = {"detail": detail}
    if isinstance(detail, str):
        body["message"] = detail
    return JSONResponse(status_code=exc.status_code, content=body, headers=getattr(exc, "headers", None))


async def _on_unexpected(_: Request, exc: Exception) -> JSONResponse:
    return JSONResponse(status_code=500, content={"message": f"internal error: {type(exc).__name__}: {exc}"})


def create_app(
    settings: Settings | None = None,
    predictor: Any | None = None,
    announce: Callable[[str], None] | None = None,
) -> FastAPI:
    """Build the explorer app. ``predictor``: an already loaded ``Predictor`` (else the
    checkpoint at ``settings.model`` is loaded in the lifespan); ``announce(msg)``: where
    to say the URL and shutdown (the CLI prints)."""
    settings = settings or Settings()
    say = announce or (lambda _msg: None)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        import viser

        from app.explorer import Explorer
        from app.ports import reserve_port
        from vcnode.models.checkpoint import load_checkpoint
        from vcnode.models.predictor import Predictor
        from vcnode.scenario import run_identify

        import torch

        torch.set_num_threads(settings.torch_threads)
        pred = predictor if predictor is not None else Predictor(load_checkpoint(settings.model))
        api_sim = make_sim(settings.system)
        run_identify(pred, api_sim, 10.0, 1.0, 1.0, seed=0, samples=4)  # warm-up (first-call overheads)
        requested = settings.viser_port or reserve_port(settings.host, 0)
        server = viser.ViserServer(host=settings.host, port=requested, verbose=False)
        viser_port = int(server.get_port())
        if viser_port != requested:
            say(f"note: viser port {requested} was taken; viser listens on {viser_port} instead")
        if settings.recordings is not None:
            settings.recordings.mkdir(parents=True, exist_ok=True)
        explorer = Explorer(server, pred, lambda: make_sim(settings.system), settings.recordings,
                            model_path=str(settings.model))
        app.state.ctx = AppContext(settings, pred, server, viser_port, explorer, api_sim, threading.Lock())
        say(f"vcnode explorer: http://{settings.host}:{settings.port}/  (viser GUI on port {viser_port}; "
            f"recordings: {settings.recordings or 'off'})")
        try:
            yield
        finally:
            explorer.close()
            server.stop()
            say("explorer: sessions closed, recordings flushed")

    app = FastAPI(
        title="vcnode explorer",
        description="Few-shot system identification with variational controlled neural ODEs: "
                    "identify a pendulum from 30 steps, predict, inspect eigenvalues, swing it up with latent MPC.",
        version="0.1.0",
        lifespan=lifespan,
        docs_url=None,  # served below from local files: no CDN, the page works offline
    )
    app.add_exception_handler(RequestValidationError, _on_validation_error)  # type: ignore[arg-type]
    app.add_exception_handler(StarletteHTTPException, _on_http_error)  # type: ignore[arg-type]
    app.add_exception_handler(Exception, _on_unexpected)

    from app.api import files, router

    app.include_router(router)
    app.include_router(files)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    _mount_offline_docs(app)

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> Response:
        return Response(status_code=204)

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html")

    return app
