"""The paper's toy set: random 2-D linear spirals ``dx/dt = W x`` with no input.

Parameters: the 2×2 matrix ``W`` flattened row-major, ``(W11, W12, W21, W22)``, drawn by
:meth:`Spiral.sample_params` (the spiral does not use the ± 30 % domain randomisation):

1. every entry ``w ~ N(0, 0.5)``. We read 0.5 as the **standard deviation**: the paper's
   code base is numpy/PyTorch, whose ``normal(loc, scale)`` takes the standard deviation,
   and ``N(0, 0.5)`` written as a call is ``normal(0, 0.5)``.
2. ``W11, W22 ← −0.1 · w − 0.05``: the diagonal (damping) is small, mean −0.05, std 0.05.
3. "With equal probabilities, W21 or W12 are scaled by −1.0". Read literally this changes
   nothing (−w has the same law as w) and about half the matrices would not spiral
   (real eigenvalues when W12·W21 > 0). The stated aim is the spiral of the Neural ODE
   paper, so we take the off-diagonals as magnitudes ``|w|`` first and then negate W12
   or W21 with probability 1/2 each: W12·W21 < 0 always, the rotation runs either way.

Time: 400 samples from t = 0 to 35 s, so ``dt = 35 / 399`` s and a trajectory of
``T = 400`` observations. Stepping is exact: ``x' = expm(W dt) x``, with the 2×2 matrix
exponential in closed form (``M = sI + N``, ``N² = δI``:
``expm(M) = e^s (cosh √δ · I + sinh √δ / √δ · N)``), vectorised over instances.

State = observation = ``(x1, x2)`` (no unit). Start states (``mode``): ``"annulus"``
(default) ``x0 = r (cos φ, sin φ)`` with ``r ~ U(0.5, 1.5)``, ``φ ~ U(0, 2π)``;
``"box"`` ``x0 ~ U(−1, 1)²``; ``"fixed"`` ``x0 = (2, 0)`` as in the Neural ODE demo.
No action: ``action_dim = 0``; ``step`` accepts an (E, 0) action array.

Paper's set: 12,000 trajectories, split 80/20 by trajectory (see ``vcnode.data.split``).
"""

from __future__ import annotations

import numpy as np

from vcnode.systems.base import System

T_END = 35.0
N_POINTS = 400
DT = T_END / (N_POINTS - 1)
N_TRAJECTORIES = 12_000
W_STD = 0.5


def expm2(M: np.ndarray) -> np.ndarray:
    """Exact matrix exponential of a batch of real 2×2 matrices, (E, 2, 2) -> (E, 2, 2)."""
    M = np.asarray(M, dtype=np.float64)
    s = 0.5 * (M[:, 0, 0] + M[:, 1, 1])
    N = M - s[:, None, None] * np.eye(2)
    delta = N[:, 0, 0] ** 2 + N[:, 0, 1] * N[:, 1, 0]  # N @ N = delta * I
    q = np.sqrt(np.abs(delta))
    small = q < 1e-6
    qs = np.where(small, 1.0, q)
    cosine = np.where(delta >= 0, np.cosh(q), np.cos(q))
    sinc = np.where(delta >= 0, np.sinh(qs) / qs, np.sin(qs) / qs)
    sinc = np.where(small, 1.0 + delta / 6.0, sinc)
    cosine = np.where(small, 1.0 + delta / 2.0, cosine)
    out = cosine[:, None, None] * np.eye(2) + sinc[:, None, None] * N
    return np.exp(s)[:, None, None] * out


class Spiral(System):
    """Random linear 2-D spirals ``dx/dt = W x``, params = W flattened (W11, W12, W21, W22)."""

    name = "spiral"
    dt = DT
    param_names = ("W11", "W12", "W21", "W22")
    #: mean of the sampled W (the off-diagonal mean is 0 by the random sign)
    nominal = np.array([-0.05, 0.0, 0.0, -0.05])
    state_dim = 2
    obs_dim = 2
    action_dim = 0
    action_low = np.zeros(0)
    action_high = np.zeros(0)
    #: defaults for a dataset of this family (used by ``generate`` when not given)
    default_episodes = N_TRAJECTORIES
    default_steps = N_POINTS

    def sample_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` matrices W as described in the module docstring, shape (n, 4)."""
        w = rng.normal(0.0, W_STD, size=(n, 4))
        w[:, [0, 3]] = -0.1 * w[:, [0, 3]] - 0.05
        w[:, [1, 2]] = np.abs(w[:, [1, 2]])
        flip_w21 = rng.random(n) < 0.5
        w[:, 1] = np.where(flip_w21, w[:, 1], -w[:, 1])
        w[:, 2] = np.where(flip_w21, -w[:, 2], w[:, 2])
        return w

    def initial_state(self, rng: np.random.Generator, n: int, mode: str = "annulus") -> np.ndarray:
        if mode in ("annulus", "default"):
            r = rng.uniform(0.5, 1.5, size=n)
            phi = rng.uniform(0.0, 2 * np.pi, size=n)
            return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
        if mode == "box":
            return rng.uniform(-1.0, 1.0, size=(n, 2))
        if mode == "fixed":
            return np.tile([2.0, 0.0], (n, 1))
        raise ValueError(f"unknown start mode {mode!r}; expected 'annulus', 'box' or 'fixed'")

    def transition_matrix(self, params: np.ndarray) -> np.ndarray:
        """Exact one-step map ``expm(W dt)``, (E, 4) -> (E, 2, 2)."""
        return expm2(np.asarray(params, dtype=np.float64).reshape(-1, 2, 2) * self.dt)

    def step(self, state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
        Phi = self.transition_matrix(params)
        return np.einsum("eij,ej->ei", Phi, state)

    def observe(self, state: np.ndarray) -> np.ndarray:
        return np.array(state, dtype=np.float64, copy=True)
