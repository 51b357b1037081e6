"""The cart-pole in one explorer tab: its controls, plots, scene and identification view, built
the first time the tab's system selector picks the cart-pole and shown in the pendulum's places.

In the control panel (where the pendulum's folders are, which hide meanwhile): sliders for g,
m_cart, m_pole and l (the training range 0.4–1.6 × nominal marked, 0.2–2 × allowed and flagged
"out of distribution"), the seed, solver and posterior samples, Identify, Play and the swing-up's
buttons (:mod:`app.cartpole_stream`). In the tab's three plot panels (the pendulum's plots hide
meanwhile, so nothing is docked anew): θ and x over the window and the prediction with the
forces below, the eigenvalues near λ = 1 beside the true pole's pairs, and the swing-up. The
scene (:mod:`app.cartpole_scene`) shows the cart-pole on its track, ghosts of the prediction and
the pole tip's paths. The rules are the pendulum tab's (:mod:`app.tab`): every control change
asks for a new identification (coalesced), a refused value leaves the session unchanged and says
why, writes happen under the tab's view lock.
"""

from __future__ import annotations

from typing import Any

import viser

from app import tab_controls
from app.cartpole_scene import CartPoleScene
from app.cartpole_session import CartPoleParams, CartPoleSession, identify_key
from app.cartpole_stream import CartPoleStream
from app.limits import CARTPOLE_LIMITS, CARTPOLE_TRAINING_LIMITS
from app.replay import replay_identification
from app.scenario import CARTPOLE_UNITS, CartPoleIdentifyResult
from app.views import cartpole_identify as V
from app.views.cartpole_text import cartpole_identify_markdown, cartpole_ood_markdown, cartpole_ran_with

#: the sliders: parameter -> (label, step); labels differ from the pendulum's so each names one control
SLIDERS = {"g": ("gravity g (m/s²)", 0.1), "m_cart": ("cart mass m_cart (kg)", 0.01),
           "m_pole": ("pole mass m_pole (kg)", 0.005), "l": ("pole half-length l (m)", 0.01)}

#: the identification's controls' labels (:func:`app.tab_controls.add_identify_controls`)
IDENTIFY_LABELS = {"seed": "cart-pole seed", "new_excitation": "New cart-pole excitation", "solver": "cart-pole solver",
                   "samples": "cart-pole posterior samples K", "identify_button": "Identify the cart-pole",
                   "play_button": "Play the cart-pole's motion"}

STEP_EIGEN = """The identified discrete-time matrix A has eigenvalues λ; at dt = 0.02 s the cart-pole's
modes sit close to λ = 1. Green: the true pole about hanging down, exp(±iω₀dt) (it swings at ω₀);
black: about upright, exp(±ω₀dt) (it falls away at the same rate); grey: λ = 1, the free cart.
A global linear model of the whole swing cannot be both: watch where its slow modes go."""


