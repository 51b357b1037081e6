"""The repeatable ``--mpc NAME=VALUE`` option of ``collect`` and ``evaluate control``."""

from __future__ import annotations

import typer

HELP = ("MPC setting NAME=VALUE over the controller's defaults (repeatable), e.g. --mpc sqp_iterations=1; "
        "names: the fields of vcnode.mpc.core.LatentMPCConfig and of the system's task (vcnode.mpc.tasks).")


def mpc_option() -> list[str]:
    """The typer option (a list of strings)."""
    return typer.Option([], "--mpc", help=HELP)


def parse_mpc_settings(items: list[str]) -> dict:
    """``["sqp_iterations=1", "ridge=0.01"]`` -> ``{"sqp_iterations": 1, "ridge": 0.01}``.
    Values become int, float or bool where they read as one, else stay text; names are
    checked later against the controller's config. Raises ``ValueError`` for an item
    without ``=``."""
    settings = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--mpc must be NAME=VALUE, got {item!r}")
        settings[name.strip()] = _number_or_text(value.strip())
    return settings


def _number_or_text(value: str):
    if value.lower() in ("true", "false"):
        return value.lower() == "true"
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            pass
    return value
