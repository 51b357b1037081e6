"""``vcnode-app``: the command line. Each subcommand lives in ``app/commands/<name>.py``
and exposes ``register(cli: typer.Typer) -> None``; heavy imports happen inside the
command so ``vcnode-app --help`` stays fast."""

from __future__ import annotations

import importlib
import os
import sys

import typer

# MuJoCo picks its GL backend at import: offscreen rendering (camera images in recordings,
# the explorer) needs EGL on a headless Linux machine. Set before any command imports mujoco.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

#: modules under ``app.commands`` that register subcommands, in help order
COMMANDS: tuple[str, ...] = (
    "generate",
    "collect",
    "train",
    "evaluate",
    "calibrate",
    "record",
    "view",
    "serve",
)

cli = typer.Typer(
    name="vcnode-app",
    help="Few-shot system identification with VCNODE: data, training, MPC, evaluation and the explorer.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@cli.callback()
def _root() -> None:
    # A callback keeps `vcnode-app generate ...` a subcommand even while it is the only one.
    pass


for _name in COMMANDS:
    importlib.import_module(f"app.commands.{_name}").register(cli)


def main() -> None:
    """Console-script entry point."""
    cli()


if __name__ == "__main__":
    main()
