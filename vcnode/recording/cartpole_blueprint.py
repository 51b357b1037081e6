"""The Rerun blueprint of a cart-pole recording, laid out as the pendulum's
(:func:`vcnode.recording.blueprint.build_blueprint`) and the browser explorer's cart-pole.

Left: the 3D cart-pole (true, predicted, closed loop and the true-dynamics reference), the
MuJoCo camera and the run card. Right, in tabs: *Identification* (θ from upright, the cart's x
and the force over the window and the prediction), *Eigenvalues* (the complex plane near λ = 1,
where the cart-pole's modes live at dt = 0.02 s, and the run in words) and *MPC* (θ from upright
and x of the learned closed loop beside the reference's, the forces, the cumulative costs, the
plan made at the current step and the outcome). A recording that opens on ``mpc_step`` opens on
the MPC tab. Views read the paths of :mod:`vcnode.recording.layout`.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from vcnode.recording import layout as L
from vcnode.recording.blueprint import _whole, eigen_tab, explorer_blueprint, scene_column

#: the eigenvalue view: a square of this half width around λ = 1
EIGEN_HALF = 0.15


def build_cartpole_blueprint(timeline: str = L.STEP) -> rrb.Blueprint:
    """The default layout of a cart-pole recording; ``timeline`` is the one the time panel starts on."""
    scene = scene_column(
        rrb.Spatial3DView(name="Cart-pole", origin=L.WORLD,
                          eye_controls=rrb.EyeControls3D(position=(0.0, -6.5, 0.8), look_target=(0.0, 0.0, 0.3),
                                                         eye_up=(0.0, 0.0, 1.0))))
    identification = rrb.Vertical(
        rrb.TimeSeriesView(name="θ from upright (rad): window, prediction, truth", origin=L.THETA),
        rrb.TimeSeriesView(name="cart x (m)", origin=L.X),
        rrb.TimeSeriesView(name="force (N)", origin=L.FORCE),
        name="Identification",
    )
    eigen = eigen_tab([1.0 - EIGEN_HALF, 1.0 + EIGEN_HALF], [-EIGEN_HALF, EIGEN_HALF])
    whole = [_whole(L.MPC_STEP), _whole(L.STEP)]
    mpc = rrb.Vertical(
        rrb.TimeSeriesView(name="θ from upright (rad): learned MPC, true dynamics", origin=L.MPC_PLOTS,
                           contents=[L.MPC_THETA_UP, L.MPC_REFERENCE_THETA_UP],
                           axis_y=rrb.ScalarAxis(range=(-3.3, 3.3)), time_ranges=whole),
        rrb.TimeSeriesView(name="cart x (m): learned MPC, true dynamics", origin=L.MPC_PLOTS,
                           contents=[L.MPC_X, L.MPC_REFERENCE_X], axis_y=rrb.ScalarAxis(range=(-3.0, 3.0)),
                           time_ranges=whole),
        rrb.TimeSeriesView(name="force (N): applied, true dynamics", origin=L.MPC_PLOTS,
                           contents=[L.MPC_FORCE, L.MPC_REFERENCE_FORCE], axis_y=rrb.ScalarAxis(range=(-11.0, 11.0)),
                           time_ranges=whole),
        rrb.TimeSeriesView(name="cumulative cost: learned MPC, true dynamics", origin=L.MPC_PLOTS,
                           contents=[L.MPC_COST_TOTAL, L.MPC_REFERENCE_COST_TOTAL], time_ranges=whole),
        rrb.Spatial3DView(name="plan at this step (x: stages ahead, z: θ rad, 0 = up / x m / F N)", origin=L.MPC_PLAN,
                          eye_controls=rrb.EyeControls3D(position=(25.0, -50.0, 0.0), look_target=(25.0, 0.0, 0.0),
                                                         eye_up=(0.0, 0.0, 1.0))),
        rrb.TextDocumentView(name="outcome", origin=L.MPC_OUTCOME),
        row_shares=[3, 2, 2, 2, 3, 2],
        name="MPC",
    )
    return explorer_blueprint(scene, identification, eigen, mpc, timeline)
