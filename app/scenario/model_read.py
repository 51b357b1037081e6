"""What every system's scenarios do alike, whatever the system: check an identification
request, read a window with the model (identify, predict the mean and the posterior band, the
posterior eigenvalues), and step one simulator as a closed loop's batched system of E = 1.

Shapes: T = window length, H = horizon, K = posterior samples, nx = observation size,
ns = state size; forces/torques (…, 1) in the system's units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from app.scenario.common import HORIZON, SOLVERS
from vcnode.models.predictor import Predictor
from vcnode.models.spectrum import posterior_eigenvalues


def check_identify_request(solver: str, samples: int) -> None:
    """Raise ``ValueError`` for a solver not in :data:`~app.scenario.common.SOLVERS` or K < 0."""
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    if samples < 0:
        raise ValueError(f"samples must be >= 0, got {samples}")


@dataclass
class ModelRead:
    """What the model made of one window (:func:`read_window`)."""

    ident: Any
    """the predictor's identification (``d_mean``, ``d_std``, ``A_d``, ``eigenvalues``; batch 1)"""
    pred_mean: np.ndarray
    """(H, nx) float64 predicted observations for the posterior-mean embedding"""
    pred_samples: np.ndarray
    """(K, H, nx) predicted observations for K posterior draws"""
    eigenvalue_samples: np.ndarray
    """(K, nz) complex eigenvalues of A_d per posterior draw"""
    t_ident: float
    """``time.perf_counter()`` after identifying, s"""
    t_pred: float
    """``time.perf_counter()`` after predicting, s"""


def read_window(predictor: Predictor, window_obs: np.ndarray, u_window: np.ndarray, x0: np.ndarray,
                u_future: np.ndarray, solver: str, samples: int, seed: int) -> ModelRead:
    """Identify from the window ``(T, nx)``, ``(T, 1)``, predict from ``x0 (nx,)`` under
    ``u_future (H, 1)`` for the mean embedding and ``samples`` posterior draws (seeded by
    ``seed``), and the eigenvalues of the same draws."""
    ident = predictor.identify(window_obs[None], u_window[None])
    t_ident = time.perf_counter()
    mean_pred = predictor.predict(window_obs[None], u_window[None], x0[None], u_future[None], samples=0, solver=solver)
    if samples > 0:
        sample_pred = predictor.predict(
            window_obs[None], u_window[None], x0[None], u_future[None], samples=samples, solver=solver, seed=seed
        )[:, 0]
    else:
        sample_pred = np.zeros((0, HORIZON, window_obs.shape[-1]))
    t_pred = time.perf_counter()
    eig_samples = posterior_eigenvalues(predictor, ident.d_mean[0], ident.d_std[0], samples, seed)
    return ModelRead(ident=ident, pred_mean=np.asarray(mean_pred[0, 0], dtype=np.float64),
                     pred_samples=np.asarray(sample_pred, dtype=np.float64), eigenvalue_samples=eig_samples,
                     t_ident=t_ident, t_pred=t_pred)


def step_one(sim: Any | None, exact_step: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
             state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
    """One closed-loop step of a single instance: ``state (1, ns)``, ``action (1, 1)``,
    ``params (1, P)`` (in the order of ``sim.set_params``) -> the new state ``(ns,)`` float64.
    ``sim`` None: ``exact_step`` (the system's batched equations) steps it. Raises
    ``ValueError`` for more than one instance."""
    if len(state) != 1:
        raise ValueError(f"a single simulator steps one instance, got {len(state)}")
    if sim is None:
        return np.asarray(exact_step(state, action, params)[0], dtype=np.float64)
    sim.set_params(*(float(v) for v in params[0]))
    sim.reset(np.asarray(state[0], dtype=np.float64))
    return np.asarray(sim.step(float(action[0, 0])), dtype=np.float64)


def identify_timings(t_start: float, t_sim: float, read: ModelRead, t_eig: float) -> dict[str, float]:
    """Wall-clock ms per stage of an identification (``time.perf_counter()`` marks, s):
    simulate, identify, predict, eigenvalues, total."""
    ms = 1000.0
    return {"simulate": (t_sim - t_start) * ms, "identify": (read.t_ident - t_sim) * ms,
            "predict": (read.t_pred - read.t_ident) * ms, "eigenvalues": (t_eig - read.t_pred) * ms,
            "total": (t_eig - t_start) * ms}
