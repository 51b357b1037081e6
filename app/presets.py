"""Guided presets for a lecture: named pendulums, each with one line of what to notice.

Every preset is a point inside the explorer's allowed limits (:data:`app.limits.PARAM_LIMITS`);
five lie inside the training range (0.4–1.6 × nominal) and two outside it, where the model
has never seen such a pendulum and its identification visibly fails (the prediction leaves
the truth, the identified ω misses the true one). "Unknown planet" draws g, m, l uniformly
inside the training range from its own seed, so a class can guess g from the identified ω
(ω₀ = √(3g/2l), so g ≈ 2 l ω² / 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.limits import PARAM_LIMITS, TRAINING_LIMITS


@dataclass(frozen=True)
class Preset:
    """g (m/s²), m (kg), l (m), the excitation seed and what a student should notice."""

    name: str
    g: float
    m: float
    l: float  # noqa: E741
    seed: int
    notice: str
    in_training_range: bool = True


PRESETS: tuple[Preset, ...] = (
    Preset("nominal", 10.0, 1.0, 1.0, 0,
           "The prediction (orange) follows the truth (green) for the whole 1.5 s; λ* sits on the true pair."),
    Preset("heavy", 10.0, 1.6, 1.0, 0,
           "Mass does not change the swing frequency (ω₀ = √(3g/2l)), but the same torques move the rod less."),
    Preset("short & fast", 10.0, 1.0, 0.45, 0,
           "A short rod swings faster: λ* turns further round the circle per step (ω₀ ≈ 5.8 rad/s)."),
    Preset("Moon-ish", 4.0, 1.0, 1.0, 0,
           "The weakest gravity trained on: a slow swing, λ* close to 1; the torques dominate the motion."),
    Preset("unknown planet", 10.0, 1.0, 1.0, 0,
           "Random g, m, l inside the training range: read ω off the eigenvalues and guess g ≈ 2 l ω² / 3.",
           ),
    Preset("real Moon ✗", 2.0, 1.0, 1.0, 0,
           "Out of range (g = 2, trained on 4–16): the model assumes a stronger pull; watch the prediction drift.",
           in_training_range=False),
    Preset("Jupiter, tiny rod ✗", 20.0, 0.4, 0.2, 0,
           "Far out of range (g = 20, l = 0.2): ω₀ ≈ 12 rad/s, faster than any training pendulum; the fit fails.",
           in_training_range=False),
)

NAMES = tuple(p.name for p in PRESETS)


def preset(name: str, draw: int = 0) -> Preset:
    """The preset called ``name``; "unknown planet" is drawn with ``draw`` as its seed."""
    for p in PRESETS:
        if p.name == name:
            if p.name == "unknown planet":
                return unknown_planet(draw)
            return p
    raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(NAMES)}")


def unknown_planet(draw: int) -> Preset:
    """g, m, l uniform in the training range (rounded to the sliders' steps: 0.1, 0.01, 0.01), seeded by ``draw``."""
    rng = np.random.default_rng(int(draw))
    values = {}
    for name, digits in (("g", 1), ("m", 2), ("l", 2)):
        lo, hi = TRAINING_LIMITS[name]
        values[name] = round(float(rng.uniform(lo, hi)), digits)
    base = next(p for p in PRESETS if p.name == "unknown planet")
    return Preset(base.name, values["g"], values["m"], values["l"], 0, base.notice)


def check_presets() -> None:
    """Every preset within the allowed limits, and its training-range flag true to the limits."""
    for p in PRESETS:
        for name in ("g", "m", "l"):
            lo, hi = PARAM_LIMITS[name]
            if not lo <= getattr(p, name) <= hi:
                raise ValueError(f"preset {p.name!r}: {name} = {getattr(p, name)} outside {lo}–{hi}")
        inside = all(TRAINING_LIMITS[n][0] <= getattr(p, n) <= TRAINING_LIMITS[n][1] for n in ("g", "m", "l"))
        if inside != p.in_training_range:
            raise ValueError(f"preset {p.name!r}: in_training_range says {p.in_training_range}, limits say {inside}")
