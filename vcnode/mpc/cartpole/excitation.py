"""The cart-pole's first 30 steps: an excitation that knows only the family's nominal parameters.

The learned controller identifies from the last 30 observed ``(x, u)`` pairs, so the first 30
forces of an episode (0.6 s) come from this excitation, the same for every controller of an
evaluation. One state feedback serves both start sets:

- **near upright** (cos θ ≥ cos 0.5): the family's *nominal* LQR at upright (Gymnasium's
  g, m_cart, m_pole, l; never the instance's; the catch's weights of
  :class:`~vcnode.mpc.cartpole.energy_lqr.CartPoleEnergyLQRConfig`) plus seeded Perlin forces
  within ±``noise`` N. From ``CartPole-v1``'s reset states the pole falls within about half a
  second, so a fixed open-loop excitation would drop it; the nominal LQR keeps it up (a
  nominal LQR alone holds 99.95 % of the family) while the noise makes the window informative.
  A pole dropped here counts against the controller (the success rules judge every state).
- **elsewhere**: energy pumping by sign only, ``F = −pump_force · sign(θ̇ cos θ) − k_p x − k_d ẋ``
  (``sign(0) = +1``, so a pole hanging at rest is kicked; the pole's energy then grows, since
  ``dÊ/dt = −a θ̇ cos θ / g``), with a PD pull to the track centre; plus the same noise.

Forces are clipped to ±10 N. Called as ``excitation(t, obs (E, 5)) -> F (E, 1)`` for t < steps.
"""

from __future__ import annotations

import math

import numpy as np

from vcnode.data.excitation import perlin_actions
from vcnode.mpc.cartpole.dynamics import state_from_obs
from vcnode.mpc.cartpole.energy_lqr import CartPoleEnergyLQRConfig, cartpole_lqr
from vcnode.mpc.task import wrap_angle
from vcnode.systems.cartpole import MAX_FORCE, CartPole

#: the nominal LQR acts where cos θ is at least this
LQR_COS = math.cos(0.5)


class CartPoleExcitation:
    """The excitation of the module docstring for ``n`` instances over ``steps`` steps; the
    Perlin forces are drawn from ``np.random.default_rng(seed)``, or given as ``forces (n,
    steps, 1)`` (drawn beforehand, e.g. by an evaluation for all its instances)."""

    def __init__(self, n: int, steps: int = 30, seed: int = 0, noise: float = 2.0, pump_force: float = 6.0,
                 k_position: float = 3.0, k_velocity: float = 3.0, forces: np.ndarray | None = None) -> None:
        if n < 1 or steps < 0 or noise < 0 or pump_force <= 0:
            raise ValueError(f"the cart-pole excitation needs n >= 1, steps >= 0, noise >= 0 and pump_force > 0; "
                             f"got {n}, {steps}, {noise}, {pump_force}")
        self.steps, self.pump_force = int(steps), float(pump_force)
        self.k_position, self.k_velocity = float(k_position), float(k_velocity)
        lqr = CartPoleEnergyLQRConfig()
        #: the nominal LQR gain (1, 4) on (x, ẋ, θ, θ̇), F = −K s
        self.K = cartpole_lqr(CartPole.nominal[None], lqr.q, lqr.r)[0][0]
        if forces is not None:
            forces = np.asarray(forces, dtype=np.float64)
            if forces.shape != (n, steps, 1):
                raise ValueError(f"excitation forces must be ({n}, {steps}, 1), got {forces.shape}")
        self.noise = forces if forces is not None else (perlin_actions(np.random.default_rng(seed), n, max(steps, 1), [-noise], [noise])
                      if noise > 0 else np.zeros((n, max(steps, 1), 1)))

    def __call__(self, t: int, obs: np.ndarray) -> np.ndarray:
        s = state_from_obs(np.asarray(obs, dtype=np.float64))
        s[:, 2] = wrap_angle(s[:, 2])
        x, x_dot, theta, theta_dot = s.T
        lqr = -(s @ self.K.T)[:, 0]
        swing = theta_dot * np.cos(theta)
        pump = -self.pump_force * np.where(swing < 0, -1.0, 1.0) - self.k_position * x - self.k_velocity * x_dot
        force = np.where(np.cos(theta) >= LQR_COS, lqr, pump) + self.noise[:, t, 0]
        return np.clip(force, -MAX_FORCE, MAX_FORCE)[:, None]


__all__ = ["CartPoleExcitation", "LQR_COS"]
