"""``vcnode-app view FILE.rrd``: open a recording in the Rerun viewer of the rerun-sdk wheel.

With a display (``DISPLAY``/``WAYLAND_DISPLAY``) the native viewer opens; otherwise (or with
``--web``) the web viewer is served on 127.0.0.1 and its URL printed. Ctrl-C or SIGTERM stops
every process it started. Analytics are off and the page may only talk to 127.0.0.1 (see
:mod:`vcnode.recording.viewer`). A missing, foreign or non-.rrd file prints one
``error: FILE: ...`` line and exits 2; a viewer that fails to start exits 1.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(cli: typer.Typer) -> None:
    """Add the ``view`` subcommand to ``cli``."""

    @cli.command("view")
    def view(
        file: Path = typer.Argument(..., help="Recording to open (.rrd)."),
        web: Optional[bool] = typer.Option(None, "--web/--native",
                                           help="Force the web or the native viewer (default: native if a display exists)."),
        port: int = typer.Option(0, min=0, max=65535, help="gRPC port of the viewer on 127.0.0.1; 0 = any free port."),
        web_port: int = typer.Option(0, min=0, max=65535, help="Port of the web page on 127.0.0.1; 0 = any free port."),
    ) -> None:
        """Open FILE.rrd in the Rerun viewer (native window, or a local web page)."""
        from vcnode.recording.viewer import ViewerError, check_rrd
        from vcnode.recording.viewer import view as run_viewer

        from app.commands.errors import bad_argument, failed

        try:
            check_rrd(file)
        except ViewerError as exc:
            bad_argument(str(exc), "FILE")
        try:
            run_viewer(file, web=web, port=port or None, web_port=web_port or None,
                       echo=lambda line: typer.echo(line))
        except ViewerError as exc:
            failed(str(exc))