class CartPoleView:
    """The cart-pole's GUI, scene and callbacks in ``tab`` (:class:`app.tab.ExplorerTab`: its
    client, view lock, scale, layout, playback and feedback), driven by ``session``. ``order``:
    where its folders go in the control panel (the pendulum's first folder's order)."""

    def __init__(self, tab: Any, session: CartPoleSession, order: float) -> None:
        self.tab = tab
        self.client = tab.client
        self.session = session
        self.view_lock = tab.view_lock
        self.playback = tab.playback
        self.playback_text = tab.playback_text
        self.mpc = CartPoleStream(self)
        self._shown: CartPoleIdentifyResult | None = None
        self._from_button = False
        self.folders: list[Any] = []
        self._build_controls(order)
        self._build_panels()
        self.scene = CartPoleScene(self.client, session.params.l, visible=False)
        self._wire()

    # -- what the tab lends ---------------------------------------------------------------------
    @property
    def scale(self) -> float:
        return self.tab.scale

    def height(self, plot: str) -> int:
        return self.tab.height(plot)

    def toast(self, title: str, body: str, color: str | None = None) -> None:
        self.tab.toast(title, body, color)

    def say(self, text: str) -> None:
        self.tab.say(text)

    # -- construction ---------------------------------------------------------------------------
    def _build_controls(self, order: float) -> None:
        gui = self.client.gui
        p = self.session.params
        with gui.add_folder("1 · The cart-pole", order=order + 0.1, visible=False) as folder:
            self.folders.append(folder)
            self.sliders: dict[str, viser.GuiSliderHandle] = tab_controls.add_sliders(
                gui, p, {name: (label, CARTPOLE_UNITS[name], step) for name, (label, step) in SLIDERS.items()},
                CARTPOLE_LIMITS, CARTPOLE_TRAINING_LIMITS)
            self.ood = gui.add_markdown("")
        with gui.add_folder("2 · Excite the cart-pole, identify, predict", order=order + 0.2, visible=False) as folder:
            self.folders.append(folder)
            tab_controls.add_identify_controls(self, gui, p, IDENTIFY_LABELS, "forces")
        with gui.add_folder("3 · Swing the cart-pole up with MPC", order=order + 0.3, visible=False) as folder:
            self.folders.append(folder)
            self.mpc.build_controls(gui)

    def _build_panels(self) -> None:
        """The plots, hidden, in the tab's three panels (below the pendulum's, which hide when these show)."""
        gui = self.client.gui
        ident, scale = V.placeholder_cartpole_identify(), self.scale
        off = {"show": False}
        items: list[Any] = []
        with self.tab.pred_tab:
            data, series, bands, scales, axes = V.theta_plot(ident, scale)
            self.theta_plot = gui.add_uplot(data, series, bands=bands, scales=scales, axes=axes, legend=off,
                                            height=self.height("cp_theta"))
            data, series, bands, scales, axes = V.x_plot(ident, scale)
            self.x_plot = gui.add_uplot(data, series, bands=bands, scales=scales, axes=axes, legend=off,
                                        height=self.height("cp_x"))
            self.legend = gui.add_html(V.prediction_legend(ident, scale, "waiting for the first identification…"))
            data, series, scales, axes = V.force_strip(ident, scale)
            self.force_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off,
                                            height=self.height("cp_force"))
            self.force_legend = gui.add_html(V.force_legend(scale))
            items += [self.theta_plot, self.x_plot, self.legend, self.force_plot, self.force_legend]
        with self.tab.eigen_tab:
            data, series, scales, axes = V.cartpole_eigen_plot(ident, scale)
            self.eigen_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off, cursor={"show": False},
                                            aspect=1.0)
            self.eigen_legend = gui.add_html(V.cartpole_eigen_legend(ident, scale))
            self.numbers = gui.add_markdown("")
            with gui.add_folder("what the cart-pole's eigenvalues mean", expand_by_default=False) as folder:
                gui.add_markdown(STEP_EIGEN)
            items += [self.eigen_plot, self.eigen_legend, self.numbers, folder]
        self.mpc.build_panel(gui, self.tab.mpc.panel_tab)
        #: everything of the cart-pole in the panels (hidden while the pendulum is shown)
        self.panel_items = [*items, *self.mpc.panel_items]
        for item in self.panel_items:
            item.visible = False

    def _controls(self) -> dict[str, Any]:
        return {**self.sliders, "seed": self.seed, "solver": self.solver, "samples": self.samples}

    def _wire(self) -> None:
        for name, handle in self._controls().items():
            handle.on_update(tab_controls.control_callback(self.changed, name, handle))
        self.new_excitation.on_click(lambda _e: self.next_seed())
        self.identify_button.on_click(lambda _e: self.request_identify(from_button=True))
        self.play_button.on_click(lambda _e: self.play_identify())
        self.mpc.wire()

    # -- showing and hiding ---------------------------------------------------------------------
    def set_visible(self, visible: bool) -> None:
        """Show or hide the cart-pole's folders, panels and scene (call under the view lock, in an atomic block)."""
        for handle in (*self.folders, *self.panel_items):
            handle.visible = visible
        self.scene.set_visible(visible)
        if visible:
            self.scene.frame()

    # -- callbacks ------------------------------------------------------------------------------
    def changed(self, identify: bool = True, **changes: Any) -> None:
        """Change some controls (checked against the API's limits) and identify again."""
        tab_controls.change(self, self.show_controls, identify, changes, refused=(ValueError, TypeError))

    def show_controls(self, p: CartPoleParams) -> None:
        """Set every control to the session's parameters ``p`` (no callback reacts)."""
        for name, slider in self.sliders.items():
            slider.value = float(getattr(p, name))
        self.seed.value, self.solver.value, self.samples.value = p.seed, p.solver, p.samples

    def next_seed(self) -> None:
        tab_controls.next_seed(self, "forces")

    def reset(self) -> None:
        """Back to the nominal cart-pole (Gymnasium's CartPole-v1), seed 0."""
        tab_controls.reset(self, self.show_controls, "nominal cart-pole (CartPole-v1), seed 0")

    def request_identify(self, from_button: bool = False) -> None:
        """Recompute the identification with the current parameters (coalesced)."""
        self.playback.stop()
        self._from_button = from_button
        p = self.session.params
        with self.view_lock:
            if self._shown is not None and identify_key(self._shown) != identify_key(p):
                self.legend.content = V.prediction_legend(self._shown, self.scale,
                                                          f"⏳ identifying {cartpole_ran_with(p.physics, p.seed)}…")
        self.session.request("identify", self.show_identify)

    # -- views ----------------------------------------------------------------------------------
    def show_identify(self, result: CartPoleIdentifyResult | Exception) -> None:
        """Publish an identification to the cart-pole's plots and scene (one atomic update)."""
        if isinstance(result, Exception):
            self.say(f"**⚠ cart-pole identification failed:** {result}")
            return
        self.playback.stop()
        with self.view_lock, self.client.atomic():
            self.draw(result, restyle=self._shown is None or self._shown.samples != result.samples)
            self._shown = result
            self.ood.content = cartpole_ood_markdown(result.in_distribution, CARTPOLE_TRAINING_LIMITS)
            self.tab.status.content = (f"identified the cart-pole ({cartpole_ran_with(result.params, result.seed)}) in "
                                       f"{result.timings['total']:.0f} ms")
            self.scene.show_identify(result)
        self.client.flush()
        self.session.note_view(cartpole_plots_drawn=True, identify_shown_seed=result.seed,
                               identify_shown_g=result.params["g"])
        if self._from_button:
            self._from_button = False
            self.toast("Identify", f"done ({result.timings['total']:.0f} ms)")

    def draw(self, r: CartPoleIdentifyResult, restyle: bool = False) -> None:
        scale = self.scale
        for handle, build, height in ((self.theta_plot, V.theta_plot, "cp_theta"), (self.x_plot, V.x_plot, "cp_x")):
            data, series, bands, scales, axes = build(r, scale)
            handle.data = data
            if restyle:
                handle.series, handle.bands, handle.axes, handle.height = series, bands, axes, self.height(height)
        data, series, scales, axes = V.force_strip(r, scale)
        self.force_plot.data = data
        if restyle:
            self.force_plot.series, self.force_plot.axes = series, axes
            self.force_plot.height = self.height("cp_force")
            self.force_legend.content = V.force_legend(scale)
        data, series, scales, axes = V.cartpole_eigen_plot(r, scale)
        self.eigen_plot.data, self.eigen_plot.scales = data, scales
        if restyle:
            self.eigen_plot.series, self.eigen_plot.axes = series, axes
        self.eigen_legend.content = V.cartpole_eigen_legend(r, scale)
        self.numbers.content = cartpole_identify_markdown(r)
        self.timing.content = f"identified in {r.timings['total']:.0f} ms"
        self.legend.content = V.prediction_legend(r, scale)

    def restyle(self) -> None:
        """Re-send series, axes and heights after a change of scale or layout."""
        if self._shown is not None:
            self.draw(self._shown, restyle=True)
        self.mpc.restyle()

    def show_current(self) -> None:
        """Put the last identification back into the scene (after a switch back to the cart-pole)."""
        if self._shown is not None:
            self.scene.show_identify(self._shown)

    # -- playback -------------------------------------------------------------------------------
    def play_identify(self) -> None:
        result = self._shown
        if result is None:
            return
        self.toast("Play the motion", "window, then the true cart-pole and the predicted ghost side by side")
        self.playback.start(self._play, result)

    def _play(self, r: CartPoleIdentifyResult) -> None:
        replay_identification(self, r, len(r.window_state) + 1 + len(r.truth_state))

    def close(self) -> None:
        self.session.close()
