"""The 3-D cart-pole of one explorer tab: the rail, the true cart-pole, its predicted ghosts and
tip paths, the swing-up's plan, trail and the true-dynamics reference, and the camera.

Everything lives below ``/cartpole`` (hidden as one while the tab shows the pendulum). Colours
follow :mod:`app.plot_style` (true green, prediction orange, window blue, plan magenta, the
reference a translucent black cart-pole); geometry from :mod:`app.views.cartpole_geometry`.
The camera looks at the x-z plane from −y, as MuJoCo's ``front`` camera: x grows to the
right. Call everything under the tab's view lock.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser

from app import plot_style as S
from app.scenario.cartpole_identify import CartPoleIdentifyResult
from app.scenario.cartpole_swing_up import CartPoleMPCProgress
from app.scenario.common import WINDOW
from app.scene import segments
from app.views import cartpole_geometry as G

ROOT = "/cartpole"
#: future steps at which a translucent ghost shows the predicted cart-pole
GHOST_STEPS = (10, 20, 30)
#: the camera's default position and look-at (m): in front of the track, a little above
CAMERA_POSITION, CAMERA_LOOK_AT = (0.0, -8.5, 0.9), (0.0, 0.0, 0.35)
CART_RGB = (64, 102, 178)


def place_camera(client: viser.ClientHandle, position: tuple[float, ...], look_at: tuple[float, ...]) -> None:
    """Put the camera at ``position`` looking at ``look_at`` (m), z up: the position first (viser
    moves the look-at point along with it), then the point it looks at."""
    camera = client.camera
    with client.atomic():
        camera.up_direction = (0.0, 0.0, 1.0)
        camera.position = position
        camera.look_at = look_at


class _Body:
    """One drawn cart-pole: a frame moved along x with the cart's box and the pole's frame."""

    def __init__(self, scene: Any, name: str, cart_color: tuple, pole_color: tuple, opacity: float | None,
                 visible: bool = True) -> None:
        self.scene, self.name, self.pole_color, self.opacity = scene, name, pole_color, opacity
        self.frame = scene.add_frame(name, show_axes=False, visible=visible)
        extra = {} if opacity is None else {"opacity": opacity}
        scene.add_box(f"{name}/cart", color=cart_color, dimensions=G.CART_SIZE, **extra)
        self.pole = scene.add_frame(f"{name}/pole", show_axes=False, position=tuple(G.PIVOT_OFFSET))

    def set_length(self, half_length: float) -> None:
        extra = {} if self.opacity is None else {"opacity": self.opacity}
        length = 2.0 * half_length
        self.scene.add_box(f"{self.name}/pole/rod", color=self.pole_color, dimensions=(G.POLE_WIDTH, G.POLE_WIDTH, length),
                           position=(0.0, 0.0, length / 2), **extra)

    def show(self, x: float, theta: float) -> None:
        self.frame.position = G.cart_position(x)
        self.pole.wxyz = G.pole_wxyz(theta)


class CartPoleScene:
    """Scene handles of one tab's cart-pole and the few ways they are shown."""

    def __init__(self, client: viser.ClientHandle, half_length: float, visible: bool = True) -> None:
        self.client = client
        scene = client.scene
        self.root = scene.add_frame(ROOT, show_axes=False, visible=visible)
        scene.add_box(f"{ROOT}/rail", color=S.RGB["pivot"], dimensions=G.RAIL_SIZE, position=G.RAIL_CENTER)
        for side in (-1, 1):
            scene.add_box(f"{ROOT}/stop_{'left' if side < 0 else 'right'}", color=S.RGB["pivot"],
                          dimensions=(0.06, 0.06, 0.16), position=(side * 2.45, 0.05, -0.07))
        self.true = _Body(scene, f"{ROOT}/true", CART_RGB, S.RGB["truth"], None)
        self.ghosts = [_Body(scene, f"{ROOT}/ghost_{k}", S.RGB["prediction"], S.RGB["prediction"],
                             0.5 - 0.3 * (k / GHOST_STEPS[-1])) for k in GHOST_STEPS]
        self.reference = _Body(scene, f"{ROOT}/reference", S.RGB["reference"], S.RGB["reference"], 0.35, visible=False)
        zero = segments(np.zeros((2, 3)))
        self.window_path = scene.add_line_segments(f"{ROOT}/paths/window", zero, S.RGB["window"], thickness=0.015)
        self.truth_path = scene.add_line_segments(f"{ROOT}/paths/truth", zero, S.RGB["truth"], thickness=0.02)
        self.pred_path = scene.add_line_segments(f"{ROOT}/paths/prediction", zero, S.RGB["prediction"], thickness=0.02)
        self.plan_path = scene.add_line_segments(f"{ROOT}/mpc/plan", zero, S.RGB["plan"], thickness=0.025, visible=False)
        self.trail = scene.add_line_segments(f"{ROOT}/mpc/trail", zero, S.RGB["truth"], thickness=0.015, visible=False)
        self.length: float | None = None
        self.set_length(half_length)
        self.true.show(0.0, np.pi)

    @property
    def visible(self) -> bool:
        return bool(self.root.visible)

    def set_visible(self, visible: bool) -> None:
        """Show or hide the whole cart-pole (the pendulum's scene is shown instead)."""
        self.root.visible = visible

    def set_length(self, half_length: float) -> None:
        """Rebuild the poles for half-length ``half_length`` m (only when it changed)."""
        if self.length == half_length:
            return
        self.length = half_length
        for body in (self.true, *self.ghosts, self.reference):
            body.set_length(half_length)

    def frame(self) -> None:
        """The camera in front of the track, x to the right."""
        place_camera(self.client, CAMERA_POSITION, CAMERA_LOOK_AT)

    def show_identify(self, r: CartPoleIdentifyResult) -> None:
        """The cart-pole at x0, ghosts of the predicted poses, the pole tip's window/truth/prediction paths."""
        half = r.params["l"]
        self.set_length(half)
        self.true.show(r.state0[0], r.state0[2])
        pred_x, pred_theta = r.pred_mean[:, 0], r.pred_theta
        for k, ghost in zip(GHOST_STEPS, self.ghosts):
            ghost.show(pred_x[k - 1], pred_theta[k - 1])
            ghost.frame.visible = True
        window = np.concatenate([r.window_state, r.state0[None]])
        truth = np.concatenate([r.state0[None], r.truth_state])
        self.window_path.points = segments(G.pole_tips(window[:, 0], window[:, 2], half))
        self.truth_path.points = segments(G.pole_tips(truth[:, 0], truth[:, 2], half))
        self.pred_path.points = segments(G.pole_tips(np.append(r.state0[0], pred_x), np.append(r.state0[2], pred_theta),
                                                     half))
        for handle in (self.window_path, self.truth_path, self.pred_path):
            handle.visible = True
        self.plan_path.visible = self.trail.visible = False
        self.reference.frame.visible = False

    def show_mpc(self, p: CartPoleMPCProgress, half_length: float) -> None:
        """The closed loop after ``p.k`` steps: the cart-pole, its pole tip's recent trail, the
        current plan's tip path and the reference cart-pole at the same step."""
        self.set_length(half_length)
        for ghost in self.ghosts:
            ghost.frame.visible = False
        for handle in (self.window_path, self.truth_path, self.pred_path):
            handle.visible = False
        s = p.states[-1]
        self.true.show(s[0], s[2])
        recent = p.states[max(0, p.k - 50):]
        self.trail.points = segments(G.pole_tips(recent[:, 0], recent[:, 2], half_length))
        self.trail.visible = True
        ref = p.reference
        if ref is not None and len(ref.states):
            r = ref.states[min(p.k, len(ref.states) - 1)]
            self.reference.show(r[0], r[2])
            self.reference.frame.visible = True
        else:
            self.reference.frame.visible = False
        if p.plan_theta is not None and p.plan_x is not None:
            self.plan_path.points = segments(G.pole_tips(p.plan_x, p.plan_theta, half_length))
            self.plan_path.visible = True
        else:
            self.plan_path.visible = False

    def show_replay_pose(self, r: CartPoleIdentifyResult, k: int) -> None:
        """Step ``k`` of an identification's replay: the true cart-pole through the window and
        the 30 predicted steps, one ghost (the mean prediction) beside it after the window."""
        true = np.concatenate([r.window_state, r.state0[None], r.truth_state])
        pred_x = np.concatenate([np.full(WINDOW + 1, r.state0[0]), r.pred_mean[:, 0]])
        pred_theta = np.concatenate([np.full(WINDOW + 1, r.state0[2]), r.pred_theta])
        self.true.show(true[k, 0], true[k, 2])
        ghost = self.ghosts[-1]
        ghost.show(pred_x[k], pred_theta[k])
        ghost.frame.visible = k >= WINDOW
        for other in self.ghosts[:-1]:
            other.frame.visible = False
