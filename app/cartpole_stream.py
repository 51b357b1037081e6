"""The cart-pole's swing-up panel of one explorer tab: the learned MPC streamed as it computes,
beside the same swing-up solved with the true dynamics, marked stale when the controls move on,
replayed on demand (the pendulum's :mod:`app.mpc_stream`, for the cart-pole).

Each control step comes back as a :class:`~app.scenario.CartPoleMPCProgress` on the computing
thread and is drawn at once (the plots, the 3-D cart-pole and "step k / 500"), never faster than
real time and at most one frame per :data:`app.mpc_stream.STREAM_FRAME_S`. Every step carries the
true-dynamics reference (energy + LQR on the true parameters, computed before the first step).
Writes to the GUI and the scene happen under the tab's view lock.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import viser

from app.cartpole_session import CartPoleParams, mpc_key
from app.mpc_stream import STREAM_FRAME_S
from app.scenario import CARTPOLE_MPC_HORIZON, CARTPOLE_MPC_STEPS, CartPoleMPCProgress, CartPoleMPCResult
from app.session import Cancelled
from app.views import cartpole_swing_up as V
from app.views.cartpole_text import REFERENCE_LABEL, cartpole_mpc_markdown, cartpole_ran_with

STEP_MPC = """Swing-up from hanging down at the track's centre: 30 steps (0.6 s) of excitation (the
family's *nominal* LQR near upright, energy pumping elsewhere, small random forces on top), then
at every step the controller re-identifies the cart-pole from the last 30 steps, plans 50 stages
of 0.04 s (2 s) ahead with a quadratic program in the latent space, applies the first force and
repeats. Dashed black: the same cart-pole swung up by energy shaping + an LQR catch on the *true*
equations. Success: the pole within 0.2 rad of upright, |θ̇| < 1 rad/s and the cart on the track
for the last 100 steps (2 s) of 500, and never off the ±2.4 m track."""


class CartPoleStream:
    """The cart-pole's swing-up controls, panel and stream of one tab. ``view``: its
    :class:`app.cartpole_tab.CartPoleView` (client, session, scene, view lock, scale, playback)."""

    def __init__(self, view: Any) -> None:
        self.view = view
        self.result: CartPoleMPCResult | None = None
        self.ran_with: CartPoleParams | None = None
        self.stale = False
        self._t0 = 0.0
        self._last = 0.0
        self._solve: list[float] = []

    def build_controls(self, gui: Any) -> None:
        self.button = gui.add_button("Run MPC (cart-pole swing-up)", icon=viser.Icon.PLAYER_PLAY,
                                     hint="the learned MPC, streamed, beside energy + LQR on the true dynamics")
        self.replay_button = gui.add_button("Replay the cart-pole swing-up", icon=viser.Icon.PLAYER_PLAY, disabled=True)

    def build_panel(self, gui: Any, panel: Any) -> None:
        """The swing-up's plots in ``panel``, a tab of a panel (the pendulum's swing-up tab)."""
        progress, scale, h = V.empty_cartpole_progress(), self.view.scale, self.view.height
        off = {"show": False}
        with panel:  # the pendulum's swing-up tab: the view hides one system's items while the other's show
            self.status = gui.add_markdown("not run yet: press **Run MPC (cart-pole swing-up)**")
            data, series, scales, axes = V.cartpole_theta_plot(progress, CARTPOLE_MPC_HORIZON, scale)
            self.theta_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off, height=h("cp_mpc_theta"))
            data, series, scales, axes = V.cartpole_x_plot(progress, CARTPOLE_MPC_HORIZON, scale)
            self.x_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off, height=h("cp_mpc_x"))
            self.legend = gui.add_html(V.cartpole_mpc_legend(scale))
            data, series, scales, axes = V.cartpole_force_plot(progress, CARTPOLE_MPC_HORIZON, scale)
            self.force_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off, height=h("cp_mpc_force"))
            self.force_legend = gui.add_html(V.cartpole_force_legend(scale))
            with gui.add_folder("cart-pole cost", expand_by_default=False) as cost_folder:
                data, series, scales, axes = V.cartpole_cost_plot(progress, CARTPOLE_MPC_HORIZON, scale)
                self.cost_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off, height=h("cp_cost"))
                self.cost_legend = gui.add_html(V.cartpole_cost_legend(scale))
            with gui.add_folder("how the cart-pole swing-up works", expand_by_default=False) as how_folder:
                gui.add_markdown(STEP_MPC)
        self.panel_items = [self.status, self.theta_plot, self.x_plot, self.legend, self.force_plot, self.force_legend,
                            cost_folder, how_folder]

    def wire(self) -> None:
        self.button.on_click(lambda _e: self.request())
        self.replay_button.on_click(lambda _e: self.replay())

    # -- computing and streaming --------------------------------------------------------------
    def request(self) -> None:
        """Run the swing-up with the current parameters, streaming it as it computes."""
        view = self.view
        view.playback.stop()
        p = view.session.params
        with view.view_lock, view.client.atomic():
            self.result, self.ran_with, self.stale = None, p, False
            self._t0, self._last, self._solve = time.perf_counter(), 0.0, []
            self.replay_button.disabled = True
            self.status.content = (f"⏳ **starting the swing-up**: step 0 / {CARTPOLE_MPC_STEPS} · "
                                   f"{cartpole_ran_with(p.physics, p.seed)}")
            self.draw(V.empty_cartpole_progress(), stale=False, restyle=True)
        view.client.flush()
        view.toast("Run MPC", f"cart-pole swing-up started ({CARTPOLE_MPC_STEPS} steps, streamed; "
                              f"{REFERENCE_LABEL} beside it)")
        view.session.request("mpc", self.show, progress=self._stream)

    def _stream(self, p: CartPoleMPCProgress) -> None:
        """One streamed step (called by the computing thread)."""
        view = self.view
        if np.isfinite(p.solve_s):
            self._solve.append(p.solve_s)
        ahead = self._t0 + p.k * p.dt - time.perf_counter()
        if ahead > 0:  # faster than real time: keep to the cart-pole's own pace
            time.sleep(min(ahead, p.dt))
        now = time.perf_counter()
        if 2 < p.k < p.steps and now - self._last < STREAM_FRAME_S:
            return
        self._last = now
        ran = self.ran_with
        with view.view_lock, view.client.atomic():
            self.draw(p, stale=False)
            view.scene.show_mpc(p, ran.l if ran is not None else view.session.params.l)
            self.status.content = "⏳ " + cartpole_mpc_markdown(p, None, self._solve)
        view.client.flush()
        view.session.note_view(mpc_stream_step=p.k, mpc_reference_shown=p.reference is not None)

    def show(self, result: CartPoleMPCResult | Exception) -> None:
        """The finished swing-up: final plots and outcome; stale at once if the controls moved on."""
        view = self.view
        if isinstance(result, Cancelled):
            with view.view_lock:
                self.status.content = "⚠ **stopped**: the controls changed before the swing-up finished"
            return
        if isinstance(result, Exception):
            with view.view_lock:
                self.status.content = f"**⚠ MPC failed:** {result}"
            return
        final = V.cartpole_progress(result, len(result.forces))
        with view.view_lock, view.client.atomic():
            self.result = result
            self.draw(final, stale=False)
            view.scene.show_mpc(final, result.params["l"])
            self.status.content = cartpole_mpc_markdown(final, result, self._solve)
            self.replay_button.disabled = False
        view.client.flush()
        view.session.note_view(mpc_stream_step=final.k, mpc_stale=False, mpc_reference_shown=result.reference is not None)
        ref = result.reference
        against = "" if ref is None else f" · {REFERENCE_LABEL}: {-ref.total_cost:.1f}"
        view.toast("Cart-pole swing-up finished", ("✓ swung up and held" if result.success else "✗ not swung up") +
                   f" · return {-result.total_cost:.1f}{against}", color="green" if result.success else "red")
        self.mark_stale()

    # -- drawing ------------------------------------------------------------------------------
    def draw(self, p: CartPoleMPCProgress, stale: bool, restyle: bool = False) -> None:
        """Send the plots of ``p`` (``restyle``: series, axes and heights too)."""
        scale, h = self.view.scale, self.view.height
        for handle, build, height in ((self.theta_plot, V.cartpole_theta_plot, "cp_mpc_theta"),
                                      (self.x_plot, V.cartpole_x_plot, "cp_mpc_x"),
                                      (self.force_plot, V.cartpole_force_plot, "cp_mpc_force")):
            data, series, scales, axes = build(p, CARTPOLE_MPC_HORIZON, scale, stale)
            handle.data = data
            if restyle:
                handle.series, handle.axes, handle.height = series, axes, h(height)
        data, series, scales, axes = V.cartpole_cost_plot(p, CARTPOLE_MPC_HORIZON, scale)
        self.cost_plot.data = data
        if restyle:
            self.cost_plot.series, self.cost_plot.axes, self.cost_plot.height = series, axes, h("cp_cost")
            self.legend.content = V.cartpole_mpc_legend(scale)
            self.force_legend.content = V.cartpole_force_legend(scale)
            self.cost_legend.content = V.cartpole_cost_legend(scale)

    def restyle(self) -> None:
        r = self.result
        self.draw(V.cartpole_progress(r, len(r.forces)) if r is not None else V.empty_cartpole_progress(),
                  stale=self.stale, restyle=True)

    def mark_stale(self) -> None:
        """Grey the swing-up and say its parameters once the controls differ from them."""
        view = self.view
        ran = self.ran_with
        if ran is None or self.result is None:
            return
        stale = mpc_key(ran) != mpc_key(view.session.params)
        if stale == self.stale:
            return
        with view.view_lock, view.client.atomic():
            self.stale = stale
            final = V.cartpole_progress(self.result, len(self.result.forces))
            self.draw(final, stale=stale, restyle=True)
            self.status.content = (f"⚠ **stale**: this swing-up ran with {cartpole_ran_with(ran.physics, ran.seed)}; "
                                   f"press **Run MPC** for the current controls" if stale else
                                   cartpole_mpc_markdown(final, self.result, self._solve))
        view.session.note_view(mpc_stale=stale)

    # -- replay -------------------------------------------------------------------------------
    def replay(self) -> None:
        r = self.result
        if r is None:
            return
        self.view.toast("Replay", f"the cart-pole swing-up, {len(r.forces)} steps in real time")
        self.view.playback.start(self._replay, r)

    def _replay(self, r: CartPoleMPCResult) -> None:
        view = self.view
        T = len(r.forces)

        def frame(k: int) -> None:
            if k % 2 and k < T:  # 50 frames a second are plenty (the steps are 0.02 s)
                return
            p = V.cartpole_progress(r, k)
            with view.view_lock, view.client.atomic():
                self.draw(p, stale=self.stale)
                view.scene.show_mpc(p, r.params["l"])
                view.playback_text.content = f"▶ replay **step {k} / {T}** · t = {k * r.dt:.2f} s"

        if view.playback.paced(T + 1, r.dt, frame):
            with view.view_lock:
                view.playback_text.content = ""
