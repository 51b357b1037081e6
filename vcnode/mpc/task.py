"""What a system family's control task tells the latent MPC core, and the shaping hooks.

The core (:mod:`vcnode.mpc.core`) plans in the model's latent space and knows nothing about a
particular system. A :class:`Task` gives it:

- sizes and bounds: ``obs_dim``, ``act_dim``, ``u_low``, ``u_high`` (taken from the
  :class:`~vcnode.systems.base.System`);
- the target observation ``target (dx,)`` and the stage cost
  ``Σ_i w_i · diff_i(c_i(x), c_i*)² + uᵀ R u`` on task coordinates ``c(x) (p,)``
  (:meth:`Task.coordinates`, with their Jacobian), ``diff`` wrapping the ``angular`` ones into
  [-π, π); the Gauss–Newton SQP linearises exactly this residual through the decoder;
- the near-target region (:meth:`Task.near_target`), where the core applies its offset-free
  correction and measures the residual from the autoencoder's round trip at the observed state;
- optional :class:`Shaping` hooks, built per controller by :meth:`Task.shaping`, that adjust the
  identification, add a terminal term, choose which instances get the multi-start, and filter
  the applied action. The default hooks do nothing.

:class:`ObservationTask` is the generic task of any :class:`System`: a quadratic in the
observation itself (no angles, no shaping).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles in [-π, π)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass
class TerminalTerm:
    """An extra terminal cost ``weight · h(z_H)²`` per instance: ``weight (e,)`` (0: none),
    ``h, ∂h/∂z = fn(z (e, nz), arg (e,))`` -> ``(e,)``, ``(e, nz)``."""

    weight: np.ndarray
    arg: np.ndarray
    fn: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]

    def take(self, rows: np.ndarray) -> "TerminalTerm":
        """The term of the instances ``rows``."""
        return TerminalTerm(self.weight[rows], self.arg[rows], self.fn)


class Shaping:
    """Per-controller, per-episode hooks of a task; every method's default leaves things as
    they are. ``E`` instances; ``obs (E, dx)`` raw; ``A (E,nz,nz)``, ``B (E,nz,nu)``, ``o (E,nz)``."""

    def reset(self, n: int | None) -> None:
        """A new batch of ``n`` episodes starts."""

    def window(self, steps: int, full: int) -> None:
        """This step's window holds ``steps`` observed steps of at most ``full`` (fewer while it
        grows from an episode's first steps)."""

    def identify(self, model, x_hist: np.ndarray, u_hist: np.ndarray, ok: np.ndarray):
        """The model's identification of the windows ``x_hist[ok]``, ``u_hist[ok]`` (``ok (E,)``:
        the instances with finite inputs); the only call the core guards."""
        return model.identify(x_hist[ok], u_hist[ok])

    def identified(self, A: np.ndarray, B: np.ndarray, o: np.ndarray) -> None:
        """Sees each step's identified systems, before any correction."""

    def adjust(self, obs: np.ndarray, A: np.ndarray, B: np.ndarray, o: np.ndarray,
               near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ``(B, o)`` to plan with, after the core's offset correction; ``near (E,)``: held
        in the near-target region."""
        return B, o

    def explore(self, obs: np.ndarray) -> np.ndarray:
        """``(E,)`` instances that also plan from the further SQP starts."""
        return np.ones(len(obs), dtype=bool)

    def terminal(self, obs: np.ndarray) -> TerminalTerm | None:
        """An extra terminal term for these instances, or None."""
        return None

    def filter_action(self, u: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The first controls ``u (E, nu)`` to apply."""
        return u


class Task:
    """A control task of one system family; see the module docstring. Subclasses set the
    attributes and override :meth:`coordinates` and :meth:`near_target`."""

    obs_dim: int
    act_dim: int
    #: (nu,) action bounds
    u_low: np.ndarray
    u_high: np.ndarray
    #: (dx,) target observation
    target: np.ndarray
    #: (p,) stage weights of the coordinates, (p,) which coordinates are angles
    weights: np.ndarray
    angular: np.ndarray
    #: (nu, nu) control weight R
    control_weight: np.ndarray
    #: control steps per planning stage, the control held over each (:mod:`vcnode.mpc.stages`)
    stage_steps: int = 1

    def coordinates(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``c (M, p)`` and ``∂c/∂x (M, p, dx)`` of observations ``x (M, dx)``."""
        raise NotImplementedError

    def near_target(self, x: np.ndarray) -> np.ndarray:
        """Bool of the same leading shape as ``x (..., dx)``: the point is near the target."""
        raise NotImplementedError

    def difference(self, c: np.ndarray, c_ref: np.ndarray) -> np.ndarray:
        """``c - c_ref`` with the angular coordinates wrapped; broadcasts over leading axes."""
        d = np.asarray(c, dtype=np.float64) - c_ref
        return np.where(self.angular, wrap_angle(d), d) if np.any(self.angular) else d

    def shaping(self, model) -> Shaping:
        """This task's hooks for a controller of ``model`` (default: none)."""
        return Shaping()


class ObservationTask(Task):
    """Any system's task as a quadratic in the raw observation: ``c(x) = x``,
    ``Σ_i w_i (x_i - x*_i)² + r |u|²``; near the target where every ``|x_i - x*_i|`` is at
    most ``near (dx,)``. ``system``: a :class:`~vcnode.systems.base.System`."""

    def __init__(self, system, target: np.ndarray, weights: np.ndarray, near: np.ndarray,
                 control_weight: float = 1e-3) -> None:
        self.obs_dim, self.act_dim = int(system.obs_dim), int(system.action_dim)
        self.u_low = np.asarray(system.action_low, dtype=np.float64).reshape(self.act_dim)
        self.u_high = np.asarray(system.action_high, dtype=np.float64).reshape(self.act_dim)
        self.target = np.asarray(target, dtype=np.float64).reshape(self.obs_dim)
        self.weights = np.asarray(weights, dtype=np.float64).reshape(self.obs_dim)
        self.angular = np.zeros(self.obs_dim, dtype=bool)
        self.near = np.asarray(near, dtype=np.float64).reshape(self.obs_dim)
        self.control_weight = float(control_weight) * np.eye(self.act_dim)

    def coordinates(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        return x, np.broadcast_to(np.eye(self.obs_dim), (len(x), self.obs_dim, self.obs_dim))

    def near_target(self, x: np.ndarray) -> np.ndarray:
        return np.all(np.abs(np.asarray(x) - self.target) <= self.near, axis=-1)


__all__ = ["ObservationTask", "Shaping", "Task", "TerminalTerm", "wrap_angle"]
