"""Which task controls which system, and the learned controller built from flat settings.

``--mpc NAME=VALUE`` (the CLI, the API) names a field of the core's
:class:`~vcnode.mpc.core.LatentMPCConfig` or of the system's task (e.g.
:class:`~vcnode.mpc.pendulum.PendulumSwingUp`); :func:`controller_settings` sorts them.
"""

from __future__ import annotations

from dataclasses import asdict, fields

from vcnode.mpc.cartpole.task import CartPoleSwingUp
from vcnode.mpc.core import LatentMPC, LatentMPCConfig
from vcnode.mpc.pendulum.task import PendulumSwingUp

#: system name -> its control task (a frozen dataclass of the task's settings)
TASKS: dict[str, type] = {"pendulum": PendulumSwingUp, "mujoco-pendulum": PendulumSwingUp,
                          "cartpole": CartPoleSwingUp, "mujoco-cartpole": CartPoleSwingUp}

_KINDS = ("int", "float", "str", "bool")


def task_class(system: str) -> type:
    """The task of ``system``; ``ValueError`` naming the systems that have one."""
    if system not in TASKS:
        raise ValueError(f"no control task for system {system!r}; choose from {', '.join(TASKS)}")
    return TASKS[system]


def setting_kinds(system: str = "pendulum") -> dict[str, str]:
    """Every ``--mpc`` name for ``system`` -> its kind (``int``, ``float``, ``str``, ``bool``)."""
    out = {f.name: f.type for f in fields(LatentMPCConfig) if f.type in _KINDS}
    out.update({f.name: f.type for f in fields(task_class(system)) if f.type in _KINDS})
    return out


def controller_settings(settings: dict, system: str = "pendulum", **fixed):
    """``(LatentMPCConfig, task)`` from ``settings`` (name -> int, float, bool or str, e.g. from
    ``--mpc NAME=VALUE``) and the caller's ``fixed`` core fields (e.g. ``horizon``) over the
    defaults; ``ValueError`` naming an unknown, badly typed, invalid or fixed setting."""
    clash = sorted(set(settings) & set(fixed))
    if clash:
        raise ValueError(f"MPC setting {clash[0]} is set by the command itself ({fixed[clash[0]]}), not by --mpc")
    kinds = setting_kinds(system)
    for key, value in settings.items():
        if key not in kinds:
            raise ValueError(f"unknown MPC setting {key!r}; choose from {', '.join(sorted(kinds))}")
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = {"int": number and float(value).is_integer(), "float": number, "bool": isinstance(value, bool),
              "str": isinstance(value, str)}[kinds[key]]
        if not ok:
            raise ValueError(f"MPC setting {key} must be {kinds[key]}, got {value!r}")
    typed = {k: int(v) if kinds[k] == "int" else float(v) if kinds[k] == "float" else v for k, v in settings.items()}
    core_names = {f.name for f in fields(LatentMPCConfig)}
    try:
        config = LatentMPCConfig(**{k: v for k, v in typed.items() if k in core_names}, **fixed)
        task = task_class(system)(**{k: v for k, v in typed.items() if k not in core_names})
    except ValueError as exc:
        raise ValueError(f"bad MPC settings: {exc}") from None
    return config, task


def latent_mpc(model, system: str = "pendulum", settings: dict | None = None, **fixed) -> LatentMPC:
    """The learned latent MPC of ``system``'s task on ``model`` (see :func:`controller_settings`)."""
    config, task = controller_settings(settings or {}, system, **fixed)
    return LatentMPC(model, task, config)


def settings_record(controller: LatentMPC) -> dict:
    """The controller's core and task settings as one JSON-safe dict (for results files)."""
    return {**asdict(controller.config), **asdict(controller.task)}


__all__ = ["TASKS", "controller_settings", "latent_mpc", "setting_kinds", "settings_record", "task_class"]
