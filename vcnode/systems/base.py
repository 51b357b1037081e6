"""The interface every simulated system family offers: batched numpy stepping.

A *system* is a family of dynamical systems indexed by physical parameters
(for the pendulum: g, m, l). One call steps ``E`` instances at once, each with its own
parameter vector, so datasets of thousands of randomised instances are generated in a
few vectorised numpy operations.

Shapes (E instances):

- ``state``:  (E, state_dim)   the simulator's internal state (e.g. θ, θ̇)
- ``obs``:    (E, obs_dim)     what a model sees (e.g. cos θ, sin θ, θ̇)
- ``action``: (E, action_dim)  clipped to ``[action_low, action_high]`` inside ``step``
- ``params``: (E, len(param_names)) in the order of ``param_names``
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class System(ABC):
    """A parameterised family of systems with batched, deterministic stepping."""

    #: registry name, e.g. ``"pendulum"``
    name: str
    #: control / sample period in seconds
    dt: float
    #: names of the physical parameters, in the column order of ``params``
    param_names: tuple[str, ...]
    #: nominal (mean) parameter values, shape (P,)
    nominal: np.ndarray
    state_dim: int
    obs_dim: int
    action_dim: int
    #: action limits, shape (action_dim,)
    action_low: np.ndarray
    action_high: np.ndarray

    @abstractmethod
    def initial_state(self, rng: np.random.Generator, n: int, mode: str = "default") -> np.ndarray:
        """Draw ``n`` start states, shape (n, state_dim). ``mode`` names a start distribution."""

    @abstractmethod
    def step(self, state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Advance every instance by one period ``dt``. Returns the next state (E, state_dim)."""

    @abstractmethod
    def observe(self, state: np.ndarray) -> np.ndarray:
        """Map states (E, state_dim) to observations (E, obs_dim)."""

    #: names of the system's data-generation feedbacks (:meth:`excitation_feedback`), besides "none"
    feedbacks: tuple[str, ...] = ()

    def excitation_feedback(self, name: str, rng: np.random.Generator, n: int):
        """A feedback for generating data, ``f(state (n, ds), excitation (n, du)) -> applied action
        (n, du)``, its per-episode gains drawn from ``rng``; ``"none"`` applies the excitation as it
        is (returns None). ``ValueError`` naming the choices for an unknown name."""
        if name == "none":
            return None
        raise ValueError(f"unknown feedback {name!r} for {self.name}; choose from {', '.join(('none',) + self.feedbacks)}")

    def nominal_params(self, n: int = 1) -> np.ndarray:
        """The nominal parameters repeated ``n`` times, shape (n, P)."""
        return np.tile(np.asarray(self.nominal, dtype=np.float64), (n, 1))
