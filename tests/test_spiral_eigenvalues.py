"""The shipped spiral model identifies the system: from 30 observed steps of an unseen spiral its
continuous-time eigenvalue pair ``log(λ_d)/dt`` approximates ``eig(W)`` of that spiral.

Why the comparison is fair: the observations are min-max normalised per feature (an affine map)
and the latent is 2-D, so a model whose encoder is (close to) affine has ``F ≈ M W M⁻¹`` and
``eig(F) = eig(W)``; the frequency ``|Im μ|`` does not depend on the encoder at all for a smooth
conjugacy (it is the return time of a turn).

:func:`spiral_eigenvalue_metrics` is the analysis (also used to measure the models in the
model card): per held-out spiral the true pair ``eig(W)`` and the identified pair, compared by
the decay rate (``Re μ``, mean of the pair, 1/s) and the frequency (``|Im μ|``, rad/s), with two
baselines: the best constant guess (the median over the held-out spirals, an upper bound on what
a model that ignores the context could do) and the model's own answer for another spiral's
context (shuffled contexts).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vcnode.data.generate import GenerateConfig, generate_dataset
from vcnode.data.windows import CONTEXT
from vcnode.models.checkpoint import load_checkpoint
from vcnode.models.predictor import Predictor

REPO = Path(__file__).resolve().parents[1]
SPIRAL = REPO / "assets" / "models" / "spiral-vcnodeti"
#: held-out spirals of the test: a seed no training or other test uses
HELDOUT_SEED = 20250917
HELDOUT_SPIRALS = 500


def continuous_pair(eigenvalues: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete eigenvalue pairs ``(B, 2)`` complex -> ``(decay (B,), frequency (B,))`` of
    ``μ = log(λ)/dt``: the mean real part (1/s) and the largest ``|Im μ|`` (rad/s)."""
    mu = np.log(np.asarray(eigenvalues, dtype=np.complex128)) / dt
    return mu.real.mean(axis=1), np.abs(mu.imag).max(axis=1)


