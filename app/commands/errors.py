"""How every subcommand reports a bad argument: one ``error: --option: …`` line and exit 2.

Exit codes: 2 for a bad argument (a typo, a value out of range, an output path that cannot
be written, an input file of the wrong kind), found before any work starts and before
anything is written; 1 for a run that fails on valid arguments. Click's own usage errors
(a missing option, a value out of an option's range) get the same one line in
:class:`app.cli.OneLineErrors`.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import NoReturn

import typer

#: exit status of a bad argument (as click's usage errors)
BAD_ARGUMENT = 2
#: exit status of a run that failed
FAILED = 1


def one_line(message: str) -> str:
    """``message`` with its whitespace runs (newlines included) collapsed to one space."""
    return " ".join(str(message).split())


def bad_argument(message: str, option: str | None = None) -> NoReturn:
    """Print ``error: OPTION: message`` (one line) and exit 2."""
    text = one_line(message)
    if option is not None and not text.startswith(option):
        text = f"{option}: {text}"
    typer.echo(f"error: {text}", err=True)
    raise typer.Exit(code=BAD_ARGUMENT)


def failed(message: str) -> NoReturn:
    """Print ``error: message`` (one line) and exit 1: the arguments were fine, the run was not."""
    typer.echo(f"error: {one_line(message)}", err=True)
    raise typer.Exit(code=FAILED)


def option_in(message: str, options: dict[str, str]) -> str | None:
    """The option a library's message is about: of ``options`` (message word -> option), the
    word that appears earliest in the message (the longest on a tie); None if none does."""
    lowered = message.lower()
    found = [(lowered.find(word.lower()), -len(word), option) for word, option in options.items()
             if word.lower() in lowered]
    return min(found)[2] if found else None


def check_new_file(path: str | Path, option: str, suffixes: tuple[str, ...]) -> Path:
    """``path`` if a new file can be written there: one of ``suffixes``, not a folder, in an
    existing folder this process can write into (probed, then removed). Nothing is created;
    a bad path exits 2 naming ``option``."""
    path = Path(path).expanduser()
    if suffixes and path.suffix.lower() not in suffixes:
        bad_argument(f"{str(path)!r} must end in {' or '.join(suffixes)}", option)
    if path.is_dir():
        bad_argument(f"{str(path)!r} is a folder, not a file", option)
    check_folder_writable(path.parent, option)
    if path.exists() and not os.access(path, os.W_OK):
        bad_argument(f"cannot write {str(path)!r}: permission denied", option)
    return path


def check_folder_writable(folder: str | Path, option: str) -> Path:
    """``folder`` if it exists and this process can create files in it (else exit 2)."""
    folder = Path(folder)
    if not folder.is_dir():
        bad_argument(f"folder {str(folder)!r} does not exist (create it first)", option)
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".vcnode-probe-", suffix=".tmp"):
            pass
    except OSError as exc:
        bad_argument(f"cannot write into folder {str(folder)!r}: {exc.strerror or exc}", option)
    return folder
