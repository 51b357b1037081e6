"""The identification in words, rounded: the frequency, the timings and the training range."""

from __future__ import annotations

import numpy as np

from app.scenario import WINDOW, IdentifyResult
from app.views.identify import window_oscillates


def frequency_markdown(r: IdentifyResult) -> str:
    """Identified vs true frequency, rounded; "not defined" when the window is no swing."""
    true = r.true_frequency
    true_txt = f"true small-angle ω₀ = √(3g/2l) = **{true:.2f} rad/s**"
    if not window_oscillates(r):
        return (f"identified ω: **not defined**: the window is not a swing (the rod passes over the top "
                f"or never turns back), so no frequency is measured.  \n{true_txt}")
    if r.identified_frequency is None:
        return f"identified ω: **none**: every eigenvalue is real (no oscillating mode).  \n{true_txt}"
    w = r.identified_frequency
    lam = r.dominant_eigenvalue
    lam_txt = "" if lam is None else f"  \nλ* = {lam.real:.3f} {'+' if lam.imag >= 0 else '−'} {abs(lam.imag):.3f}i, |λ*| = {abs(lam):.3f}"
    return f"identified ω = **{w:.2f} rad/s** ({100.0 * (w - true) / true:+.0f} %)  \n{true_txt}{lam_txt}"


def posterior_markdown(r: IdentifyResult) -> str:
    """The posterior's width in words, rounded: the window length the model read, the mean
    posterior std of d and the spread of the eigenvalue cloud."""
    width = "n/a" if not np.isfinite(r.posterior_width) else f"{r.posterior_width:.3f}"
    spread = "no samples (K = 0)" if not np.isfinite(r.eigenvalue_spread) else f"{r.eigenvalue_spread:.4f}"
    return (f"identified from the last **{r.window_length} of {WINDOW}** steps · posterior width: mean σ(d) = "
            f"**{width}** · eigenvalue cloud spread (RMS |λ − λ̄|) {spread}")


def timing_markdown(r: IdentifyResult) -> str:
    """Stage timings (ms) and the prediction error, rounded."""
    t = r.timings
    return (f"RMSE θ over 30 steps: **{r.rmse_theta:.2f} rad** · identify {t.get('identify', 0):.0f} ms · "
            f"predict ({r.solver}, K = {r.samples}) {t.get('predict', 0):.0f} ms · total {t.get('total', 0):.0f} ms")


def ood_markdown(in_distribution: dict[str, bool], training: dict[str, tuple[float, float]]) -> str:
    """A warning naming the parameters outside the training range, or a note that all are in."""
    out = [name for name, ok in in_distribution.items() if not ok]
    if not out:
        return "in distribution: every parameter inside the training range (0.4–1.6 × nominal)"
    names = ", ".join(f"{n} (trained on {training[n][0]:g}–{training[n][1]:g})" for n in out)
    return f"**⚠ out of distribution**: {names}. The model never saw such a pendulum: expect worse predictions."