def true_pair(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """W flattened ``(B, 4)`` -> ``(decay (B,), frequency (B,))`` of ``eig(W)``."""
    ev = np.linalg.eigvals(np.asarray(params, dtype=np.float64).reshape(-1, 2, 2))
    return ev.real.mean(axis=1), np.abs(ev.imag).max(axis=1)


def _compare(decay: np.ndarray, freq: np.ndarray, true_decay: np.ndarray, true_freq: np.ndarray) -> dict[str, float]:
    osc = true_freq > 0.05  # relative frequency errors only where the spiral turns noticeably
    rel = np.abs(freq - true_freq)[osc] / true_freq[osc]
    return dict(
        freq_corr=float(np.corrcoef(freq, true_freq)[0, 1]) if freq.std() > 0 else 0.0,
        freq_median_rel_err=float(np.median(rel)),
        freq_mae=float(np.mean(np.abs(freq - true_freq))),
        decay_corr=float(np.corrcoef(decay, true_decay)[0, 1]) if decay.std() > 0 else 0.0,
        decay_mae=float(np.mean(np.abs(decay - true_decay))),
    )


def spiral_eigenvalue_metrics(predictor: Predictor, spirals: int = HELDOUT_SPIRALS, seed: int = HELDOUT_SEED,
                              offset: int = 0) -> dict[str, Any]:
    """Identify ``spirals`` fresh spirals (``generate_dataset`` with ``seed``, start mode default)
    from ``x[offset : offset+30]`` and compare ``log(λ_d)/dt`` with ``eig(W)``.

    Returns ``{"model": {...}, "constant": {...}, "shuffled": {...}, "spirals", "seed", "offset"}``;
    each entry has ``freq_corr`` (Pearson of |Im μ| against |Im eig W|), ``freq_median_rel_err``
    (median |Δω|/ω over spirals with ω > 0.05 rad/s), ``freq_mae`` (rad/s), ``decay_corr`` and
    ``decay_mae`` (1/s, of the mean real part). ``constant`` guesses the held-out median for every
    spiral; ``shuffled`` is the model's answer for the previous spiral's context."""
    ds = generate_dataset(GenerateConfig(system="spiral", episodes=spirals, steps=offset + CONTEXT + 1, seed=seed))
    x = ds.x[:, offset:offset + CONTEXT]
    u = ds.u[:, offset:offset + CONTEXT]
    true_decay, true_freq = true_pair(ds.params)
    decay, freq = continuous_pair(predictor.identify(x, u).eigenvalues, ds.dt)
    n = len(true_freq)
    const_decay = np.full(n, np.median(true_decay))
    const_freq = np.full(n, np.median(true_freq))
    return dict(
        spirals=spirals, seed=seed, offset=offset,
        model=_compare(decay, freq, true_decay, true_freq),
        constant=_compare(const_decay, const_freq, true_decay, true_freq),
        shuffled=_compare(np.roll(decay, 1), np.roll(freq, 1), true_decay, true_freq),
    )


#: what "approximates eig(W)" means here; the shipped model passes each with margin (its card's
#: ``eigenvalue_benchmark``), an untrained, a collapsed and the previous shipped model fail them
MIN_FREQ_CORR = 0.85
MAX_FREQ_MEDIAN_REL_ERR = 0.25
#: the frequency error against the best constant guess's
MAX_FREQ_MAE_RATIO = 0.5
#: rad/s-scale sanity of the decay: the pair is a slow spiral like W's (|Re| ~ 0.05 1/s), not a fast
#: decay (the previous shipped model: 0.58). The decay itself is NOT identified better than the
#: constant guess (correlation ~0.25): over 30 steps (2.6 s) a decay of 0.05 1/s shrinks the
#: radius by 12 %, and the non-linear encoder does not keep it exactly.
MAX_DECAY_MAE = 0.1


def failures(m: dict[str, Any]) -> list[str]:
    """The thresholds above that ``m`` (:func:`spiral_eigenvalue_metrics`) misses, as readable lines."""
    model, const = m["model"], m["constant"]
    out = []
    if not model["freq_corr"] > MIN_FREQ_CORR:
        out.append(f"frequency correlation {model['freq_corr']:.3f} <= {MIN_FREQ_CORR}")
    if not model["freq_median_rel_err"] < MAX_FREQ_MEDIAN_REL_ERR:
        out.append(f"median relative frequency error {model['freq_median_rel_err']:.3f} >= {MAX_FREQ_MEDIAN_REL_ERR}")
    if not model["freq_mae"] < MAX_FREQ_MAE_RATIO * const["freq_mae"]:
        out.append(f"frequency MAE {model['freq_mae']:.3f} not below {MAX_FREQ_MAE_RATIO} x the constant "
                   f"guess's {const['freq_mae']:.3f}")
    if not model["decay_mae"] < MAX_DECAY_MAE:
        out.append(f"decay MAE {model['decay_mae']:.3f} >= {MAX_DECAY_MAE}")
    return out


@pytest.fixture(scope="module")
def shipped() -> Predictor:
    return Predictor(load_checkpoint(SPIRAL))


@pytest.fixture(scope="module")
def metrics(shipped: Predictor) -> dict[str, Any]:
    return spiral_eigenvalue_metrics(shipped)


def test_identified_eigenvalues_approximate_those_of_the_true_W(metrics):
    """Held-out spirals: the identified frequency tracks |Im eig(W)| (correlation, median relative
    error, and far better than the best constant guess), and the pair is a slow spiral like W's."""
    assert failures(metrics) == [], metrics


def test_the_answer_comes_from_the_spirals_own_context(metrics):
    """Another spiral's context gives another spiral's frequency: shuffled, the identified
    frequencies no longer track eig(W) and their error is several times larger."""
    shuffled, model = metrics["shuffled"], metrics["model"]
    assert abs(shuffled["freq_corr"]) < 0.3, shuffled
    assert shuffled["freq_mae"] > 2.5 * model["freq_mae"], (shuffled, model)


def test_the_same_architecture_untrained_fails_the_thresholds(shipped):
    """The thresholds are not met by chance: the shipped configuration with fresh weights (two
    seeds) misses at least the frequency ones."""
    import dataclasses

    import torch

    from vcnode.models.registry import MODEL_KINDS

    for seed in (0, 1):
        torch.manual_seed(seed)
        model = MODEL_KINDS[shipped.loaded.kind][1](shipped.model.config)
        fresh = dataclasses.replace(shipped.loaded, model=model)
        found = failures(spiral_eigenvalue_metrics(Predictor(fresh), spirals=200))
        assert any("frequency correlation" in f for f in found), found
        assert any("median relative frequency error" in f for f in found), found


def test_eigenvalues_are_read_as_continuous_time_rates():
    """``continuous_pair`` inverts ``λ = exp(μ dt)``: the decay and frequency of a known pair."""
    dt = 0.1
    mu = np.array([[-0.05 + 0.3j, -0.05 - 0.3j], [-0.2 + 0.0j, -0.4 + 0.0j]])
    decay, freq = continuous_pair(np.exp(mu * dt), dt)
    np.testing.assert_allclose(decay, [-0.05, -0.3], atol=1e-9)
    np.testing.assert_allclose(freq, [0.3, 0.0], atol=1e-9)
    d_true, f_true = true_pair(np.array([[-0.05, 0.3, -0.3, -0.05]]))
    np.testing.assert_allclose([d_true[0], f_true[0]], [-0.05, 0.3], atol=1e-12)
