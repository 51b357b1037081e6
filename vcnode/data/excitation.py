"""Exciting control signals for data generation, shape (E, T, du), within the control limits.

- ``uniform``: every action independently ~ U(low, high): white, no temporal structure.
- ``perlin``: 1-D Perlin gradient noise, a few octaves, at a random time scale per
  episode and channel, so torques wander smoothly and sometimes saturate; this explores the
  state space far better than white noise (the paper's point).
- ``mixed``: each episode is, with probability 1/2, uniform or Perlin.

Perlin noise (Perlin 1985/2002), here hand-written and vectorised over all episodes: lattice
points every ``s`` steps carry random gradients ``g_k ~ U(-1, 1)``; at position
``p = t / s + φ`` with ``i = ⌊p⌋``, ``f = p − i`` the noise is
``(1 − w) g_i f + w g_{i+1} (f − 1)`` with the quintic fade ``w = 6f⁵ − 15f⁴ + 10f³``.
It is 0 at lattice points, C² in time, and lies in [−0.5, 0.5]. Octave ``o`` halves the
spacing and the amplitude. (PyPI's ``noise`` is a C extension last released in 2015;
``opensimplex`` has no 1-D noise; a ~30-line numpy version is clearer than either.)

The octave sum is divided by its peak possible amplitude, multiplied by a per-series gain
~ U(1, 3) and clipped to [−1, 1] before mapping onto [low, high], so episodes range from
gentle wandering to near bang-bang torques held for many steps.
"""

from __future__ import annotations

import numpy as np

ACTION_KINDS = ("perlin", "uniform", "mixed")

#: lattice spacing (steps between gradient points) of the first octave: log-uniform in this range
PERLIN_SCALE = (8.0, 80.0)
PERLIN_OCTAVES = 3
PERLIN_GAIN = (1.0, 3.0)


def _limits(low, high, du: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    low = np.atleast_1d(np.asarray(low, dtype=np.float64))
    high = np.atleast_1d(np.asarray(high, dtype=np.float64))
    if low.shape != high.shape or low.ndim != 1:
        raise ValueError(f"low and high must be 1-D of equal length, got {low.shape} and {high.shape}")
    if np.any(high < low):
        raise ValueError("every action limit needs low <= high")
    return low, high


def uniform_actions(rng: np.random.Generator, E: int, T: int, low, high) -> np.ndarray:
    """White actions ~ U(low, high), shape (E, T, du) with du = len(low)."""
    low, high = _limits(low, high)
    return rng.uniform(low, high, size=(E, T, low.size))


def perlin_noise(
    rng: np.random.Generator,
    n: int,
    T: int,
    scale: tuple[float, float] = PERLIN_SCALE,
    octaves: int = PERLIN_OCTAVES,
) -> np.ndarray:
    """``n`` independent series of 1-D Perlin noise, shape (n, T), normalised to [−1, 1]
    (peak amplitude). Series ``j`` has first-octave lattice spacing ``s_j`` steps, log-uniform
    in ``scale``, and a random phase."""
    if n == 0 or T == 0:
        return np.zeros((n, T))
    spacing = np.exp(rng.uniform(np.log(scale[0]), np.log(scale[1]), size=n))  # (n,)
    t = np.arange(T, dtype=np.float64)
    out = np.zeros((n, T))
    amp_total = 0.0
    for o in range(octaves):
        s = spacing / 2.0**o
        amp = 0.5**o
        p = t[None, :] * (1.0 / s)[:, None] + rng.uniform(0.0, 1.0, size=(n, 1))  # (n, T), >= 0
        i = p.astype(np.int64)  # floor, as p >= 0
        f = p - i
        n_lattice = int(i[:, -1].max()) + 2
        grad = rng.uniform(-1.0, 1.0, size=(n, n_lattice)).ravel()
        flat = i + (np.arange(n, dtype=np.int64) * n_lattice)[:, None]
        g0 = grad.take(flat) * f  # contribution of the left lattice point
        g1 = grad.take(flat + 1) * (f - 1.0)  # and of the right one
        w = f * f * f * (f * (6.0 * f - 15.0) + 10.0)
        out += amp * (g0 + w * (g1 - g0))
        amp_total += amp
    return out / (0.5 * amp_total)


def perlin_actions(rng: np.random.Generator, E: int, T: int, low, high) -> np.ndarray:
    """Smooth Perlin-noise actions within [low, high], shape (E, T, du); every episode and
    channel has its own time scale, phase and gain (see the module docstring)."""
    low, high = _limits(low, high)
    du = low.size
    noise = perlin_noise(rng, E * du, T)  # (E*du, T), in [-1, 1]
    gain = rng.uniform(PERLIN_GAIN[0], PERLIN_GAIN[1], size=(E * du, 1))
    unit = np.clip(gain * noise, -1.0, 1.0).reshape(E, du, T).transpose(0, 2, 1)
    return 0.5 * (low + high) + 0.5 * (high - low) * unit


def mixed_actions(rng: np.random.Generator, E: int, T: int, low, high) -> np.ndarray:
    """Each episode uniform or Perlin with probability 1/2, shape (E, T, du)."""
    low, high = _limits(low, high)
    use_perlin = rng.random(E) < 0.5
    out = uniform_actions(rng, E, T, low, high)
    k = int(use_perlin.sum())
    out[use_perlin] = perlin_actions(rng, k, T, low, high)
    return out


def make_actions(kind: str, rng: np.random.Generator, E: int, T: int, low, high) -> np.ndarray:
    """Actions of the named ``kind`` (``perlin``, ``uniform`` or ``mixed``), shape (E, T, du)."""
    makers = {"perlin": perlin_actions, "uniform": uniform_actions, "mixed": mixed_actions}
    if kind not in makers:
        raise ValueError(f"unknown action kind {kind!r}; choose one of {', '.join(ACTION_KINDS)}")
    return makers[kind](rng, E, T, low, high)


__all__ = ["ACTION_KINDS", "make_actions", "mixed_actions", "perlin_actions", "perlin_noise", "uniform_actions"]
