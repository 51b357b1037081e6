"""The swing-up in words: the counter while it runs, the outcome, both returns and their gap."""

from __future__ import annotations

import numpy as np

from app.scenario import MPCProgress, MPCResult, ReferenceResult
from app.views.labels import REFERENCE_LABEL


def returns_markdown(p: MPCProgress, result: MPCResult | None = None) -> str:
    """Both returns (Gymnasium's: minus the summed stage cost, rounded to 0.1): the learned
    MPC's and the true-dynamics reference's, so far (up to step k) or of the whole episode,
    and their difference, the cost of identifying."""
    learned = -float(np.sum(p.costs))
    ref: ReferenceResult | None = p.reference
    done = result is not None and p.k >= p.steps
    so_far = "" if done else " so far"
    mark = lambda ok: " ✓" if ok else " ✗"  # noqa: E731
    text = f"return{so_far}: learned MPC **{learned:.1f}**{mark(result.success) if done else ''}"
    if ref is None:
        return text + f" · {REFERENCE_LABEL}: computing…" if not done else text + f" · {REFERENCE_LABEL}: not available"
    n = min(p.k, len(ref.costs))
    best = -float(np.sum(ref.costs[:n]))
    return text + f" · {REFERENCE_LABEL} **{best:.1f}**{mark(ref.success) if done else ''} · {gap_markdown(best - learned)}"


def gap_markdown(gap: float) -> str:
    """The reference's return minus the learned one: the cost of identifying, or, when the
    learned MPC did better (iLQR plans locally, it is no optimum), by how much."""
    if gap >= 0:
        return f"cost of identifying **{gap:.1f}**"
    return f"learned MPC ahead by **{-gap:.1f}** (iLQR plans locally: no optimum)"


def mpc_markdown(p: MPCProgress, result: MPCResult | None = None, compute_s: list[float] | None = None) -> str:
    """The counter while the loop runs ("step k / 200"), the outcome once it is done; both
    returns (:func:`returns_markdown`) once the controller acts."""
    running = float(np.sum(p.costs))
    per_step = ""
    if compute_s:
        per_step = f" · compute {1000.0 * float(np.median(compute_s)):.0f} ms/step (median)"
    phase = "excitation" if p.k < p.excitation_steps else "MPC"
    head = f"**step {p.k} / {p.steps}** · t = {p.k * p.dt:.2f} s · {phase} · running cost {running:.1f}{per_step}"
    returns = f"  \n{returns_markdown(p, result)}" if p.k > p.excitation_steps else ""
    if result is None or p.k < p.steps:
        return head + returns
    verdict = "**✓ swung up and held**" if result.success else "**✗ not swung up**"
    return f"{verdict} ({result.success_rule}) · total cost {result.total_cost:.1f}  \n{head}{returns}"
