"""Where a tab's panels sit: the lecture layout (plots large, side by side) or the compact one.

viser 1.1 docks panels at the window's edges. A tab has the main control panel (sliders,
buttons) and three plot panels: the window and the prediction on one time axis, the
eigenvalues, the MPC closed loop.

- **lecture** (the default when the tab is at least :data:`LECTURE_MIN_WIDTH` px wide): the
  controls docked left, two plot columns docked right (the prediction above the MPC, the
  eigenvalues beside them), the 3-D view the smaller part in between; at 1600 × 1000 every
  plot is on screen at once without scrolling.
- **compact**: the controls left, one narrower column of the three plot panels stacked on
  the right, the 3-D view larger.

Plot heights (px) per layout are in :data:`HEIGHTS`, scaled by the presentation scale; the
cart-pole's plots (``cp_*``) sit in the same panels as the pendulum's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: a tab at least this wide (px, the 3-D canvas when it connects) starts in the lecture layout
LECTURE_MIN_WIDTH = 1400

#: panel widths (px) per layout
WIDTHS = {"lecture": {"controls": 320, "prediction": 540, "eigen": 380},
          "compact": {"controls": 300, "prediction": 420}}

#: plot heights (px) per layout at scale 1
HEIGHTS = {"lecture": {"timeline": 170, "torque": 100, "theta_dot": 170, "eigen": 330, "mpc": 215, "mpc_torque": 100,
                       "cost": 150, "posterior": 130},
           "compact": {"timeline": 170, "torque": 70, "theta_dot": 140, "eigen": 250, "mpc": 170, "mpc_torque": 75,
                       "cost": 120, "posterior": 115}}
#: the cart-pole's plots (its panels take the pendulum's places: :class:`Panels`, :func:`apply`)
HEIGHTS["lecture"].update(cp_theta=120, cp_x=90, cp_force=70, cp_mpc_theta=125, cp_mpc_x=90, cp_mpc_force=70,
                          cp_cost=150)
HEIGHTS["compact"].update(cp_theta=120, cp_x=85, cp_force=65, cp_mpc_theta=120, cp_mpc_x=85, cp_mpc_force=65,
                          cp_cost=120)


@dataclass
class Panels:
    """The three plot panels of a tab (viser ``PanelHandle``s); the cart-pole's plots go into
    the same panels (one system's plots are visible at a time)."""

    prediction: Any
    eigen: Any
    mpc: Any


def starts_in_lecture(canvas_width: int) -> bool:
    """The layout a tab of this width (px) starts in."""
    return int(canvas_width) >= LECTURE_MIN_WIDTH


def plot_height(layout: str, plot: str, scale: float = 1.0) -> int:
    """Height (px) of ``plot`` in ``layout`` at ``scale`` (taller by half the scale's growth)."""
    return int(round(HEIGHTS[layout][plot] * (1.0 + 0.25 * (scale - 1.0))))


def apply(gui: Any, panels: Panels, lecture: bool) -> None:
    """Dock the control panel and the plot panels for the lecture or the compact layout."""
    main = gui.main_panel
    if lecture:
        w = WIDTHS["lecture"]
        main.dock_left()
        main.set_width(w["controls"])
        panels.eigen.dock_right()  # the outer column, at the right edge
        panels.eigen.set_width(w["eigen"])
        panels.prediction.dock_right()  # the inner column
        panels.prediction.set_width(w["prediction"])
        panels.mpc.dock_below(panels.prediction)
    else:
        w = WIDTHS["compact"]
        main.dock_left()
        main.set_width(w["controls"])
        panels.prediction.dock_right()
        panels.prediction.set_width(w["prediction"])
        panels.eigen.dock_below(panels.prediction)
        panels.mpc.dock_below(panels.eigen)
