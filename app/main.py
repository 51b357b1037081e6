"""The FastAPI application factory: page, API, and (in the lifespan) model, viser and simulators.

``create_app(settings)`` returns an app whose lifespan

1. loads the checkpoint (``vcnode.models.checkpoint.load_checkpoint``) into a ``Predictor``
   (unless one is passed in), checks that it models a pendulum, and warms it up with one
   identification; the cart-pole's model (``settings.cartpole_model``) is loaded when a tab or
   ``/api/cartpole/*`` first needs it (:mod:`app.cartpole_backend`);
2. repairs the recordings a killed server left unfinished (and says which);
3. starts the compute pool (:mod:`app.compute`) and the viser server on
   ``settings.viser_port`` (0: a free port) with the explorer, which gives every browser tab
   its own session, simulator and recording; viser's handshake checks ``Host`` and
   ``Origin`` like the HTTP side (:mod:`app.guard`);
4. on shutdown closes every session (flushing its ``.rrd``), the pool and viser.

Every error is answered with ``{"message": "<what is wrong>", "detail": ...}``: 403 for a
foreign ``Host``/``Origin``, 413 for a body over ``max_body_bytes``, 422 for a bad body
(``"<field>: <rule> (got <short quote>)"``, the quote at most 40 characters), 503 with
``Retry-After`` when the compute queue is full, 504 after the request's timeout.
"""

from __future__ import annotations

import math
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.compute import ShedLoad
from app.guard import Guard, RequestGuard, guarded_viser_handshake
from app.static_files import MemoryStatic
from app.limits import error_lines, quote
from app.settings import STATIC_DIR, Settings
from app.viser_page import mount_viser_page

#: systems whose checkpoints the explorer can drive (it simulates a pendulum)
PENDULUM_SYSTEMS = ("pendulum", "mujoco-pendulum")


