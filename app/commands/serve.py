"""``vcnode-app serve``: the interactive few-shot identification explorer.

Starts the FastAPI page and API (uvicorn) and the viser GUI server in one process, prints
the URL, and shuts both down cleanly on Ctrl-C or SIGTERM (recordings are flushed). Only
pages of the explorer itself may drive it (``--allow-host`` / ``--allow-origin`` widen that
on purpose, see :mod:`app.guard`). A bad argument (a taken port, a checkpoint that is no
pendulum model, a cart-pole checkpoint folder without ``config.json``, a recordings path that
is a file or lies in a missing folder) prints one
``error: --option: ...`` line and exits 2 before anything listens.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import List, Optional

import typer


def register(cli: typer.Typer) -> None:
    """Add the ``serve`` subcommand to ``cli``."""

    @cli.command()
    def serve(
        host: str = typer.Option("127.0.0.1", help="Interface to listen on (both servers)."),
        port: int = typer.Option(8000, min=0, max=65535, help="HTTP port of the page and /api; 0 = any free port."),
        viser_port: int = typer.Option(8080, min=0, max=65535, help="Port of the viser GUI server; 0 = any free port."),
        model: Path = typer.Option(None, help="Checkpoint directory (default: the shipped MuJoCo-pendulum model)."),
        cartpole_model: Path = typer.Option(None, "--cartpole-model",
                                            help="Cart-pole checkpoint directory (default: the shipped MuJoCo-cart-pole "
                                                 "model), loaded when a tab first shows the cart-pole."),
        no_cartpole: bool = typer.Option(False, "--no-cartpole", help="Offer the pendulum only."),
        recordings: Path = typer.Option(None, help="Folder for one Rerun .rrd per browser tab (default: ./recordings)."),
        no_recordings: bool = typer.Option(False, "--no-recordings", help="Record nothing."),
        log_level: str = typer.Option("warning", help="uvicorn log level."),
        allow_host: Optional[List[str]] = typer.Option(
            None, "--allow-host", help="Also accept this host name in Host/Origin headers (repeatable; * = any). "
                                       "Needed when the page is opened under a name other than localhost/127.0.0.1."),
        allow_origin: Optional[List[str]] = typer.Option(
            None, "--allow-origin", help="Also let the page at this origin (http://name:port) drive the explorer "
                                         "(repeatable; * = any page)."),
        max_body_bytes: Optional[int] = typer.Option(None, min=1024, help="Largest request body [default: 65536]."),
        workers: Optional[int] = typer.Option(None, min=1, max=64, help="Compute threads [default: 2]."),
        queue: Optional[int] = typer.Option(None, min=0, help="API computations that may wait [default: 16]; "
                                                                "beyond: 503 with Retry-After."),
    ) -> None:
        """Serve the explorer: open the printed URL in a browser."""
        import uvicorn
        from pydantic import ValidationError

        from app.commands.errors import bad_argument
        from app.limits import error_lines
        from app.main import check_pendulum_model, create_app
        from app.ports import PortInUseError, bind_listening_socket, reserve_port
        from app.settings import Settings

        overrides: dict[str, object] = {"host": host}
        if model is not None:
            overrides["model"] = model
        if no_cartpole:
            overrides["cartpole_model"] = None
        elif cartpole_model is not None:
            if not (cartpole_model / "config.json").is_file():
                bad_argument(f"{str(cartpole_model)!r} is no checkpoint folder (no config.json in it)", "--cartpole-model")
            overrides["cartpole_model"] = cartpole_model
        if no_recordings:
            overrides["recordings"] = None
        elif recordings is not None:
            if recordings.exists() and not recordings.is_dir():
                bad_argument(f"{str(recordings)!r} is a file, not a folder", "--recordings")
            if not recordings.exists() and not recordings.parent.is_dir():
                bad_argument(f"folder {str(recordings.parent)!r} does not exist (only the recordings folder itself "
                             "is created)", "--recordings")
            overrides["recordings"] = recordings
        for name, value in (("allowed_hosts", allow_host), ("allowed_origins", allow_origin),
                            ("max_body_bytes", max_body_bytes), ("compute_workers", workers), ("compute_queue", queue)):
            if value is not None and value != []:
                overrides[name] = value
        try:
            settings = Settings(**overrides)
        except ValidationError as exc:  # a bad VCNODE_* environment variable
            bad_argument("; ".join(error_lines(exc.errors(include_url=False))), "settings")

        try:
            http_socket = bind_listening_socket(host, port)
            settings.port = int(http_socket.getsockname()[1])
            settings.viser_port = reserve_port(host, viser_port)
        except PortInUseError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        if port == 0:
            typer.echo(f"port 0: using free HTTP port {settings.port}")
        if viser_port == 0:
            typer.echo(f"port 0: using free viser port {settings.viser_port}")

        from vcnode.models.checkpoint import CheckpointError, load_checkpoint
        from vcnode.models.predictor import Predictor

        try:
            predictor = Predictor(load_checkpoint(settings.model))
            check_pendulum_model(predictor)
        except (CheckpointError, ValueError) as exc:
            http_socket.close()
            typer.echo(f"error: --model: cannot load the model: {exc} (use --model DIR)", err=True)
            raise typer.Exit(2) from None

        def announce(message: str) -> None:
            typer.echo(message)

        import faulthandler

        if hasattr(signal, "SIGUSR1"):  # `kill -USR1 PID` prints every thread's stack (a hung server)
            faulthandler.register(signal.SIGUSR1, all_threads=True)
        app = create_app(settings, predictor=predictor, announce=announce)
        config = uvicorn.Config(app, log_level=log_level, lifespan="on", timeout_graceful_shutdown=3)
        server = uvicorn.Server(config)
        # uvicorn catches SIGINT/SIGTERM, shuts down gracefully (the lifespan closes sessions and
        # flushes recordings) and then re-raises the signal to the handler found at start: ours.
        previous = signal.signal(signal.SIGTERM, _raise_stopped)
        try:
            server.run(sockets=[http_socket])
        except (KeyboardInterrupt, _Stopped):
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
        if not server.started:
            typer.echo("error: the explorer failed to start (see the message above)", err=True)
            raise typer.Exit(1)
        typer.echo("explorer stopped")


class _Stopped(Exception):
    """SIGTERM arrived (re-raised by uvicorn after its graceful shutdown)."""


def _raise_stopped(_signum: int, _frame: object) -> None:
    raise _Stopped
