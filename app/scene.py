"""The 3-D scene of one explorer tab: the pendulum, its ghosts and paths, and the camera.

Colours follow :mod:`app.plot_style` (the true rod and its path green, the predicted ghosts
orange, the window's path blue, the MPC plan magenta, the swing-up solved with the true
dynamics a translucent black rod beside the learned one). The camera looks at the swing plane
(x-z) from +y; :meth:`PendulumScene.frame` puts it at a distance that fits a rod of length
l (at l = 0.2 m the pendulum fills the view as at l = 1 m), keeping the direction the
viewer turned it to. Call everything under the tab's view lock.
"""

from __future__ import annotations

import numpy as np
import viser

from app import plot_style as S
from app import views
from app.scenario import WINDOW, IdentifyResult, MPCProgress

ROD_WIDTH = 0.05
#: the scene's root frames (identity transforms): hiding them hides the pendulum
ROOTS = ("/pendulum", "/paths", "/mpc")
#: the camera's default direction from the pivot (towards +y, a little above) and its look-at
CAMERA_DIRECTION = np.array([0.0, 1.0, 0.07])
#: camera distance per metre of rod (plus a little for the pivot)
CAMERA_DISTANCE_PER_M = 3.6


def segments(points: np.ndarray) -> np.ndarray:
    """Polyline points (N, 3) -> line segments (N-1, 2, 3)."""
    points = np.asarray(points, dtype=np.float32)
    if len(points) < 2:
        points = np.concatenate([points, points]) if len(points) else np.zeros((2, 3), dtype=np.float32)
    return np.stack([points[:-1], points[1:]], axis=1)


def backdrop_grid(half: float = 2.0, cell: float = 0.25, y: float = -0.3) -> np.ndarray:
    """Grid lines (N, 2, 3) in the swing plane x-z, a little behind the pendulum (m)."""
    ticks = np.arange(-half, half + 1e-9, cell)
    vertical = [((t, y, -half), (t, y, half)) for t in ticks]
    horizontal = [((-half, y, t), (half, y, t)) for t in ticks]
    return np.asarray(vertical + horizontal, dtype=np.float32)


