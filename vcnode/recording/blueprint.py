"""The Rerun blueprint of a vcnode recording, laid out like the browser explorer.

Left: the 3D pendulum (true, predicted, closed loop), the MuJoCo camera and the run card.
Right, in tabs: *Identification* (θ, θ̇ and torque over the window and the prediction),
*Eigenvalues* (complex plane with the unit circle) and *MPC* (closed-loop θ, torque, cost
and the plan made at the current step). Views read the paths of
:mod:`vcnode.recording.layout`; time series views follow the active timeline: the
identification plots live on ``step``, the MPC plots on ``mpc_step`` and ``step`` (so they show
on the timeline a recording opens on); the MPC plan and pose follow ``mpc_step`` only.

The ``evaluate control --rrd`` and ``evaluate identify --rrd`` files get their own layouts
(:func:`build_eval_control_blueprint`, :func:`build_eval_identify_blueprint`).
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from vcnode.recording import layout as L


def build_blueprint(timeline: str = L.STEP) -> rrb.Blueprint:
    """The default layout; ``timeline`` is the one the time panel starts on."""
    scene = rrb.Vertical(
        rrb.Spatial3DView(
            name="Pendulum",
            origin=L.WORLD,
            eye_controls=rrb.EyeControls3D(position=(0.0, 4.5, 0.6), look_target=(0.0, 0.0, 0.0),
                                           eye_up=(0.0, 0.0, 1.0)),
        ),
        rrb.Spatial2DView(name="MuJoCo camera", origin=L.CAMERA),
        rrb.TextDocumentView(name="Run", origin=L.RUN_INFO),
        row_shares=[3, 2, 1],
    )
    identification = rrb.Vertical(
        rrb.TimeSeriesView(name="θ (rad): window, prediction, truth", origin=L.THETA),
        rrb.TimeSeriesView(name="dθ/dt (rad/s)", origin=L.THETA_DOT),
        rrb.TimeSeriesView(name="torque (N·m)", origin=L.TORQUE),
        name="Identification",
    )
    eigenvalues = rrb.Vertical(
        rrb.Spatial2DView(
            name="Eigenvalues of A_d (Re, Im)",
            origin=L.EIGENVALUES,
            visual_bounds=rrb.VisualBounds2D(x_range=[-1.15, 1.15], y_range=[-1.15, 1.15]),
        ),
        rrb.DataframeView(name="Parameters, frequencies (rad/s), timings (ms)", origin=L.IDENTIFY),
        row_shares=[4, 1],
        name="Eigenvalues",
    )
    mpc = rrb.Vertical(
        rrb.TimeSeriesView(name="closed-loop θ (rad), dθ/dt (rad/s)", origin=L.MPC_PLOTS,
                           contents=[L.MPC_THETA, L.MPC_THETA_DOT]),
        rrb.TimeSeriesView(name="applied torque (N·m)", origin=L.MPC_PLOTS, contents=[L.MPC_TORQUE]),
        rrb.TimeSeriesView(name="cost", origin=L.MPC_PLOTS, contents=[L.MPC_COST, L.MPC_COST_TOTAL]),
        rrb.Spatial3DView(name="plan at this step (x: steps ahead, z: θ rad, 0 = up / τ N·m)", origin=L.MPC_PLAN,
                          eye_controls=rrb.EyeControls3D(position=(12.0, -24.0, 0.0), look_target=(12.0, 0.0, 0.0),
                                                         eye_up=(0.0, 0.0, 1.0))),
        rrb.DataframeView(name="outcome", origin=L.MPC_SUMMARY),
        row_shares=[2, 2, 2, 3, 1],
        name="MPC",
    )
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.Tabs(identification, eigenvalues, mpc), column_shares=[2, 3]),
        rrb.TimePanel(timeline=timeline),
        collapse_panels=False,
    )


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
