"""Pure functions from scenario results to what the explorer draws (no viser objects here).

Plots are uPlot data tuples ``(x, y1, y2, …)`` of 1-D float arrays plus their series, axes
and scales (colours and fonts from :mod:`app.plot_style`); the scene is described by rod
angles and tip paths in metres. Keeping this apart from :mod:`app.tab` makes every number on
screen testable without a browser.

- :mod:`app.views.lines`: wrapped angles, lines cut where they wrap, one shared x;
- :mod:`app.views.geometry`: the rod's orientation and tip positions in the 3-D scene;
- :mod:`app.views.labels`: the reference's label, the parameters a result ran with;
- :mod:`app.views.identify` and :mod:`app.views.identify_text`: the identification's plots
  and words;
- :mod:`app.views.swing_up` and :mod:`app.views.swing_up_text`: the swing-up's plots and words;
- :mod:`app.views.posterior_plot`: the posterior's width over a swing-up;
- :mod:`app.views.cost_plot`: the swing-up's cost plot, the same for every system;
- the cart-pole's (imported by their module names, not re-exported here):
  :mod:`app.views.cartpole_identify`, :mod:`app.views.cartpole_swing_up`,
  :mod:`app.views.cartpole_text` and :mod:`app.views.cartpole_geometry`.
"""

from app.views.geometry import GHOST_STEPS, rod_wxyz, tips
from app.views.identify import (
    eigen_legend,
    eigen_plot,
    placeholder_identify,
    theta_dot_legend,
    theta_dot_plot,
    timeline_legend,
    timeline_plot,
    torque_legend,
    torque_strip,
    window_oscillates,
)
from app.views.identify_text import frequency_markdown, ood_markdown, posterior_markdown, timing_markdown
from app.views.labels import REFERENCE_LABEL, ran_with
from app.views.lines import (
    MPC_PIECES,
    PIECES,
    TWO_PI,
    merge,
    now_line,
    pieces,
    pieces_series,
    wrap_hanging,
    wrap_upright,
)
from app.views.posterior_plot import posterior_width_legend, posterior_width_plot
from app.views.swing_up import (
    cost_legend,
    cost_plot,
    empty_progress,
    mpc_legend,
    mpc_plot,
    mpc_progress,
    mpc_torque_legend,
    mpc_torque_plot,
    reference_upto,
)
from app.views.swing_up_text import gap_markdown, mpc_markdown, returns_markdown

__all__ = [
    "GHOST_STEPS", "MPC_PIECES", "PIECES", "REFERENCE_LABEL", "TWO_PI",
    "cost_legend", "cost_plot", "eigen_legend", "eigen_plot", "empty_progress", "frequency_markdown", "gap_markdown",
    "merge", "mpc_legend", "mpc_markdown", "mpc_plot", "mpc_progress", "mpc_torque_legend", "mpc_torque_plot",
    "now_line", "ood_markdown", "pieces", "pieces_series", "placeholder_identify", "posterior_markdown",
    "posterior_width_legend", "posterior_width_plot", "ran_with", "reference_upto",
    "returns_markdown", "rod_wxyz", "theta_dot_legend", "theta_dot_plot", "timeline_legend", "timeline_plot",
    "timing_markdown", "tips", "torque_legend", "torque_strip", "window_oscillates", "wrap_hanging", "wrap_upright",
]
