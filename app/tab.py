"""One explorer tab: its GUI, its callbacks and the identification view, for one viser client.

In the control panel: the system selector (pendulum | cart-pole, :mod:`app.system_switch`;
the cart-pole's view is :mod:`app.cartpole_tab`), the lecture folder (presets, the step-through with next/back, the
layout and presentation-scale toggles, reset camera: :mod:`app.tab_lecture`), sliders for g, m, l (training range
0.4–1.6 × nominal marked, 0.2–2 × allowed and flagged "out of distribution"), the seed,
solver and posterior samples, the window length N (identify from the last N of the 30 observed
steps; the readout below it gives the posterior's width and the eigenvalue cloud's spread), the
swing-up's excitation and its steps K (:mod:`app.mpc_stream`), and the buttons. Three plot panels (:mod:`app.layout`): the
window and the prediction on one time axis with the torques below, the eigenvalues near
λ = 1 with the identified and true frequency, and the swing-up (:mod:`app.mpc_stream`). The
scene (:mod:`app.scene`) shows the pendulum, ghosts of the predicted motion and the tip paths.

Nothing waits silently: every control change asks for a new identification (coalesced, see
:mod:`app.session`); every button answers with a notification. A value the tab sends is
checked against the API's limits (:mod:`app.limits`) first: a refused one leaves the session
unchanged, puts the control back and says why in the status line (:mod:`app.tab_controls`, as
the cart-pole's; the replay of an identification is :mod:`app.replay`'s). Writes to a tab's GUI and
scene happen under :attr:`ExplorerTab.view_lock`, so the computing thread and the playback
thread never interleave; the callbacks are registered only once the GUI and the scene exist.
"""

from __future__ import annotations

import threading
from typing import Any

import viser

from app import layout, tab_controls, tab_lecture, views
from app import plot_style as S
from app.limits import PARAM_LIMITS, TRAINING_LIMITS, WINDOW_LENGTH_RANGE
from app.mpc_stream import MPCStream
from app.playback import Playback
from app.replay import replay_identification
from app.scenario import IdentifyResult
from app.scene import PendulumScene
from app.session import ExplorerParams, Session
from app.system_switch import SystemSwitch
from app.tab_lecture import NEXT

INTRO = """**Few-shot system identification.** A pendulum is driven by random torques for 30 steps
(1.5 s). From those 30 observations alone the model infers a *linear* system in a learned
latent space, predicts what the pendulum does next, and swings it up with MPC."""

STEP_EIGEN = """The identified discrete-time matrix A has eigenvalues λ. Inside the unit circle a mode
decays; the angle of λ is how far the mode turns per step, so ω = |arg λ|/dt. Green: the true
small-angle pendulum, exp(±iω₀dt) with ω₀ = √(3g/2l). Ringed: λ*, the oscillating mode that
moves the rod most in the window."""

#: the sliders: (parameter, unit, step)
SLIDERS = (("g", "m/s²", 0.1), ("m", "kg", 0.01), ("l", "m", 0.01))
#: the identification's controls' labels (:func:`app.tab_controls.add_identify_controls`)
IDENTIFY_LABELS = {"seed": "seed", "new_excitation": "New excitation", "solver": "solver",
                   "samples": "posterior samples K", "identify_button": "Identify", "play_button": "Play the motion"}
#: the window-length slider's label
WINDOW_LENGTH_LABEL = "window length N (steps)"



def _identify_key(p: ExplorerParams | IdentifyResult) -> tuple:
    return (p.g, p.m, p.l, p.seed, p.solver, p.samples, p.window_length)


