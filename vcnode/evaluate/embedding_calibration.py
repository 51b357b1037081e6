"""Measure a model's embedding calibration (``vcnode-app calibrate``).

On ``instances`` randomised pendulums (:func:`vcnode.evaluate.control.draw_instances` at
``seed``), once from Gymnasium's starts and once hanging down, closed-loop episodes of 200
steps are run: the evaluation's 30-step energy-pumping excitation, then energy shaping + LQR
on the true parameters (:class:`vcnode.mpc.energy_lqr.EnergyLQRController`), so that the
windows are what a swing-up and a hold produce. The model identifies from the 30-step windows
ending at steps 30, 35, ..., 165 of every episode; each window's ``d_mean`` goes to ``held``
when the observation that follows it (the current state when a controller identifies from
that window) has cos θ above ``max_cos``, else to ``away``; the two means are the
calibration (:class:`vcnode.models.embedding_calibration.EmbeddingCalibration`). The
reference controller only makes data, like a data generator; the planner that uses the
calibration (:mod:`vcnode.mpc.pendulum.embedding_shift`) still plans with the learned model alone.
"""

from __future__ import annotations

import numpy as np

from vcnode.evaluate.control import draw_instances
from vcnode.models.embedding_calibration import EmbeddingCalibration
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.energy_lqr import EnergyLQRController
from vcnode.mpc.excitation import EXCITATION_STEPS, make_excitation

#: window ends (steps) that are identified in every episode
WINDOW_ENDS = tuple(range(30, 166, 5))


def calibrate_embedding(predictor, system, instances: int = 300, seed: int = 910, max_cos: float = 0.98,
                        command: str = "") -> EmbeddingCalibration:
    """The calibration of ``predictor`` (a :class:`vcnode.models.predictor.Predictor`) on the
    family ``system`` (the ``pendulum`` kind: observations ``(cos θ, sin θ, θ̇)``); see the
    module docstring. Deterministic for a given ``seed``."""
    if system.name not in ("pendulum", "mujoco-pendulum"):
        raise ValueError(f"calibration runs pendulum swing-ups; {system.name!r} is not a pendulum system")
    if instances < 1:
        raise ValueError(f"instances must be at least 1, got {instances}")
    history = EXCITATION_STEPS
    means, held = [], []
    for start in ("gym", "down"):
        params, starts, _ = draw_instances(system, instances, seed, history)
        ep = run_batch(system, params, starts[start], EnergyLQRController(params), steps=200,
                       excitation=make_excitation("pump", instances, 0, history), history=history)
        obs = np.stack([np.cos(ep.theta), np.sin(ep.theta), ep.state[..., 1]], axis=-1)
        for t in WINDOW_ENDS:
            means.append(predictor.identify(obs[:, t - history:t], ep.u[:, t - history:t]).d_mean)
            held.append(obs[:, t, 0] > max_cos)
    d = np.concatenate(means).astype(np.float32)
    up = np.concatenate(held)
    if up.all() or not up.any():
        raise ValueError("calibration needs windows both held near upright and away from it; got only one kind")
    provenance = {"command": command, "system": system.name, "instances": instances, "seed": seed,
                  "starts": ["gym", "down"], "controller": "energy_lqr (true parameters)", "excitation": "pump",
                  "window_ends": [WINDOW_ENDS[0], WINDOW_ENDS[-1], WINDOW_ENDS[1] - WINDOW_ENDS[0]],
                  "windows_held": int(up.sum()), "windows_away": int((~up).sum())}
    return EmbeddingCalibration(held=d[up].mean(axis=0), away=d[~up].mean(axis=0), max_cos=max_cos, provenance=provenance)


__all__ = ["WINDOW_ENDS", "calibrate_embedding"]
