"""Simulated system families, looked up by name with :func:`get_system`."""

from __future__ import annotations

from vcnode.systems.base import System

_REGISTRY: dict[str, str] = {
    "pendulum": "vcnode.systems.pendulum:Pendulum",
    "mujoco-pendulum": "vcnode.systems.mujoco_pendulum:MujocoPendulum",
    "cartpole": "vcnode.systems.cartpole:CartPole",
    "mujoco-cartpole": "vcnode.systems.mujoco_cartpole:MujocoCartPole",
    "spiral": "vcnode.systems.spiral:Spiral",
}

SYSTEM_NAMES = tuple(_REGISTRY)


def get_system(name: str, **kwargs) -> System:
    """Instantiate a system by name (``pendulum``, ``mujoco-pendulum``, ``cartpole``, ``mujoco-cartpole``, ``spiral``)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown system {name!r}; choose one of {', '.join(SYSTEM_NAMES)}")
    import importlib

    module, cls = _REGISTRY[name].split(":")
    return getattr(importlib.import_module(module), cls)(**kwargs)


__all__ = ["System", "SYSTEM_NAMES", "get_system"]
