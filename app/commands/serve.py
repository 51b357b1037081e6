"""``vcnode-app serve``: the interactive few-shot identification explorer.

Starts the FastAPI page and API (uvicorn) and the viser GUI server in one process, prints
the URL, and shuts both down cleanly on Ctrl-C or SIGTERM (recordings are flushed).
"""

from __future__ import annotations

import signal
from pathlib import Path

import typer


def register(cli: typer.Typer) -> None:
    """Add the ``serve`` subcommand to ``cli``."""

    @cli.command()
    def serve(
        host: str = typer.Option("127.0.0.1", help="Interface to listen on (both servers)."),
        port: int = typer.Option(8000, min=0, max=65535, help="HTTP port of the page and /api; 0 = any free port."),
        viser_port: int = typer.Option(8080, min=0, max=65535, help="Port of the viser GUI server; 0 = any free port."),
        model: Path = typer.Option(None, help="Checkpoint directory (default: the shipped MuJoCo-pendulum model)."),
        recordings: Path = typer.Option(None, help="Folder for one Rerun .rrd per browser tab (default: ./recordings)."),
        no_recordings: bool = typer.Option(False, "--no-recordings", help="Record nothing."),
        log_level: str = typer.Option("warning", help="uvicorn log level."),
    ) -> None:
        """Serve the explorer: open the printed URL in a browser."""
        import uvicorn

        from app.main import create_app
        from app.ports import PortInUseError, bind_listening_socket, reserve_port
        from app.settings import Settings

        overrides: dict[str, object] = {"host": host}
        if model is not None:
            overrides["model"] = model
        if no_recordings:
            overrides["recordings"] = None
        elif recordings is not None:
            overrides["recordings"] = recordings
        settings = Settings(**overrides)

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
        except CheckpointError as exc:
            http_socket.close()
            typer.echo(f"error: cannot load the model: {exc} (use --model DIR)", err=True)
            raise typer.Exit(2) from None

        def announce(message: str) -> None:
            typer.echo(message)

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
