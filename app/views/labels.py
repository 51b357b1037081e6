"""Words shared by every plot and text: the reference's label and the parameters a result ran with."""

from __future__ import annotations

#: the label of the true-dynamics reference in every MPC plot and text
REFERENCE_LABEL = "true dynamics (iLQR)"


def ran_with(g: float, m: float, l: float, seed: int, extra: str = "") -> str:  # noqa: E741
    """The parameters a result ran with, rounded: ``g = 10.0 m/s², m = 1.00 kg, l = 1.00 m, seed 0``."""
    return f"g = {g:.1f} m/s², m = {m:.2f} kg, l = {l:.2f} m, seed {seed}{extra}"
