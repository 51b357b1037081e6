"""``vcnode-app``: the command line. Each subcommand lives in ``app/commands/<name>.py``
and exposes ``register(cli: typer.Typer) -> None``; heavy imports happen inside the
command so ``vcnode-app --help`` stays fast. A bad argument, whether click finds it (a
missing option, a value out of range) or the command does, is one ``error: …`` line naming
the option, exit status 2 (:mod:`app.commands.errors`)."""

from __future__ import annotations

import importlib
import os
import sys

import typer
from typer.core import TyperGroup

try:  # typer >= 0.20 carries its own copy of click
    from typer._click import exceptions as click_errors
except ImportError:  # pragma: no cover - an older typer on the system click
    from click import exceptions as click_errors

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

class OneLineErrors(TyperGroup):
    """The root group: click's usage errors as one ``error: …`` line (no usage box), exit 2."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):  # type: ignore[override]
        from app.commands.errors import BAD_ARGUMENT, one_line

        try:
            code = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False,
                                **extra)
        except click_errors.UsageError as exc:
            message = one_line(exc.format_message())
            if message:  # empty when no arguments asked for the help (already shown)
                typer.echo(f"error: {message}", err=True)
            code = BAD_ARGUMENT
        except click_errors.ClickException as exc:
            typer.echo(f"error: {one_line(exc.format_message())}", err=True)
            code = exc.exit_code
        except typer.Abort:
            typer.echo("error: aborted", err=True)
            code = 1
        code = code if isinstance(code, int) else 0
        if standalone_mode:
            sys.exit(code)
        return code


cli = typer.Typer(
    name="vcnode-app",
    cls=OneLineErrors,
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
