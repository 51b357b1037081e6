"""Planning stages longer than one control step: the identified system held over ``k`` steps.

With a stage of ``k`` control steps and the control held over it (zero-order hold, "move
blocking"), the stage system of a discrete ``z' = A z + B u + o`` is

    A_k = A^k,   B_k = (Σ_{i<k} A^i) B,   o_k = (Σ_{i<k} A^i) o,

so a horizon of H stages looks ``k·H`` control steps ahead for the price of an H-stage QP. A
system whose control period is short for its motion (the cart-pole's 0.02 s) can then plan as
far ahead as one with a longer period (the pendulum's 0.05 s) does.
"""

from __future__ import annotations

import numpy as np


def held_system(A: np.ndarray, B: np.ndarray, o: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A_k (E,nz,nz), B_k (E,nz,nu), o_k (E,nz))`` of ``A (E,nz,nz)``, ``B (E,nz,nu)``, ``o (E,nz)``
    held over ``k ≥ 1`` steps (``k = 1``: unchanged)."""
    if k < 1:
        raise ValueError(f"a stage holds at least 1 step, got {k}")
    if k == 1:
        return A, B, o
    power = np.broadcast_to(np.eye(A.shape[-1]), A.shape).copy()  # A^i
    total = power.copy()  # Σ_{j≤i} A^j
    for _ in range(k - 1):
        power = power @ A
        total += power
    # now power = A^(k-1) and total = Σ_{i<k} A^i
    return power @ A, total @ B, np.einsum("eij,ej->ei", total, o)


__all__ = ["held_system"]
