"""The closed loop's first steps: an excitation that needs no model and no history.

A controller that identifies from the last 30 observed ``(x, u)`` pairs has nothing to work
with at the start of an episode, so the first ``steps`` (30) torques come from an
*excitation*. Two are offered (``EXCITATIONS``), both within ±2 N·m:

- ``"pump"`` (the default): **energy pumping**, a state feedback that knows nothing of g, m,
  l: ``u = u_max · sign(θ̇)`` while the pendulum is in the lower half-plane (cos θ < 0),
  ``u = 0`` in the upper half; ``sign(0) = +1``, so a pendulum hanging at rest is kicked.
  The torque's power ``u·θ̇`` is then never negative, so the swing's energy grows every
  pass through the bottom; coasting in the upper half keeps a light pendulum from being
  spun over the top before the controller takes over. The 30 pairs it leaves are what a
  swing-up produces (saturated torques, large swings), the regime the learned controller
  must predict next, and a heavy pendulum starts its controlled phase with energy it would
  otherwise spend a swing or two gaining (measured: ``docs/experiments/``).
- ``"perlin"``: seeded open-loop Perlin-noise torques (:func:`excitation_actions`), the
  training data's kind of signal, independent of the state. The closed loops' earlier
  excitation, kept for comparison and for reproducing earlier figures.

An excitation is called as ``excitation(t, obs (E, 3)) -> u (E, 1)`` for ``t < steps``
(``obs``: Pendulum-v1's ``(cos θ, sin θ, θ̇)``); :func:`as_excitation` also accepts a plain
array of open-loop torques ``(E, steps, du)``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from vcnode.data.excitation import perlin_actions
from vcnode.systems.pendulum import MAX_TORQUE

#: the excitation kinds :func:`make_excitation` builds
EXCITATIONS = ("pump", "perlin")
#: default number of excitation steps (= the model's identification context)
EXCITATION_STEPS = 30


class Excitation(Protocol):
    """A model-free policy for the first ``steps`` control steps of an episode."""

    steps: int

    def __call__(self, t: int, obs: np.ndarray) -> np.ndarray:
        """Torques ``(E, du)`` at step ``t`` (< ``steps``) for observations ``obs (E, dobs)``."""
        ...


def excitation_actions(seed: int, n: int, steps: int = EXCITATION_STEPS) -> np.ndarray:
    """Perlin-noise torques (``vcnode.data.excitation.perlin_actions``) within ±2 N·m,
    shape (n, steps, 1), from ``np.random.default_rng(seed)``."""
    return perlin_actions(np.random.default_rng(seed), n, steps, [-MAX_TORQUE], [MAX_TORQUE])


class OpenLoopExcitation:
    """Fixed torques ``actions (E, steps, du)``, whatever the state."""

    def __init__(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float64)
        if actions.ndim != 3:
            raise ValueError(f"open-loop excitation torques must be (E, steps, du); got shape {actions.shape}")
        self.actions = actions
        self.steps = int(actions.shape[1])

    def __call__(self, t: int, obs: np.ndarray) -> np.ndarray:
        return self.actions[:, t]


class EnergyPumpExcitation:
    """``u = u_max · sign(θ̇)`` where cos θ < 0, else 0 (see the module docstring); ``sign(0) = +1``."""

    def __init__(self, steps: int = EXCITATION_STEPS, u_max: float = MAX_TORQUE) -> None:
        if steps < 0 or u_max <= 0:
            raise ValueError(f"energy pumping needs steps >= 0 and u_max > 0; got {steps}, {u_max}")
        self.steps, self.u_max = int(steps), float(u_max)

    def __call__(self, t: int, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        direction = np.where(obs[:, 2] < 0.0, -1.0, 1.0)
        return np.where(obs[:, 0] < 0.0, self.u_max * direction, 0.0)[:, None]


def check_excitation(kind: str) -> None:
    """Raise ``ValueError`` naming the choices unless ``kind`` is one of ``EXCITATIONS``."""
    if kind not in EXCITATIONS:
        raise ValueError(f"unknown excitation {kind!r}; choose from {', '.join(EXCITATIONS)}")


def make_excitation(kind: str, n: int, seed: int, steps: int = EXCITATION_STEPS,
                    torques: np.ndarray | None = None) -> Excitation:
    """Excitation ``kind`` (one of ``EXCITATIONS``) for ``n`` instances. ``perlin`` applies
    ``torques (n, steps, du)`` when given (torques drawn beforehand, e.g. by the evaluation),
    else draws them from ``seed``; ``pump`` has no randomness and ignores both."""
    check_excitation(kind)
    if kind == "pump":
        return EnergyPumpExcitation(steps)
    return OpenLoopExcitation(excitation_actions(seed, n, steps) if torques is None else torques)


def as_excitation(excitation: "Excitation | np.ndarray | None") -> Excitation | None:
    """``None``, an :class:`Excitation`, or open-loop torques ``(E, steps, du)`` -> an excitation."""
    if excitation is None or callable(excitation):
        return excitation
    return OpenLoopExcitation(excitation)


__all__ = ["EXCITATIONS", "EXCITATION_STEPS", "EnergyPumpExcitation", "Excitation", "OpenLoopExcitation",
           "as_excitation", "check_excitation", "excitation_actions", "make_excitation"]
