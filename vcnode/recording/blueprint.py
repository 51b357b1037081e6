"""The Rerun blueprint of a vcnode recording, laid out like the browser explorer.

Left: the 3D pendulum (true, predicted, closed loop), the MuJoCo camera and the run card.
Right, in tabs: *Identification* (θ, θ̇ and torque over the window and the prediction),
*Eigenvalues* (the complex plane zoomed near λ = 1, where a pendulum's slow modes live, and
the run in words, numbers rounded) and *MPC* (θ from upright of the learned closed loop and
of the true-dynamics reference, torques, costs, the plan made at the current step and the
outcome in words). A recording that opens on ``mpc_step`` opens on the MPC tab; the
swing-up's plots have fixed, sensible y ranges (θ in [-π, π], τ in [-2, 2] N·m) and show the
whole episode. Views read the paths of
:mod:`vcnode.recording.layout`; time series views follow the active timeline: the
identification plots live on ``step``, the MPC plots on ``mpc_step`` and ``step`` (so they show
on the timeline a recording opens on); the MPC plan and pose follow ``mpc_step`` only.

The ``evaluate control --rrd`` and ``evaluate identify --rrd`` files get their own layouts
(:func:`build_eval_control_blueprint`, :func:`build_eval_identify_blueprint`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun.blueprint as rrb

from vcnode.recording import layout as L


#: the eigenvalue view's half width around its centre when nothing says otherwise
EIGEN_HALF = 0.35


def eigen_bounds(eigenvalues: Sequence[complex] | None = None) -> tuple[list[float], list[float]]:
    """(x range, y range) of the eigenvalue view: a square near λ = 1 that holds ``eigenvalues``
    (e.g. λ* and the true pair exp(±i ω₀ dt)); without them the default zoom (about ω ≤ 7 rad/s
    at dt = 0.05 s)."""
    focus = np.asarray([1.0 + 0j] if eigenvalues is None else [1.0 + 0j, *eigenvalues], dtype=np.complex128)
    focus = focus[np.isfinite(focus)]
    half = max(EIGEN_HALF if eigenvalues is None else 0.15, 1.25 * float(np.max(np.abs(focus - 1.0))))
    center = 1.0 - 0.6 * half
    return [center - half, center + half], [-half, half]


def _whole(timeline: str) -> rrb.VisibleTimeRange:
    return rrb.VisibleTimeRange(timeline, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())


def scene_column(view: rrb.Spatial3DView) -> rrb.Vertical:
    """The left column of an explorer recording: the 3D ``view``, the MuJoCo camera, the run card."""
    return rrb.Vertical(
        view,
        rrb.Spatial2DView(name="MuJoCo camera", origin=L.CAMERA),
        rrb.TextDocumentView(name="Run", origin=L.RUN_INFO),
        row_shares=[3, 2, 1],
    )


def eigen_tab(x_range: list[float], y_range: list[float]) -> rrb.Vertical:
    """The *Eigenvalues* tab: the complex plane over ``x_range`` × ``y_range`` and the run in words."""
    return rrb.Vertical(
        rrb.Spatial2DView(
            name="Eigenvalues of A_d near λ = 1 (Re, Im)",
            origin=L.EIGENVALUES,
            visual_bounds=rrb.VisualBounds2D(x_range=x_range, y_range=y_range),
        ),
        rrb.TextDocumentView(name="The run (rounded)", origin=L.IDENTIFY_SUMMARY),
        row_shares=[4, 1],
        name="Eigenvalues",
    )


def explorer_blueprint(scene: rrb.Vertical, identification: rrb.Vertical, eigen: rrb.Vertical, mpc: rrb.Vertical,
                       timeline: str) -> rrb.Blueprint:
    """``scene`` on the left, the three tabs on the right (the MPC tab active when ``timeline``
    is ``mpc_step``), the time panel on ``timeline``."""
    tabs = rrb.Tabs(identification, eigen, mpc, active_tab=2 if timeline == L.MPC_STEP else 0)
    return rrb.Blueprint(
        rrb.Horizontal(scene, tabs, column_shares=[2, 3]),
        rrb.TimePanel(timeline=timeline),
        collapse_panels=False,
    )


def build_blueprint(timeline: str = L.STEP, eigenvalues: Sequence[complex] | None = None) -> rrb.Blueprint:
    """The default layout; ``timeline`` is the one the time panel starts on (``mpc_step``: on
    the MPC tab too); ``eigenvalues``: the λ the eigenvalue view must hold (:func:`eigen_bounds`)."""
    scene = scene_column(rrb.Spatial3DView(
        name="Pendulum",
        origin=L.WORLD,
        eye_controls=rrb.EyeControls3D(position=(0.0, 4.5, 0.6), look_target=(0.0, 0.0, 0.0),
                                       eye_up=(0.0, 0.0, 1.0)),
    ))
    identification = rrb.Vertical(
        rrb.TimeSeriesView(name="θ (rad): window, prediction, truth", origin=L.THETA),
        rrb.TimeSeriesView(name="dθ/dt (rad/s)", origin=L.THETA_DOT),
        rrb.TimeSeriesView(name="torque (N·m)", origin=L.TORQUE),
        name="Identification",
    )
    eigen = eigen_tab(*eigen_bounds(eigenvalues))
    whole = [_whole(L.MPC_STEP), _whole(L.STEP)]
    mpc = rrb.Vertical(
        rrb.TimeSeriesView(name="θ from upright (rad): learned MPC, true dynamics (iLQR)", origin=L.MPC_PLOTS,
                           contents=[L.MPC_THETA_UP, L.MPC_REFERENCE_THETA_UP],
                           axis_y=rrb.ScalarAxis(range=(-3.3, 3.3)), time_ranges=whole),
        rrb.TimeSeriesView(name="torque (N·m): applied, iLQR", origin=L.MPC_PLOTS,
                           contents=[L.MPC_TORQUE, L.MPC_REFERENCE_TORQUE],
                           axis_y=rrb.ScalarAxis(range=(-2.2, 2.2)), time_ranges=whole),
        rrb.TimeSeriesView(name="cumulative cost: learned MPC, iLQR", origin=L.MPC_PLOTS,
                           contents=[L.MPC_COST_TOTAL, L.MPC_REFERENCE_COST_TOTAL], time_ranges=whole),
        rrb.TimeSeriesView(name="posterior width σ(d) of each step's identification", origin=L.MPC_PLOTS,
                           contents=[L.MPC_POSTERIOR_WIDTH], time_ranges=whole),
        rrb.Spatial3DView(name="plan at this step (x: steps ahead, z: θ rad, 0 = up / τ N·m)", origin=L.MPC_PLAN,
                          eye_controls=rrb.EyeControls3D(position=(12.0, -24.0, 0.0), look_target=(12.0, 0.0, 0.0),
                                                         eye_up=(0.0, 0.0, 1.0))),
        rrb.TextDocumentView(name="outcome", origin=L.MPC_OUTCOME),
        row_shares=[3, 2, 2, 2, 3, 2],
        name="MPC",
    )
    return explorer_blueprint(scene, identification, eigen, mpc, timeline)


def build_eval_control_blueprint(starts: Sequence[str], controllers: Sequence[str],
                                 instances: Sequence[int]) -> rrb.Blueprint:
    """Layout of an ``evaluate control --rrd`` file: the config and result table on the left;
    on the right one tab per start set with, per controller, θ (rad) of the recorded
    episodes (``instances``) over ``mpc_step``."""
    tabs = []
    for start in starts:
        views = [
            rrb.TimeSeriesView(
                name=f"{controller}: θ (rad, not wrapped: upright at multiples of 2π)",
                origin=L.eval_control_set(controller, start),
                contents=[L.eval_episode(controller, start, int(i), "theta") for i in instances],
                plot_legend=rrb.PlotLegend(visible=False),
            )
            for controller in controllers
        ]
        tabs.append(rrb.Vertical(*views, name=f"{start} starts"))
    return _eval_layout("Evaluation", L.EVAL_CONTROL_INFO, tabs, L.MPC_STEP)


def build_eval_identify_blueprint(windows: int, features: Sequence[str]) -> rrb.Blueprint:
    """Layout of an ``evaluate identify --rrd`` file: the config and RMSE table on the left;
    on the right one tab per recorded window with, per observation feature, the truth and
    every model's prediction over ``step``."""
    tabs = []
    for w in range(int(windows)):
        views = [
            rrb.TimeSeriesView(name=f"{feature}: truth and predictions", origin=f"{L.EVAL_IDENTIFY_WINDOWS}/{w}",
                               contents=[f"{L.eval_window_feature(w, feature)}/**"])
            for feature in features
        ]
        tabs.append(rrb.Vertical(*views, name=f"window {w}"))
    return _eval_layout("Benchmark", L.EVAL_IDENTIFY_INFO, tabs, L.STEP)


def _eval_layout(title: str, info_path: str, tabs: list, timeline: str) -> rrb.Blueprint:
    """The text document at ``info_path`` on the left, ``tabs`` on the right, the time panel on ``timeline``."""
    return rrb.Blueprint(
        rrb.Horizontal(rrb.TextDocumentView(name=title, origin=info_path), rrb.Tabs(*tabs), column_shares=[2, 3]),
        rrb.TimePanel(timeline=timeline),
        collapse_panels=False,
    )