def camera_pose(length: float, direction: np.ndarray | None = None) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(position, look_at) in metres that frame a rod of ``length`` m swinging about the origin."""
    d = CAMERA_DIRECTION if direction is None else np.asarray(direction, dtype=np.float64)
    norm = float(np.linalg.norm(d))
    d = CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION) if norm < 1e-9 else d / norm
    distance = CAMERA_DISTANCE_PER_M * max(float(length), 0.15) + 0.3
    return tuple(float(v) for v in d * distance), (0.0, 0.0, 0.0)


class PendulumScene:
    """Scene handles of one tab and the few ways they are shown."""

    def __init__(self, client: viser.ClientHandle, length: float) -> None:
        self.client = client
        scene = client.scene
        scene.set_up_direction("+z")
        # the roots of everything below, so the pendulum hides as one (the cart-pole shown instead)
        self.roots = [scene.add_frame(name, show_axes=False) for name in ROOTS]
        self.backdrop = scene.add_line_segments("/backdrop", backdrop_grid(), S.RGB["grid"], thickness=0.004)
        scene.add_icosphere("/pendulum/pivot", radius=0.04, color=S.RGB["pivot"])
        self.rod = scene.add_frame("/pendulum/true", show_axes=False)
        self.ghosts = [scene.add_frame(f"/pendulum/ghost_{k}", show_axes=False) for k in views.GHOST_STEPS]
        self.reference_rod = scene.add_frame("/pendulum/reference", show_axes=False, visible=False)
        zero = segments(np.zeros((2, 3)))
        self.window_path = scene.add_line_segments("/paths/window", zero, S.RGB["window"], thickness=0.015)
        self.truth_path = scene.add_line_segments("/paths/truth", zero, S.RGB["truth"], thickness=0.02)
        self.pred_path = scene.add_line_segments("/paths/prediction", zero, S.RGB["prediction"], thickness=0.02)
        self.samples = scene.add_point_cloud("/paths/samples", np.zeros((1, 3), dtype=np.float32),
                                             S.RGB["prediction"], point_size=0.03, point_shape="circle")
        self.plan_path = scene.add_line_segments("/mpc/plan", zero, S.RGB["plan"], thickness=0.025, visible=False)
        self.trail = scene.add_line_segments("/mpc/trail", zero, S.RGB["truth"], thickness=0.015, visible=False)
        self.length: float | None = None
        self.framed_length: float | None = None
        self.set_length(length)

    def set_visible(self, visible: bool) -> None:
        """Show or hide the whole pendulum scene (its rods, paths, plan and backdrop)."""
        for handle in (*self.roots, self.backdrop):
            handle.visible = visible

    def set_length(self, length: float) -> None:
        """Rebuild the rods for ``length`` m (only when it changed)."""
        if self.length == length:
            return
        self.length = length
        scene = self.client.scene
        dims = (ROD_WIDTH, ROD_WIDTH, length)
        scene.add_box("/pendulum/true/rod", color=S.RGB["truth"], dimensions=dims, position=(0.0, 0.0, length / 2))
        scene.add_box("/pendulum/reference/rod", color=S.RGB["reference"], dimensions=dims,
                      position=(0.0, 0.0, length / 2), opacity=0.4)
        for k in views.GHOST_STEPS:
            opacity = 0.55 - 0.4 * (k / views.GHOST_STEPS[-1])
            scene.add_box(f"/pendulum/ghost_{k}/rod", color=S.RGB["prediction"], dimensions=dims,
                          position=(0.0, 0.0, length / 2), opacity=opacity)

    def frame(self, length: float, reset: bool = False) -> None:
        """Move the camera to fit a rod of ``length`` m: the viewer's direction is kept unless
        ``reset`` (then the default side view)."""
        camera = self.client.camera
        direction = None
        if not reset:
            try:
                direction = np.asarray(camera.position, dtype=np.float64) - np.asarray(camera.look_at, dtype=np.float64)
            except Exception:  # no camera state yet: the default direction
                direction = None
        position, look_at = camera_pose(length, direction)
        with self.client.atomic():
            camera.up_direction = (0.0, 0.0, 1.0)
            camera.look_at = look_at
            camera.position = position
        self.framed_length = length

    def show_identify(self, r: IdentifyResult) -> None:
        """The pendulum at x0, ghosts of the predicted poses, the window/truth/prediction tip paths."""
        self.set_length(r.l)
        self.rod.wxyz = views.rod_wxyz(float(r.state0[0]))
        pred_theta = r.pred_theta
        for k, frame in zip(views.GHOST_STEPS, self.ghosts):
            frame.wxyz = views.rod_wxyz(float(pred_theta[k - 1]))
            frame.visible = True
        self.window_path.points = segments(views.tips(np.append(r.window_state[:, 0], r.state0[0]), r.l))
        self.truth_path.points = segments(views.tips(np.append(r.state0[0], r.truth_state[:, 0]), r.l))
        self.pred_path.points = segments(views.tips(np.append(r.state0[0], pred_theta), r.l))
        cloud = r.pred_theta_samples.reshape(-1)
        self.samples.points = (views.tips(cloud, r.l) if cloud.size else np.zeros((1, 3))).astype(np.float32)
        for handle in (self.window_path, self.truth_path, self.pred_path, self.samples):
            handle.visible = True
        self.plan_path.visible = False
        self.trail.visible = False
        self.reference_rod.visible = False

    def show_mpc(self, p: MPCProgress, length: float) -> None:
        """The closed loop after ``p.k`` steps: the rod, its recent trail, the current plan and,
        when ``p`` carries it, the true-dynamics reference's rod at the same step."""
        self.set_length(length)
        for frame in self.ghosts:
            frame.visible = False
        for handle in (self.window_path, self.truth_path, self.pred_path, self.samples):
            handle.visible = False
        self.rod.wxyz = views.rod_wxyz(float(p.states[-1, 0]))
        self.trail.points = segments(views.tips(p.states[max(0, p.k - 60):, 0], length))
        self.trail.visible = True
        ref = p.reference
        if ref is not None and len(ref.states):
            self.reference_rod.wxyz = views.rod_wxyz(float(ref.states[min(p.k, len(ref.states) - 1), 0]))
            self.reference_rod.visible = True
        else:
            self.reference_rod.visible = False
        if p.plan_theta is not None and np.all(np.isfinite(p.plan_theta)):
            self.plan_path.points = segments(views.tips(p.plan_theta, length))
            self.plan_path.visible = True
        else:
            self.plan_path.visible = False

    def show_replay_pose(self, r: IdentifyResult, k: int) -> None:
        """Step ``k`` of an identification's replay: the true rod through the window and the
        30 predicted steps, one ghost (the mean prediction) beside it after the window."""
        true_theta = np.concatenate([r.window_state[:, 0], [r.state0[0]], r.truth_state[:, 0]])
        pred_theta = np.concatenate([np.full(WINDOW + 1, r.state0[0]), r.pred_theta])
        ghost = self.ghosts[-1]
        self.rod.wxyz = views.rod_wxyz(float(true_theta[k]))
        ghost.wxyz = views.rod_wxyz(float(pred_theta[k]))
        ghost.visible = k >= WINDOW
        for frame in self.ghosts[:-1]:
            frame.visible = False

    @staticmethod
    def replay_steps(r: IdentifyResult) -> int:
        """Poses in an identification's replay (window, x0, the 30 predicted steps)."""
        return len(r.window_state) + 1 + len(r.truth_state)
