"""The swing-up panel of one explorer tab: MPC streamed as it computes, beside the same task
solved with the true dynamics, marked stale when the controls move on, replayed on demand.

- **Streaming.** "Run MPC" asks the tab's session for a swing-up
  (:func:`app.scenario.run_mpc`); every control step comes back as an
  :class:`~app.scenario.MPCProgress` on the computing thread and is drawn at once (the plot,
  the 3-D rod and "step k / 200"), never faster than the pendulum's own pace and at most one
  frame per :data:`STREAM_FRAME_S`.
- **Side by side.** The session solves the same swing-up with the true dynamics (the iLQR
  reference, :func:`app.scenario.run_reference`) in lockstep with it: each step carries the
  reference up to the same step, and the plots, the translucent black rod and both returns
  show the two side by side: the gap is the cost of identifying.
- **Excitation steps.** K (1 … 30, :data:`app.scenario.DEFAULT_EXCITATION_STEPS` by default):
  model-free pumping steps before the MPC acts; below 30 the controller identifies from the
  window it has, which grows to 30 (a model that reads only whole windows refuses K < 30, and
  the panel says why).
- **Posterior width.** Below the torques: the mean posterior std of d of the identification
  behind each step (during the excitation that of the steps so far, the window growing from
  one step to 30) and the window length it read (:mod:`app.scenario.posterior_track`).
- **Stale.** A finished swing-up is greyed and labelled with the parameters it ran with the
  moment a control (g, m, l, seed, excitation, excitation steps) no longer matches them.

Writes to the GUI and the scene happen under the tab's view lock.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Protocol

import numpy as np
import viser

from app import views
from app.limits import EXCITATION_STEPS_RANGE
from app.playback import Playback
from app.scenario import MPC_HORIZON, MPC_STEPS, MPCProgress, MPCResult
from app.scene import PendulumScene
from app.session import Cancelled, ExplorerParams, Session
from vcnode.mpc.excitation import EXCITATIONS

STEP_MPC = """Swing-up from hanging down: K steps of excitation (*excitation steps K*, 30 by default;
*pump*: full torque along the velocity in the lower half; *perlin*: the seed's random torques),
then at every step the controller re-identifies the system from the last 30 steps (below 30:
from all the steps so far, a window that grows), plans 24 steps ahead with a quadratic program
in the latent space, applies the first torque and repeats. Dashed black:
the same pendulum swung up by iLQR on the *true* equations (what a perfect identification
could do). Success (strict): upright within 0.1 rad and 0.5 rad/s for the last 50 steps.
Below the torques: how wide the posterior of each step's identification was (mean σ of the
embedding d) and how many observed steps N it read: the window grows from 1 to 30 (during the
excitation and, for K < 30, while the MPC acts), and a model whose posterior is calibrated grows
surer as it does."""
#: the excitation-steps control's label and its one-line explanation beside it
EXCITATION_STEPS_LABEL = "excitation steps K"
EXCITATION_STEPS_NOTE = ("steps of model-free pumping before the MPC acts; below 30 it identifies from the window it "
                         "has, which grows")

#: the fastest the stream redraws (s between frames; the last step is always drawn)
STREAM_FRAME_S = 0.04


class TabView(Protocol):
    """What the panel needs of its tab (:class:`app.tab.ExplorerTab`)."""

    client: viser.ClientHandle
    session: Session
    scene: PendulumScene
    view_lock: threading.RLock
    scale: float
    playback: Playback
    playback_text: Any

    def height(self, plot: str) -> int: ...

    def toast(self, title: str, body: str, color: str | None = None) -> None: ...

    def say(self, text: str) -> None: ...


def _x_range(p: MPCProgress) -> list[float]:
    """The swing-up's time axis (s): the episode and one plan beyond it."""
    return [0.0, float((p.steps + MPC_HORIZON) * p.dt)]


def mpc_key(p: ExplorerParams) -> tuple:
    """What a swing-up depends on: g, m, l, seed, excitation and excitation steps."""
    return (p.g, p.m, p.l, p.seed, p.excitation, p.excitation_steps)


def _ran_extra(p: ExplorerParams) -> str:
    """The swing-up's own controls, for :func:`app.views.ran_with`: ``, pump, K = 30``."""
    return f", {p.excitation}, K = {p.excitation_steps}"