def _mount_offline_docs(app: FastAPI) -> None:
    """Serve Swagger UI at ``/docs`` from the ``swagger-ui-bundle`` wheel instead of a CDN."""
    import swagger_ui_bundle
    from fastapi.openapi.docs import get_swagger_ui_html

    app.mount("/docs-assets", MemoryStatic(swagger_ui_bundle.swagger_ui_path), name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    async def docs() -> Response:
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
    pool: Any
    """:class:`app.compute.ComputePool`"""
    sims: Any
    """:class:`app.compute.SimPool` of the API's requests"""
    cartpole: Any = None
    """:class:`app.cartpole_backend.CartPoleBackend`: the cart-pole's model (lazy), simulators, recordings"""


def make_sim(system: str) -> Any:
    """A fresh single-instance simulator of the true system."""
    if system != "mujoco-pendulum":
        raise ValueError(f"the explorer simulates 'mujoco-pendulum' only, not {system!r}")
    from vcnode.systems.mujoco_pendulum import MujocoPendulumSim

    return MujocoPendulumSim(mode="compatible")


#: at most this many validation errors are listed in a 422 answer
MAX_ERRORS = 10


def validation_message(errors: list[dict[str, Any]]) -> str:
    """One readable line per problem: ``g: Input should be less than or equal to 20 (got 50)``."""
    lines = error_lines(errors[:MAX_ERRORS])
    if len(errors) > MAX_ERRORS:
        lines.append(f"… and {len(errors) - MAX_ERRORS} more")
    return "; ".join(lines)


def _short_error(err: dict[str, Any]) -> dict[str, Any]:
    """A pydantic error as JSON with its input quoted short (never the whole input)."""
    out: dict[str, Any] = {"loc": [p if isinstance(p, (int, str)) else str(p) for p in err.get("loc", ())],
                           "msg": str(err.get("msg", "")), "type": str(err.get("type", ""))}
    if "input" in err and err.get("type") != "missing":
        value = err["input"]
        plain = isinstance(value, (int, str)) or (isinstance(value, float) and math.isfinite(value))
        out["input"] = value if plain and len(repr(value)) <= 40 else quote(value)
    return out


async def _on_validation_error(_: Request, exc: RequestValidationError) -> JSONResponse:
    errors = list(exc.errors())
    return JSONResponse(status_code=422, content={"message": validation_message(errors),
                                                  "detail": [_short_error(e) for e in errors[:MAX_ERRORS]]})


async def _on_http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
    detail = exc.detail
    body: dict[str, Any] = {"detail": detail}
    if isinstance(detail, str):
        body["message"] = detail
    return JSONResponse(status_code=exc.status_code, content=body, headers=getattr(exc, "headers", None))


async def _on_unexpected(_: Request, exc: Exception) -> JSONResponse:
    return JSONResponse(status_code=500, content={"message": f"internal error: {type(exc).__name__}: {quote(str(exc), 200)}"})


def check_pendulum_model(predictor: Any) -> None:
    """``ValueError`` unless ``predictor``'s checkpoint models a pendulum with (cos θ, sin θ, θ̇)
    observations and one torque: the explorer can simulate nothing else."""
    loaded = getattr(predictor, "loaded", None)
    system = getattr(loaded, "system", None)
    if system not in PENDULUM_SYSTEMS:
        raise ValueError(f"the explorer drives a pendulum model; this checkpoint models {system!r}")
    if (predictor.obs_dim, predictor.action_dim) != (3, 1):
        raise ValueError(f"a pendulum model has 3 observations and 1 action, this one "
                         f"{predictor.obs_dim} and {predictor.action_dim}")


def create_app(
    settings: Settings | None = None,
    predictor: Any | None = None,
    announce: Callable[[str], None] | None = None,
    cartpole_predictor: Any | None = None,
) -> FastAPI:
    """Build the explorer app. ``predictor``: an already loaded ``Predictor`` (else the
    checkpoint at ``settings.model`` is loaded in the lifespan); ``announce(msg)``: where
    to say the URL and shutdown (the CLI prints); ``cartpole_predictor``: an already loaded
    cart-pole model (else ``settings.cartpole_model`` is loaded when first needed)."""
    settings = settings or Settings()
    say = announce or (lambda _msg: None)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        import viser

        from app.cartpole_backend import CartPoleBackend
        from app.compute import ComputePool, SimPool
        from app.explorer import Explorer
        from app.ports import reserve_port
        from app.recorder import repair_unfinished
        from vcnode.models.checkpoint import load_checkpoint
        from vcnode.models.predictor import Predictor
        from app.scenario import run_identify
        from app.threads import pin_threads

        import torch

        torch.set_num_threads(settings.torch_threads)
        pred = predictor if predictor is not None else Predictor(load_checkpoint(settings.model))
        check_pendulum_model(pred)
        sims = SimPool(lambda: make_sim(settings.system))
        with sims.borrow() as sim:
            run_identify(pred, sim, 10.0, 1.0, 1.0, seed=0, samples=4)  # warm-up (first-call overheads)
        pin_threads(settings.torch_threads)  # torch and every BLAS now loaded (app.threads)
        if settings.recordings is not None:
            settings.recordings.mkdir(parents=True, exist_ok=True)
            for line in repair_unfinished(settings.recordings):
                say(line)
        requested = settings.viser_port or reserve_port(settings.host, 0)
        state["viser_port"] = requested
        with guarded_viser_handshake(_guard):
            server = viser.ViserServer(host=settings.host, port=requested, verbose=False)
        viser_port = int(server.get_port())
        state["viser_port"] = viser_port
        if viser_port != requested:
            say(f"note: viser port {requested} was taken; viser listens on {viser_port} instead")
        pool = ComputePool(settings.compute_workers, settings.compute_queue)
        cartpole = CartPoleBackend(settings.cartpole_model, settings.recordings, predictor=cartpole_predictor,
                                   submit=pool.submit_tab)
        explorer = Explorer(server, pred, lambda: make_sim(settings.system), settings.recordings,
                            model_path=str(settings.model), pool=pool, cartpole=cartpole)
        app.state.ctx = AppContext(settings, pred, server, viser_port, explorer, pool, sims, cartpole)
        say(f"vcnode explorer: http://{settings.host}:{settings.port}/  (viser GUI on port {viser_port}; "
            f"recordings: {settings.recordings or 'off'})")
        try:
            yield
        finally:
            explorer.close()
            pool.close()
            server.stop()
            say("explorer: sessions closed, recordings flushed")

    guards: dict[tuple[int, int], Guard] = {}
    state: dict[str, int] = {"viser_port": settings.viser_port}

    def _guard() -> Guard:
        # the viser port is known only once viser listens (settings.port once uvicorn's socket is bound)
        key = (settings.port, state["viser_port"])
        guard = guards.get(key)
        if guard is None:
            guard = guards[key] = Guard.for_settings(settings.host, key, settings.allowed_hosts,
                                                     settings.allowed_origins)
        return guard

    app = FastAPI(
        title="vcnode explorer",
        description="Few-shot system identification with variational controlled neural ODEs: "
                    "identify a pendulum or a cart-pole from 30 steps, predict, inspect eigenvalues, swing it up "
                    "with latent MPC.",
        version="0.1.0",
        lifespan=lifespan,
        docs_url=None,  # served below from local files: no CDN, the page works offline
    )
    app.add_exception_handler(RequestValidationError, _on_validation_error)  # type: ignore[arg-type]
    app.add_exception_handler(StarletteHTTPException, _on_http_error)  # type: ignore[arg-type]
    app.add_exception_handler(Exception, _on_unexpected)
    # the last one added runs first: Host/Origin and the body limit, then load shedding
    app.add_middleware(ShedLoad, paths=("/api/identify", "/api/mpc", "/api/cartpole/identify", "/api/cartpole/mpc"))
    app.add_middleware(RequestGuard, guard=_guard, max_body_bytes=settings.max_body_bytes)

    from app.api import files, router
    from app.api_cartpole import cartpole_router

    app.include_router(router)
    app.include_router(cartpole_router)
    app.include_router(files)
    mount_viser_page(app)  # viser's client from this origin, with the explorer's key guard
    app.mount("/static", MemoryStatic(STATIC_DIR), name="static")
    _mount_offline_docs(app)

    @app.get("/favicon.ico", include_in_schema=False)
    async def favicon() -> Response:
        return Response(status_code=204)

    index_html = (STATIC_DIR / "index.html").read_bytes()

    @app.get("/", include_in_schema=False)
    async def index() -> Response:
        return Response(index_html, media_type="text/html")

    return app
