"""The cart-pole's results in words, rounded: the parameters, the training range, the
identification's numbers, the swing-up's counter and outcome beside the true-dynamics reference."""

from __future__ import annotations

import numpy as np

from app.scenario.cartpole_common import CARTPOLE_PARAMS, CARTPOLE_UNITS
from app.scenario.cartpole_identify import CartPoleIdentifyResult
from app.scenario.cartpole_reference import REFERENCE_LABELS
from app.scenario.cartpole_swing_up import CartPoleMPCProgress, CartPoleMPCResult

#: the reference the explorer runs beside the learned MPC, and its label
CARTPOLE_REFERENCE = "energy_lqr"
REFERENCE_LABEL = REFERENCE_LABELS[CARTPOLE_REFERENCE]
#: eigenvalues with |Im λ| above this count as oscillating
OSCILLATING = 1e-4


def cartpole_ran_with(params: dict[str, float], seed: int, extra: str = "") -> str:
    """``g = 9.8 m/s², m_cart = 1.00 kg, m_pole = 0.100 kg, l = 0.50 m, seed 0``."""
    return (f"g = {params['g']:.1f} m/s², m_cart = {params['m_cart']:.2f} kg, m_pole = {params['m_pole']:.3f} kg, "
            f"l = {params['l']:.2f} m, seed {seed}{extra}")


def cartpole_ood_markdown(in_distribution: dict[str, bool], limits: dict[str, tuple[float, float]]) -> str:
    """Which parameters lie outside the training range (empty when none)."""
    out = [name for name in CARTPOLE_PARAMS if not in_distribution.get(name, True)]
    if not out:
        return ""
    ranges = ", ".join(f"{n} trained on {limits[n][0]:g}–{limits[n][1]:g} {CARTPOLE_UNITS[n]}" for n in out)
    return f"**⚠ out of distribution:** {ranges}; the model has never seen such a cart-pole."


def cartpole_identify_markdown(r: CartPoleIdentifyResult) -> str:
    """The prediction's errors, the oscillating modes the model found beside the true pole's
    ω₀, and the time it took."""
    lam = np.asarray(r.eigenvalues, dtype=np.complex128)
    osc = [z for z in lam if z.imag > OSCILLATING and abs(z - 1.0) < 0.5]
    found = ", ".join(f"{abs(np.angle(z)) / r.dt:.2f}" for z in osc[:3]) or "none"
    return (f"prediction over 0.6 s: RMSE x **{r.rmse_x:.3f} m**, θ **{r.rmse_theta:.3f} rad**  \n"
            f"oscillating modes near λ = 1, ω = |arg λ|/dt: {found} rad/s · true pole ω₀ = "
            f"√(g / (l (4/3 − m_pole/(m_cart + m_pole)))) = **{r.pole_frequency:.2f} rad/s**  \n"
            f"identify {r.timings.get('identify', float('nan')):.0f} ms · predict "
            f"{r.timings.get('predict', float('nan')):.0f} ms · total {r.timings.get('total', float('nan')):.0f} ms")


def cartpole_returns(p: CartPoleMPCProgress, result: CartPoleMPCResult | None = None) -> str:
    """Both returns (minus the summed task cost) so far or whole, and their gap."""
    learned = -float(np.sum(p.costs))
    done = result is not None and p.k >= p.steps
    mark = (" ✓" if result.success else " ✗") if done and result is not None else ""
    text = f"return{'' if done else ' so far'}: learned MPC **{learned:.1f}**{mark}"
    ref = p.reference
    if ref is None:
        return text + f" · {REFERENCE_LABEL}: not available"
    n = min(p.k, len(ref.costs))
    best = -float(np.sum(ref.costs[:n]))
    ref_mark = (" ✓" if ref.success else " ✗") if done else ""
    gap = best - learned
    gap_text = f"cost of identifying **{gap:.1f}**" if gap >= 0 else f"learned MPC ahead by **{-gap:.1f}**"
    return text + f" · {REFERENCE_LABEL} **{best:.1f}**{ref_mark} · {gap_text}"


def cartpole_mpc_markdown(p: CartPoleMPCProgress, result: CartPoleMPCResult | None = None,
                          compute_s: list[float] | None = None) -> str:
    """The counter while the loop runs ("step k / 500"), the outcome once it is done."""
    per_step = ""
    if compute_s:
        per_step = f" · compute {1000.0 * float(np.median(compute_s)):.0f} ms/step (median)"
    phase = "excitation" if p.k < p.excitation_steps else "MPC"
    x = float(p.states[-1, 0]) if len(p.states) else 0.0
    head = (f"**step {p.k} / {p.steps}** · t = {p.k * p.dt:.2f} s · {phase} · x = {x:+.2f} m · running cost "
            f"{float(np.sum(p.costs)):.1f}{per_step}")
    returns = f"  \n{cartpole_returns(p, result)}" if p.k > p.excitation_steps else ""
    if result is None or p.k < p.steps:
        return head + returns
    verdict = "**✓ swung up and held**" if result.success else "**✗ not swung up**"
    track = "" if result.inside_track else " · the cart left the track"
    return f"{verdict} ({result.success_rule}){track} · total cost {result.total_cost:.1f}  \n{head}{returns}"