class MPCStream:
    """The swing-up controls, panel and stream of one tab (see the module docstring)."""

    def __init__(self, tab: TabView) -> None:
        self.tab = tab
        self.result: MPCResult | None = None
        self.ran_with: ExplorerParams | None = None
        self.stale = False
        self._t0 = 0.0
        self._last = 0.0
        self._solve: list[float] = []

    # -- construction ---------------------------------------------------------------------------
    def build_controls(self, gui: Any, params: ExplorerParams) -> None:
        """The excitation choice, its steps K (with a line saying what they are) and the buttons,
        in the control panel's current folder."""
        self.excitation = gui.add_dropdown("excitation (first K steps)", EXCITATIONS, initial_value=params.excitation,
                                           hint="pump: energy pumping, model-free; perlin: seeded Perlin torques")
        lo, hi = EXCITATION_STEPS_RANGE
        self.excitation_steps = gui.add_slider(EXCITATION_STEPS_LABEL, min=lo, max=hi, step=1,
                                               initial_value=params.excitation_steps,
                                               marks=((lo, str(lo)), (hi, str(hi))), hint=EXCITATION_STEPS_NOTE)
        self.excitation_steps_note = gui.add_markdown(EXCITATION_STEPS_NOTE)
        self.button = gui.add_button("Run MPC (swing-up)", icon=viser.Icon.PLAYER_PLAY,
                                     hint="the learned MPC, streamed, beside iLQR on the true dynamics")
        self.replay_button = gui.add_button("Replay the swing-up", icon=viser.Icon.PLAYER_PLAY, disabled=True)

    def build_panel(self, gui: Any, panel: Any) -> None:
        """The plots of the swing-up in ``panel`` (a viser panel)."""
        progress, scale, h = views.empty_progress(), self.tab.scale, self.tab.height
        off = {"show": False}
        #: the panel's tab (the cart-pole's swing-up goes into it too) and this panel's items in it
        self.panel_tab = panel.add_tab("Swing-up (MPC)", viser.Icon.ROCKET)
        with self.panel_tab:
            self.status = gui.add_markdown("not run yet: press **Run MPC**")
            data, series, scales, axes = views.mpc_plot(progress, MPC_HORIZON, scale)
            self.plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off, height=h("mpc"))
            self.legend = gui.add_html(views.mpc_legend(scale))
            data, series, scales, axes = views.mpc_torque_plot(progress, MPC_HORIZON, scale)
            self.torque_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off, height=h("mpc_torque"))
            self.torque_legend = gui.add_html(views.mpc_torque_legend(scale))
            data, series, scales, axes = views.posterior_width_plot(progress, _x_range(progress), scale)
            self.posterior_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off,
                                                height=h("posterior"))
            self.posterior_legend = gui.add_html(views.posterior_width_legend(scale))
            with gui.add_folder("cost", expand_by_default=False) as cost_folder:
                data, series, scales, axes = views.cost_plot(progress, MPC_HORIZON, scale)
                self.cost_plot = gui.add_uplot(data, series, scales=scales, axes=axes, legend=off, height=h("cost"))
                self.cost_legend = gui.add_html(views.cost_legend(scale))
            with gui.add_folder("how the swing-up works", expand_by_default=False) as how_folder:
                gui.add_markdown(STEP_MPC)
        self.panel_items = [self.status, self.plot, self.legend, self.torque_plot, self.torque_legend,
                            self.posterior_plot, self.posterior_legend, cost_folder, how_folder]

    def wire(self) -> None:
        """Register the buttons' callbacks (last: a callback may run at once)."""
        self.button.on_click(lambda _e: self.request())
        self.replay_button.on_click(lambda _e: self.replay())

    # -- computing and streaming ------------------------------------------------------------------
    def request(self) -> None:
        """Run the swing-up with the current parameters, streaming it as it computes."""
        tab = self.tab
        tab.playback.stop()
        p = tab.session.params
        with tab.view_lock, tab.client.atomic():
            self.result, self.ran_with, self.stale = None, p, False
            self._t0 = time.perf_counter()
            self._last = 0.0
            self._solve = []
            self.replay_button.disabled = True
            self.status.content = (f"⏳ **starting the swing-up**: step 0 / {MPC_STEPS} · "
                                   f"{views.ran_with(p.g, p.m, p.l, p.seed, _ran_extra(p))}")
            self.draw(views.empty_progress(excitation_steps=p.excitation_steps), stale=False, restyle=True)
        tab.client.flush()
        tab.toast("Run MPC", f"swing-up started ({MPC_STEPS} steps, streamed as it computes; "
                             f"{views.REFERENCE_LABEL} beside it)")
        tab.session.request("mpc", self.show, progress=self._stream)

    def _stream(self, p: MPCProgress) -> None:
        """One streamed step of the running swing-up (called by the computing thread)."""
        tab = self.tab
        if np.isfinite(p.solve_s):
            self._solve.append(p.solve_s)
        ahead = self._t0 + p.k * p.dt - time.perf_counter()
        if ahead > 0:  # faster than real time: keep to the pendulum's own pace
            time.sleep(min(ahead, p.dt))
        now = time.perf_counter()
        if p.k > 2 and p.k < p.steps and now - self._last < STREAM_FRAME_S:
            return
        self._last = now
        ran = self.ran_with
        with tab.view_lock, tab.client.atomic():
            self.draw(p, stale=False)
            tab.scene.show_mpc(p, ran.l if ran is not None else tab.session.params.l)
            self.status.content = "⏳ " + views.mpc_markdown(p, None, self._solve)
        tab.client.flush()
        tab.session.note_view(mpc_stream_step=p.k, mpc_reference_shown=p.reference is not None)

    def show(self, result: MPCResult | Exception) -> None:
        """The finished swing-up: final plots and outcome; stale at once if the controls moved on."""
        tab = self.tab
        if isinstance(result, Cancelled):
            tab.say("MPC stopped: the controls changed before the episode finished.")
            with tab.view_lock:
                self.status.content = "⚠ **stopped**: the controls changed before the swing-up finished"
            return
        if isinstance(result, Exception):
            with tab.view_lock:
                self.status.content = f"**⚠ MPC failed:** {result}"
            return
        final = views.mpc_progress(result, len(result.torques))
        with tab.view_lock, tab.client.atomic():
            self.result = result
            self.draw(final, stale=False)
            tab.scene.show_mpc(final, result.l)
            self.status.content = views.mpc_markdown(final, result, self._solve)
            self.replay_button.disabled = False
        tab.client.flush()
        tab.session.note_view(mpc_stream_step=final.k, mpc_stale=False, mpc_reference_shown=result.reference is not None)
        ref = result.reference
        against = "" if ref is None else f" · {views.REFERENCE_LABEL}: {-ref.total_cost:.1f}"
        tab.toast("Swing-up finished", ("✓ swung up and held" if result.success else "✗ not swung up") +
                  f" · return {-result.total_cost:.1f}{against}", color="green" if result.success else "red")
        self.mark_stale()

    # -- drawing ------------------------------------------------------------------------------------
    def draw(self, p: MPCProgress, stale: bool, restyle: bool = False) -> None:
        """Send the plots of ``p`` (``restyle``: series, axes and heights too)."""
        scale, h = self.tab.scale, self.tab.height
        for handle, build, height in ((self.plot, views.mpc_plot, "mpc"),
                                      (self.torque_plot, views.mpc_torque_plot, "mpc_torque")):
            data, series, scales, axes = build(p, MPC_HORIZON, scale, stale)
            handle.data = data
            if restyle:
                handle.series, handle.axes, handle.height = series, axes, h(height)
        data, series, scales, axes = views.posterior_width_plot(p, _x_range(p), scale, stale)
        self.posterior_plot.data, self.posterior_plot.scales = data, scales
        if restyle:
            self.posterior_plot.series, self.posterior_plot.axes = series, axes
            self.posterior_plot.height = h("posterior")
            self.posterior_legend.content = views.posterior_width_legend(scale)
        data, series, scales, axes = views.cost_plot(p, MPC_HORIZON, scale)
        self.cost_plot.data = data
        if restyle:
            self.cost_plot.series, self.cost_plot.axes, self.cost_plot.height = series, axes, h("cost")
            self.legend.content = views.mpc_legend(scale)
            self.torque_legend.content = views.mpc_torque_legend(scale)
            self.cost_legend.content = views.cost_legend(scale)

    def restyle(self) -> None:
        """Redraw after a change of scale or layout."""
        r = self.result
        self.draw(views.mpc_progress(r, len(r.torques)) if r is not None else views.empty_progress(),
                  stale=self.stale, restyle=True)

    def mark_stale(self) -> None:
        """Grey the swing-up and label it with its parameters once the controls differ from them."""
        tab = self.tab
        ran = self.ran_with
        if ran is None or self.result is None:
            return
        stale = mpc_key(ran) != mpc_key(tab.session.params)
        if stale == self.stale:
            return
        with tab.view_lock, tab.client.atomic():
            self.stale = stale
            r = self.result
            final = views.mpc_progress(r, len(r.torques))
            self.draw(final, stale=stale, restyle=True)
            label = views.ran_with(ran.g, ran.m, ran.l, ran.seed, _ran_extra(ran))
            self.status.content = (f"⚠ **stale**: this swing-up ran with {label}; press **Run MPC** for the "
                                   f"current controls" if stale else views.mpc_markdown(final, r, self._solve))
        tab.session.note_view(mpc_stale=stale)

    # -- replay -------------------------------------------------------------------------------------
    def replay(self) -> None:
        """Replay the last swing-up in real time (plots, rods, counter)."""
        r = self.result
        if r is None:
            return
        self.tab.toast("Replay", f"the swing-up, {len(r.torques)} steps in real time")
        self.tab.playback.start(self._replay, r)

    def _replay(self, r: MPCResult) -> None:
        tab = self.tab
        T = len(r.torques)

        def frame(k: int) -> None:
            p = views.mpc_progress(r, k)
            with tab.view_lock, tab.client.atomic():
                self.draw(p, stale=self.stale)
                tab.scene.show_mpc(p, r.l)
                tab.playback_text.content = f"▶ replay **step {k} / {T}** · t = {k * r.dt:.2f} s"

        if tab.playback.paced(T + 1, r.dt, frame):
            with tab.view_lock:
                tab.playback_text.content = ""
