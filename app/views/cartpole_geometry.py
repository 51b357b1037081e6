"""The 3-D cart-pole described by numbers, as ``assets/cartpole.xml`` builds it (metres).

Coordinates: z up, the cart slides along x, the pole swings in the x-z plane about the hinge
axis +y, θ = 0 upright, a positive θ leans it towards +x. The hinge sits
:data:`PIVOT_OFFSET` from the cart's centre (in front of it, towards the camera on −y); the
pole of half-length l has its tip ``2 l`` from the hinge. ``MujocoCartPoleSim.pose()`` gives the
same positions (checked in ``tests/test_cartpole_explorer.py``).
"""

from __future__ import annotations

import numpy as np

from app.views.geometry import rod_wxyz

#: the hinge relative to the cart's centre, m
PIVOT_OFFSET = np.array([0.0, -0.12, 0.0])
#: the cart's box (full sizes along x, y, z), m
CART_SIZE = (0.4, 0.16, 0.2)
#: the pole's drawn thickness (the capsule's diameter), m
POLE_WIDTH = 0.06
#: the rail: its centre and full sizes, m (the track ±2.4 m)
RAIL_CENTER = (0.0, 0.05, -0.12)
RAIL_SIZE = (4.8, 0.04, 0.04)

__all__ = ["CART_SIZE", "PIVOT_OFFSET", "POLE_WIDTH", "RAIL_CENTER", "RAIL_SIZE", "cart_position", "pivots",
           "pole_tips", "pole_wxyz"]


def cart_position(x: float) -> tuple[float, float, float]:
    """The cart's centre (m) at position x (m)."""
    return (float(x), 0.0, 0.0)


def pole_wxyz(theta: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) turning the pole's +z by θ (rad) about +y."""
    return rod_wxyz(theta)


def pivots(x: np.ndarray) -> np.ndarray:
    """Hinge positions (T, 3) for cart positions x (T,) m."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    return np.stack([x, np.full_like(x, PIVOT_OFFSET[1]), np.full_like(x, PIVOT_OFFSET[2])], axis=1)


def pole_tips(x: np.ndarray, theta: np.ndarray, half_length: float) -> np.ndarray:
    """The pole's free end (T, 3) in m for cart positions x (T,), angles θ (T,) rad and half-length l (m)."""
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    length = 2.0 * float(half_length)
    return pivots(x) + np.stack([length * np.sin(theta), np.zeros_like(theta), length * np.cos(theta)], axis=1)
