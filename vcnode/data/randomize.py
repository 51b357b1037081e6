"""Domain randomisation of physical parameters.

Each parameter is drawn independently from ``N(nominal, (0.3 · nominal)²)`` (the paper's
"standard deviation of 30 % from the mean values") and redrawn until it lies within
``[0.4, 1.6] · nominal`` (a truncated normal by rejection, so no draw is ever negative or
absurd). That is ``distribution="normal"``, the default and the paper's.

``distribution="uniform"`` draws each parameter uniformly over the same ``[0.4, 1.6] ·
nominal``. It puts more instances at the ends of the range. Measured on 200,000 pendulum draws
(normal against uniform): 7.2 % against 16.7 % of g below 0.6 · nominal; g/l below 5 rad²/s²
(slow pendulums) 4.6 % against 11.1 %, above 20 (fast ones) 4.5 % against 11.0 %. Training
data drawn this way covers the slow and fast pendulums that the evaluation's truncated normal
also draws, where a model trained on the normal alone controls worst. (What fine-tuning on
such data did: ``docs/experiments/2026-12-16-expert-and-uniform-fine-tunes.md``.)

Systems whose parameters are not "nominal ± spread" bring their own sampler: any
system with a ``sample_params(rng, n)`` method (the spiral, whose parameters are a random
matrix W) is asked for its parameters instead.
"""

from __future__ import annotations

import numpy as np

from vcnode.systems.base import System

#: relative standard deviation of each parameter around its nominal value
REL_STD = 0.3
#: accepted interval, as multiples of the nominal value
TRUNCATE = (0.4, 1.6)
#: how parameters are spread over ``TRUNCATE``: the paper's truncated normal, or uniform
DISTRIBUTIONS = ("normal", "uniform")


def _interval(nominal: np.ndarray, bounds: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``, each (P,): ``bounds · nominal`` ordered, so negative nominals work too."""
    return np.minimum(bounds[0] * nominal, bounds[1] * nominal), np.maximum(bounds[0] * nominal, bounds[1] * nominal)


def truncated_normal_around(
    nominal: np.ndarray,
    n: int,
    rng: np.random.Generator,
    rel_std: float = REL_STD,
    bounds: tuple[float, float] = TRUNCATE,
) -> np.ndarray:
    """Draw ``n`` parameter vectors, shape (n, P), each entry ~ N(nominal, rel_std·|nominal|)
    redrawn until within ``[bounds[0], bounds[1]] · nominal`` (interval ordered for negative
    nominals; a zero nominal gives exactly zero)."""
    if n < 0:
        raise ValueError(f"n must be non-negative, got {n}")
    nominal = np.asarray(nominal, dtype=np.float64).reshape(-1)
    lo, hi = _interval(nominal, bounds)
    std = rel_std * np.abs(nominal)
    out = rng.normal(nominal, std, size=(n, nominal.size))
    bad = (out < lo) | (out > hi)
    while bad.any():
        cols = np.nonzero(bad)[1]
        out[bad] = rng.normal(nominal[cols], std[cols])
        bad = (out < lo) | (out > hi)
    return out


def uniform_around(nominal: np.ndarray, n: int, rng: np.random.Generator,
                   bounds: tuple[float, float] = TRUNCATE) -> np.ndarray:
    """Draw ``n`` parameter vectors, shape (n, P), each entry uniform over
    ``[bounds[0], bounds[1]] · nominal`` (interval ordered for negative nominals)."""
    if n < 0:
        raise ValueError(f"n must be non-negative, got {n}")
    nominal = np.asarray(nominal, dtype=np.float64).reshape(-1)
    return rng.uniform(*_interval(nominal, bounds), size=(n, nominal.size))


def sample_params(system: System, n: int, rng: np.random.Generator, distribution: str = "normal") -> np.ndarray:
    """Randomised parameters for ``n`` instances of ``system``, shape (n, P) in the order of
    ``system.param_names``, spread by ``distribution`` (one of :data:`DISTRIBUTIONS`; see the
    module docstring). Uses the system's own ``sample_params(rng, n)`` when it has one, which
    only the default ``"normal"`` may ask for; raises ``ValueError`` otherwise."""
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"unknown parameter distribution {distribution!r}; choose one of {', '.join(DISTRIBUTIONS)}")
    own = getattr(system, "sample_params", None)
    if callable(own):
        if distribution != "normal":
            raise ValueError(f"{type(system).__name__} draws its parameters its own way; "
                             f"distribution {distribution!r} does not apply to it")
        return np.asarray(own(rng, n), dtype=np.float64)
    if distribution == "uniform":
        return uniform_around(system.nominal, n, rng)
    return truncated_normal_around(system.nominal, n, rng)


__all__ = ["DISTRIBUTIONS", "REL_STD", "TRUNCATE", "sample_params", "truncated_normal_around", "uniform_around"]
