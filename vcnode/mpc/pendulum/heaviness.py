"""How heavy the identified latent model thinks a pendulum is.

For the pendulum ``θ̈ = 3g/(2l)·sin θ + 3u/(m·l²)`` (θ from upright), the ratio of the speed
gravity adds at horizontal to the speed a torque ``u`` adds is ``(m·g·l/2) / u``: the gravity
torque the torque limit has to beat. :func:`identified_gravity_torque` reads that ratio off one
step of the identified latent system ``z' = A z + B u + o`` from the two horizontal states,
decoded, and :func:`identified_gravity_acceleration` gravity's acceleration there: both use the
learned model and nothing else. How well they track the truth:
``benchmarks/bench_identified_weight.py``.
"""

from __future__ import annotations

import numpy as np

#: the two horizontal states (cos θ, sin θ, θ̇) of the pendulum's observation
HORIZONTAL = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])


def _horizontal_response(model, A: np.ndarray, B: np.ndarray, o: np.ndarray,
                         torque: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of the systems from the two horizontal states at rest, decoded: gravity's change
    of θ̇ away from upright ``(E, 2)`` and the change ``torque`` N·m makes ``(E, 2)``, rad/s."""
    A, B, o = (np.asarray(m, dtype=np.float64) for m in (A, B, o))
    E = len(A)
    z = np.asarray(model.encode(HORIZONTAL), dtype=np.float64)  # (2, nz)
    free = np.einsum("eij,sj->esi", A, z) + o[:, None]  # (E, 2, nz): one step, no torque
    push = B[:, None, :, 0] * torque
    states = np.concatenate([free, free + push, free - push], axis=1).reshape(E * 6, -1)
    speed = np.asarray(model.decode(states.astype(np.float32)), dtype=np.float64)[:, 2].reshape(E, 3, 2)
    return speed[:, 0] * HORIZONTAL[:, 1], (speed[:, 1] - speed[:, 2]) / 2.0


def identified_gravity_torque(model, A: np.ndarray, B: np.ndarray, o: np.ndarray,
                              torque: float = 2.0) -> np.ndarray:
    """Identified gravity torque ``(E,)`` in N·m of the systems ``A (E, nz, nz)``,
    ``B (E, nz, 1)``, ``o (E, nz)``: ``torque`` times gravity's one-step change of θ̇ at
    horizontal (pulling away from upright, from rest) over the change ``torque`` N·m makes,
    averaged over both sides. ``model`` has ``encode (N, 3) -> (N, nz)`` and
    ``decode (N, nz) -> (N, 3)``. A system whose torque does not speed the pendulum up gives NaN."""
    gravity, gain = _horizontal_response(model, A, B, o, torque)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(gain > 0, torque * gravity / gain, np.nan)
    return ratio.mean(axis=1)


def identified_gravity_acceleration(model, A: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Identified angular acceleration of gravity at horizontal ``(E,)``, rad/s² (the truth:
    ``3g/(2l)``), of the systems ``A (E, nz, nz)``, ``o (E, nz)`` (no torque, so no ``B``):
    gravity's one-step change of θ̇ there, averaged over both sides, over the model's step
    ``model.dt``. NaN where it does not pull away from upright."""
    A = np.asarray(A, dtype=np.float64)
    gravity, _ = _horizontal_response(model, A, np.zeros((*A.shape[:2], 1)), o, 0.0)
    accel = gravity.mean(axis=1) / float(model.dt)
    return np.where(accel > 0, accel, np.nan)


__all__ = ["HORIZONTAL", "identified_gravity_acceleration", "identified_gravity_torque"]