class ExplorerTab:
    """GUI, scene and callbacks of one browser tab. ``lecture``: start in the lecture layout."""

    def __init__(self, client: viser.ClientHandle, session: Session, lecture: bool = False,
                 cartpole: Any | None = None) -> None:
        self.client = client
        self.session = session
        #: the system selector and the cart-pole (``cartpole``: the server's app.cartpole_backend.CartPoleBackend)
        self.switch = SystemSwitch(self, cartpole)
        self.view_lock = threading.RLock()
        self.playback = Playback(client.flush, name=f"playback-{session.session_id}")
        self.lecture = lecture
        self.scale = S.PRESENTATION if lecture else 1.0
        self.mpc = MPCStream(self)
        self.stage = -1  # the step-through's stage (-1: not started)
        self._shown: IdentifyResult | None = None
        self._identify_from_button = False
        self._planet_draws = 0
        self._build_gui()
        self.scene = PendulumScene(client, self.session.params.l)
        self.scene.frame(self.session.params.l, reset=True)
        layout.apply(client.gui, self.panels, lecture)
        self._wire_callbacks()  # last: a callback may run as soon as it is registered

    # -- construction ---------------------------------------------------------------------------
    def height(self, plot: str) -> int:
        """Height (px) of ``plot`` in the current layout and scale."""
        return layout.plot_height("lecture" if self.lecture else "compact", plot, self.scale)

    def _build_gui(self) -> None:
        gui = self.client.gui
        p = self.session.params
        gui.configure_theme(dark_mode=False, show_logo=False, show_share_button=False)
        self.style = gui.add_html(S.stylesheet(self.scale))
        self.intro = gui.add_markdown(INTRO)
        self.switch.build(gui)
        tab_lecture.build_folder(self, gui)
        self.reset_button = gui.add_button("Reset", icon=viser.Icon.REFRESH, hint="nominal pendulum, seed 0")
        with gui.add_folder("1 · The pendulum") as pendulum_folder:
            self.sliders: dict[str, viser.GuiSliderHandle] = tab_controls.add_sliders(
                gui, p, {name: (f"{name} ({unit})", unit, step) for name, unit, step in SLIDERS},
                PARAM_LIMITS, TRAINING_LIMITS)
            self.ood = gui.add_markdown("")
        with gui.add_folder("2 · Excite, identify, predict") as identify_folder:
            tab_controls.add_identify_controls(self, gui, p, IDENTIFY_LABELS, "torques")
            lo, hi = WINDOW_LENGTH_RANGE
            self.window_length = gui.add_slider(
                WINDOW_LENGTH_LABEL, min=lo, max=hi, step=1, initial_value=p.window_length,
                marks=((lo, str(lo)), (hi, str(hi))),
                hint="identify from the last N of the 30 observed steps: fewer steps, a wider posterior?")
            self.posterior = gui.add_markdown("")
        with gui.add_folder("3 · Swing up with MPC") as mpc_folder:
            self.mpc.build_controls(gui, p)
        #: the pendulum's folders, and with the lecture's presets and step-through what hides for the cart-pole
        self.pendulum_folders = [pendulum_folder, identify_folder, mpc_folder]
        self.pendulum_controls = [*self.pendulum_folders, self.preset_buttons, self.notice, self.stage_buttons,
                                  self.stage_text]
        self.playback_text = gui.add_markdown("")
        self.status = gui.add_markdown("")
        self._build_panels()

    def _build_panels(self) -> None:
        gui = self.client.gui
        ident, scale = views.placeholder_identify(), self.scale
        pred_panel, eigen_panel, mpc_panel = gui.add_panel(), gui.add_panel(), gui.add_panel()
        self.panels = layout.Panels(pred_panel, eigen_panel, mpc_panel)
        off = {"show": False}
        #: the panels' tabs (the cart-pole puts its plots into them) and the pendulum's plots in them
        self.pred_tab = pred_panel.add_tab("Window → prediction", viser.Icon.CHART_LINE)
        self.eigen_tab = eigen_panel.add_tab("Eigenvalues", viser.Icon.CHART_DOTS)
        with self.pred_tab:
            data, series, bands, scales, axes = views.timeline_plot(ident, scale)
            self.timeline_plot = gui.add_uplot(data, series, bands=bands, scales=scales, axes=axes, legend=off,
                                               height=self.height("timeline"))
            self.timeline_legend = gui.add_html(views.timeline_legend(ident, scale, "waiting for the first identification…"))
            data, series, scales, axes = views.torque_strip(ident, scale)
            self.torque_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off,
                                             height=self.height("torque"))
            self.torque_legend = gui.add_html(views.torque_legend(scale))
            with gui.add_folder("θ̇: predicted vs true", expand_by_default=False) as theta_dot_folder:
                data, series, bands, scales, axes = views.theta_dot_plot(ident, scale)
                self.theta_dot_plot = gui.add_uplot(data, series, bands=bands, scales=scales, axes=axes,
                                                    legend=off, height=self.height("theta_dot"))
                self.theta_dot_legend = gui.add_html(views.theta_dot_legend(ident, scale))
        with self.eigen_tab:
            data, series, scales, axes = views.eigen_plot(ident, scale)
            self.eigen_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off,
                                            cursor={"show": False}, aspect=1.0)
            self.eigen_legend = gui.add_html(views.eigen_legend(ident, scale))
            self.frequency = gui.add_markdown("")
            with gui.add_folder("what the eigenvalues mean", expand_by_default=False) as eigen_folder:
                gui.add_markdown(STEP_EIGEN)
        self.mpc.build_panel(gui, mpc_panel)
        self.panel_items = [self.timeline_plot, self.timeline_legend, self.torque_plot, self.torque_legend,
                            theta_dot_folder, self.eigen_plot, self.eigen_legend, self.frequency, eigen_folder,
                            *self.mpc.panel_items]

    def _controls(self) -> dict[str, Any]:
        return {**self.sliders, "seed": self.seed, "solver": self.solver, "samples": self.samples,
                "window_length": self.window_length, "excitation": self.mpc.excitation,
                "excitation_steps": self.mpc.excitation_steps}

    def _wire_callbacks(self) -> None:
        controls = self._controls()
        for name, handle in controls.items():
            handle.on_update(tab_controls.control_callback(self._changed, name, handle,
                                                           identify=name not in tab_controls.SWING_UP_CONTROLS))
        # a value the tab sent while its GUI was being built reached the control but no callback
        p = self.session.params
        early = {name: handle.value for name, handle in controls.items() if handle.value != getattr(p, name)}
        if early:
            self._changed(False, **early)  # checked like any other; the tab's first identification follows
        self.new_excitation.on_click(lambda _e: self._next_seed())
        self.identify_button.on_click(lambda _e: self.request_identify(from_button=True))
        self.play_button.on_click(lambda _e: self.play_identify())
        self.reset_button.on_click(lambda _e: self._reset())
        self.camera_button.on_click(lambda _e: self.reset_camera())
        self.preset_buttons.on_click(lambda _e: self.apply_preset(str(self.preset_buttons.value)))
        self.stage_buttons.on_click(lambda _e: self.go_to_stage(self.stage + (1 if self.stage_buttons.value == NEXT
                                                                              else -1)))
        self.mpc.wire()
        self.switch.wire()
        self.lecture_toggle.on_update(lambda e: self.set_lecture(bool(self.lecture_toggle.value))
                                      if getattr(e, "client", None) is not None else None)
        self.scale_toggle.on_update(lambda e: self.set_scale(S.PRESENTATION if self.scale_toggle.value else 1.0)
                                    if getattr(e, "client", None) is not None else None)
        gui = self.client.gui
        gui.add_command("Toggle presentation scale", hotkey="P").on_trigger(
            lambda _e: self.set_scale(1.0 if self.scale > 1.0 else S.PRESENTATION))
        gui.add_command("Toggle lecture layout", hotkey="L").on_trigger(lambda _e: self.set_lecture(not self.lecture))
        gui.add_command("Reset camera", hotkey="C").on_trigger(lambda _e: self.reset_camera())
        gui.add_command("Next lecture stage", hotkey="N").on_trigger(lambda _e: self.go_to_stage(self.stage + 1))
        gui.add_command("Previous lecture stage", hotkey="B").on_trigger(lambda _e: self.go_to_stage(self.stage - 1))
        self.client.camera.on_update(self._camera_moved)

    def _camera_moved(self, camera: Any) -> None:
        self.session.note_view(camera_position=[round(float(v), 5) for v in camera.position],
                               camera_look_at=[round(float(v), 5) for v in camera.look_at])

    # -- feedback -------------------------------------------------------------------------------
    def toast(self, title: str, body: str, color: str | None = None) -> None:
        """A notification that closes itself: every button says that it ran."""
        try:
            self.client.add_notification(title, body, auto_close_seconds=3.0, with_close_button=True, color=color)
        except Exception:  # the tab is closing
            pass

    def say(self, text: str) -> None:
        """One line in the status field."""
        with self.view_lock:
            self.status.content = text

    # -- callbacks ------------------------------------------------------------------------------
    def _changed(self, identify: bool = True, **changes: Any) -> None:
        tab_controls.change(self, self._show_controls, identify, changes)

    def _show_controls(self, p: ExplorerParams) -> None:
        """Set every control to the session's parameters ``p`` (no callback reacts)."""
        for name, slider in self.sliders.items():
            slider.value = float(getattr(p, name))
        self.seed.value = p.seed
        self.solver.value = p.solver
        self.samples.value = p.samples
        self.window_length.value = p.window_length
        self.mpc.excitation.value = p.excitation
        self.mpc.excitation_steps.value = p.excitation_steps

    def _next_seed(self) -> None:
        tab_controls.next_seed(self, "torques")

    def _reset(self) -> None:
        if self.switch.reset():  # the cart-pole is shown: it resets
            return
        tab_controls.reset(self, self._show_controls, "nominal pendulum, seed 0")

    def apply_preset(self, name: str) -> None:
        """Set the sliders to the preset ``name``, say what to notice, identify."""
        tab_lecture.apply_preset(self, name)

    def go_to_stage(self, index: int) -> None:
        """Enter stage ``index`` of the step-through (clamped): say what to notice, do its action."""
        tab_lecture.go_to_stage(self, index)

    def set_lecture(self, lecture: bool) -> None:
        """Switch between the lecture and the compact layout."""
        with self.view_lock, self.client.atomic():
            self.lecture = lecture
            self.lecture_toggle.value = lecture
            layout.apply(self.client.gui, self.panels, lecture)
            self._restyle()
        self.toast("Layout", "lecture: large plots side by side" if lecture else "compact: one column of plots")

    def set_scale(self, scale: float) -> None:
        """Switch the presentation scale (fonts and lines) on (``PRESENTATION``) or off (1)."""
        with self.view_lock, self.client.atomic():
            self.scale = scale
            self.scale_toggle.value = scale > 1.0
            self.style.content = S.stylesheet(scale)
            self._restyle()
        self.toast("Presentation scale", "on: fonts ≥ 16 px, thick lines" if scale > 1.0 else "off")

    def reset_camera(self) -> None:
        if self.switch.reset_camera():
            return
        with self.view_lock:
            self.scene.frame(self.session.params.l, reset=True)
        self.toast("Camera", "back to the side view of the swing plane")

    def request_identify(self, from_button: bool = False) -> None:
        """Recompute the identification with the tab's current parameters (coalesced)."""
        self.playback.stop()
        self._identify_from_button = from_button
        p = self.session.params
        with self.view_lock:
            if self._shown is not None and _identify_key(self._shown) != _identify_key(p):
                self.timeline_legend.content = views.timeline_legend(
                    self._shown, self.scale, f"⏳ identifying {views.ran_with(p.g, p.m, p.l, p.seed)}…")
        self.session.request("identify", self.show_identify)

    # -- views ----------------------------------------------------------------------------------
    def show_identify(self, result: IdentifyResult | Exception) -> None:
        """Publish an identification to this tab's GUI and scene (one atomic update)."""
        if isinstance(result, Exception):
            self.say(f"**⚠ identification failed:** {result}")
            return
        self.playback.stop()
        again = self._shown is not None and _identify_key(self._shown) == _identify_key(result)
        with self.view_lock, self.client.atomic():
            self._draw_identify(result, restyle=self._shown is None or self._shown.samples != result.samples)
            self._shown = result
            self.ood.content = views.ood_markdown(result.in_distribution, TRAINING_LIMITS)
            self.status.content = f"identified {views.ran_with(result.g, result.m, result.l, result.seed)} in " \
                                  f"{result.timings['total']:.0f} ms"
            self.scene.show_identify(result)
            if self.scene.framed_length != result.l:
                self.scene.frame(result.l)
        self.client.flush()
        if self._identify_from_button:
            self._identify_from_button = False
            self.toast("Identify", ("nothing changed: the same window gives the same result" if again else
                                    "done") + f" ({result.timings['total']:.0f} ms)")

    def _draw_identify(self, r: IdentifyResult, restyle: bool = False) -> None:
        scale = self.scale
        data, series, bands, scales, axes = views.timeline_plot(r, scale)
        self.timeline_plot.data = data
        if restyle:
            self.timeline_plot.series, self.timeline_plot.bands, self.timeline_plot.axes = series, bands, axes
            self.timeline_plot.height = self.height("timeline")
        data, series, scales, axes = views.torque_strip(r, scale)
        self.torque_plot.data = data
        if restyle:
            self.torque_plot.series, self.torque_plot.axes = series, axes
            self.torque_plot.height = self.height("torque")
        data, series, bands, scales, axes = views.theta_dot_plot(r, scale)
        self.theta_dot_plot.data = data
        if restyle:
            self.theta_dot_plot.series, self.theta_dot_plot.axes = series, axes
            self.theta_dot_plot.height = self.height("theta_dot")
        data, series, scales, axes = views.eigen_plot(r, scale)
        self.eigen_plot.data = data
        self.eigen_plot.scales = scales
        if restyle:
            self.eigen_plot.series, self.eigen_plot.axes = series, axes
            self.torque_legend.content = views.torque_legend(scale)
            self.theta_dot_legend.content = views.theta_dot_legend(r, scale)
        self.eigen_legend.content = views.eigen_legend(r, scale)
        self.frequency.content = views.frequency_markdown(r)
        self.timing.content = views.timing_markdown(r)
        self.posterior.content = views.posterior_markdown(r)
        self.timeline_legend.content = views.timeline_legend(r, scale)

    def _restyle(self) -> None:
        """Re-send series, axes and heights after a change of scale or layout."""
        if self._shown is not None:
            self._draw_identify(self._shown, restyle=True)
        self.mpc.restyle()
        self.switch.restyle()

    # -- playback of an identification --------------------------------------------------------------
    def play_identify(self, window_only: bool = False) -> None:
        """Replay the last identification in real time with a step/time counter
        (``window_only``: the 30 observed steps and no more)."""
        result = self.session.identify_result
        if result is None:
            return
        self.toast("Play the motion", "the observed window" if window_only else
                   "window, then the true rod and the predicted ghost side by side")
        self.playback.start(self._play_identify, result, window_only)

    def _play_identify(self, r: IdentifyResult, window_only: bool) -> None:
        replay_identification(self, r, len(r.window_state) + 1 if window_only else PendulumScene.replay_steps(r))

    def snapshot(self) -> dict[str, Any]:
        """What this tab shows (``GET /api/sessions``): the pendulum session's summary, the shown
        ``system`` and, once the tab showed it, the ``cartpole`` session's."""
        return {**self.session.snapshot(), **self.switch.snapshot()}

    def close(self) -> None:
        self.playback.stop()
        self.switch.close()
        self.session.close()
