"""The Rerun blueprint of a vcnode recording, laid out like the browser explorer.

Left: the 3D pendulum (true, predicted, closed loop), the MuJoCo camera and the run card.
Right, in tabs: *Identification* (θ, θ̇ and torque over the window and the prediction),
*Eigenvalues* (complex plane with the unit circle) and *MPC* (closed-loop θ, torque, cost
and the plan made at the current step). Views read the paths of
:mod:`vcnode.recording.layout`; time series views follow the active timeline: the
identification plots live on ``step``, the MPC plots on ``mpc_step`` and ``step`` (so they show
on the timeline a recording opens on); the MPC plan and pose follow ``mpc_step`` only.
"""

from __future__ import annotations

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
