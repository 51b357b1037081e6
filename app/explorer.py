"""The viser explorer: one GUI and one 3D scene per browser tab, driven by :class:`~app.session.Session`.

Each tab (viser client) gets an :class:`ExplorerTab`: sliders for g, m, l (training range
0.4–1.6 × nominal marked, 0.2–2 × allowed and flagged "out of distribution"), the seed and
"new excitation", the solver and the number of posterior samples, buttons identify / run
MPC / reset; plots (uPlot) of the inference window, the prediction against the truth with
the band of the posterior samples, the eigenvalues in the complex plane with the unit
circle and the posterior cloud, identified vs true frequency; during MPC the 24-step plan,
the closed loop and the running cost. The scene shows the pendulum at the current state,
translucent ghosts of the predicted motion and the tip paths (window, truth, prediction).

Every control change asks the tab's session for a new identification (coalesced, see
:mod:`app.session`), so the views follow a slider while it moves. A value the tab sends is
checked against the API's limits (:mod:`app.limits`) before anything uses it: a refused one
(a page driving the websocket directly can send any number) leaves the session unchanged,
puts the control back and says why in the status line. Writes to a tab's GUI and scene
happen under the tab's ``_view_lock``: the computing thread and the MPC playback thread
never interleave. The callbacks are registered only once the GUI and the scene exist, so an
early message from the tab never finds half a tab.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import viser

from app import views
from app.memory import Reaper
from app.recorder import open_session_recording
from vcnode.recording.session import SessionRecording
from app.limits import MAX_SAMPLES, MAX_SEED, PARAM_LIMITS, TRAINING_LIMITS
from app.session import Cancelled, Session
from vcnode.mpc.excitation import EXCITATIONS
from app.scenario import SOLVERS, WINDOW, IdentifyResult, MPCResult

INTRO = """**Few-shot system identification.** A pendulum (a rod of mass *m*, length *l*, under
gravity *g*) is driven by random torques for 30 steps (1.5 s). From those 30 observations
alone, the model infers a *linear* system in a learned latent space, then predicts what the
pendulum does next. Move a slider: the pendulum changes, the same torques are replayed, and
everything below is recomputed."""

STEP_SYSTEM = """Choose the physics. The model was trained on pendulums
with each parameter in 0.4–1.6 × nominal (marked); beyond that it is *out of distribution*."""

STEP_EXCITE = """The seed fixes the start state and two
Perlin-noise torque sequences (one for the 30-step window, one for the 30 steps predicted).
An LSTM reads the window and returns a posterior over a dynamics embedding *d*; its mean
gives the latent system z' = A z + B u + o."""

STEP_PREDICT = """From the current state, the model rolls its latent system
forward under the new torques (solver: *exact* = matrix exponential; rk4, euler, dopri5
integrate the ODE). Orange: prediction for the mean *d*; band: K posterior samples of *d*;
green: what the simulator actually does. In the 3D view the ghosts show predicted poses."""

STEP_EIGEN = """The identified discrete-time matrix A has eigenvalues λ
(orange; faint: posterior samples). Inside the unit circle a mode decays, outside it
grows; the angle of λ is how far the mode turns per step, so ω = |arg λ|/dt. Green: the
true small-angle pendulum, exp(±i ω₀ dt) with ω₀ = √(3g/2l). The *identified frequency*
(ringed, λ*) is that of the oscillatory mode that moves the rod most in the window."""

STEP_MPC = """Swing-up from hanging down: after 30 steps of excitation (*pump*: full
torque along the velocity in the lower half, none above; *perlin*: the seed's random
torques), at every step the controller re-identifies the system from the last 30 steps, plans 24 steps
ahead with a quadratic program in the latent space, applies the first torque and repeats.
Success (strict): upright within 0.1 rad and 0.5 rad/s for the last 50 steps."""

ROD_WIDTH = 0.05


def _segments(points: np.ndarray) -> np.ndarray:
    """Polyline points (N, 3) -> line segments (N-1, 2, 3)."""
    points = np.asarray(points, dtype=np.float32)
    if len(points) < 2:
        points = np.concatenate([points, points]) if len(points) else np.zeros((2, 3), dtype=np.float32)
    return np.stack([points[:-1], points[1:]], axis=1)


def _backdrop_grid(half: float = 2.0, cell: float = 0.25, y: float = -0.3) -> np.ndarray:
    """Grid lines (N, 2, 3) in the swing plane x-z, a little behind the pendulum (m)."""
    ticks = np.arange(-half, half + 1e-9, cell)
    vertical = [((t, y, -half), (t, y, half)) for t in ticks]
    horizontal = [((-half, y, t), (half, y, t)) for t in ticks]
    return np.asarray(vertical + horizontal, dtype=np.float32)


class ExplorerTab:
    """GUI, scene and callbacks of one browser tab."""

    def __init__(self, client: viser.ClientHandle, session: Session) -> None:
        self.client = client
        self.session = session
        self._view_lock = threading.RLock()
        self._playback_stop = threading.Event()
        self._playback: threading.Thread | None = None
        self._rod_length: float | None = None
        self._build_gui()
        self._build_scene()
        self._wire_callbacks()  # last: a callback may run as soon as it is registered

    # -- construction ---------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.client.gui
        p = self.session.params
        gui.configure_theme(control_layout="fixed", control_width="large", dark_mode=False, show_logo=False,
                             show_share_button=False)
        gui.add_markdown(INTRO)
        self.reset_button = gui.add_button("Reset", icon=viser.Icon.REFRESH, hint="nominal pendulum, seed 0")

        with gui.add_folder("1 · The pendulum"):
            gui.add_markdown(STEP_SYSTEM)
            self.sliders: dict[str, viser.GuiSliderHandle] = {}
            for name, unit, step in (("g", "m/s²", 0.1), ("m", "kg", 0.01), ("l", "m", 0.01)):
                lo, hi = PARAM_LIMITS[name]
                tlo, thi = TRAINING_LIMITS[name]
                self.sliders[name] = gui.add_slider(
                    f"{name} ({unit})", min=lo, max=hi, step=step, initial_value=float(getattr(p, name)),
                    marks=((tlo, f"{tlo:g}"), (thi, f"{thi:g}")),
                    hint=f"trained on {tlo:g}–{thi:g} {unit}; beyond is out of distribution")
            self.ood = gui.add_markdown("")

        with gui.add_folder("2 · Excite and identify"):
            gui.add_markdown(STEP_EXCITE)
            self.seed = gui.add_number("seed", initial_value=p.seed, min=0, max=MAX_SEED, step=1)
            self.new_excitation = gui.add_button("New excitation", icon=viser.Icon.WAVE_SINE,
                                                 hint="next seed: new start state and torques")
            self.solver = gui.add_dropdown("solver", SOLVERS, initial_value=p.solver)
            self.samples = gui.add_slider("posterior samples K", min=0, max=MAX_SAMPLES, step=1,
                                          initial_value=p.samples)
            self.identify_button = gui.add_button("Identify", icon=viser.Icon.SEARCH)
            data, series = views.window_plot(_placeholder_identify())
            self.window_plot = gui.add_uplot(data, series, title="inference window (30 steps)",
                                             scales=views.LINEAR_X, aspect=1.6, legend=views.LEGEND)

        with gui.add_folder("3 · Predict"):
            gui.add_markdown(STEP_PREDICT)
            data, series, bands = views.prediction_plot(_placeholder_identify(), 0)
            self.theta_plot = gui.add_uplot(data, series, bands=bands, title="θ: predicted vs true",
                                            scales=views.LINEAR_X, aspect=1.6, legend=views.LEGEND)
            data, series, bands = views.prediction_plot(_placeholder_identify(), 1)
            self.theta_dot_plot = gui.add_uplot(data, series, bands=bands, title="θ̇: predicted vs true",
                                                scales=views.LINEAR_X, aspect=1.6, legend=views.LEGEND)
            self.play_button = gui.add_button("Play the motion", icon=viser.Icon.PLAYER_PLAY,
                                              hint="replay window and prediction in real time (1 ghost follows the prediction)")
            self.timing = gui.add_markdown("")

        with gui.add_folder("4 · Eigenvalues and frequency"):
            gui.add_markdown(STEP_EIGEN)
            data, series, scales = views.eigen_plot(_placeholder_identify())
            self.eigen_plot = gui.add_uplot(data, series, title="eigenvalues of A (complex plane)",
                                            scales=scales, aspect=1.2, cursor={"show": False}, legend=views.LEGEND)
            self.frequency = gui.add_markdown("")

        with gui.add_folder("5 · Swing up with MPC"):
            gui.add_markdown(STEP_MPC)
            self.excitation = gui.add_dropdown("excitation (first 30 steps)", EXCITATIONS, initial_value=p.excitation,
                                               hint="pump: energy pumping, model-free; perlin: seeded Perlin torques")
            self.mpc_button = gui.add_button("Run MPC (swing-up)", icon=viser.Icon.PLAYER_PLAY)
            self.mpc_status = gui.add_markdown("not run yet")
            self.mpc_plot = None
            self.cost_plot = None
            self.mpc_folder = gui.add_folder("closed loop", expand_by_default=True)

        self.status = gui.add_markdown("")

    def _controls(self) -> dict[str, Any]:
        return {**self.sliders, "seed": self.seed, "solver": self.solver, "samples": self.samples,
                "excitation": self.excitation}

    def _wire_callbacks(self) -> None:
        controls = self._controls()
        for name, handle in controls.items():
            handle.on_update(self._control_callback(name, handle, identify=name != "excitation"))
        # a value the tab sent while its GUI was being built reached the control but no callback
        p = self.session.params
        early = {name: handle.value for name, handle in controls.items() if handle.value != getattr(p, name)}
        if early:
            self._changed(False, **early)  # checked like any other; the tab's first identification follows
        self.new_excitation.on_click(lambda _e: self._next_seed())
        self.identify_button.on_click(lambda _e: self.request_identify())
        self.mpc_button.on_click(lambda _e: self.request_mpc())
        self.play_button.on_click(lambda _e: self.play_identify())
        self.reset_button.on_click(lambda _e: self._reset())

    def _build_scene(self) -> None:
        scene = self.client.scene
        scene.set_up_direction("+z")
        scene.add_line_segments("/backdrop", _backdrop_grid(), (200, 200, 205), thickness=0.004)
        scene.add_icosphere("/pendulum/pivot", radius=0.06, color=(50, 50, 60))
        self.rod_frame = scene.add_frame("/pendulum/true", show_axes=False)
        self.ghost_frames = [scene.add_frame(f"/pendulum/ghost_{k}", show_axes=False) for k in views.GHOST_STEPS]
        self.window_path = scene.add_line_segments("/paths/window", _segments(np.zeros((2, 3))), views.WINDOW_RGB,
                                                   thickness=0.015)
        self.truth_path = scene.add_line_segments("/paths/truth", _segments(np.zeros((2, 3))), views.TRUTH_RGB,
                                                  thickness=0.02)
        self.pred_path = scene.add_line_segments("/paths/prediction", _segments(np.zeros((2, 3))), views.GHOST_RGB,
                                                 thickness=0.02)
        self.sample_cloud = scene.add_point_cloud("/paths/samples", np.zeros((1, 3), dtype=np.float32),
                                                  views.GHOST_RGB, point_size=0.03, point_shape="circle")
        self.plan_path = scene.add_line_segments("/mpc/plan", _segments(np.zeros((2, 3))), views.PLAN_RGB,
                                                 thickness=0.025, visible=False)
        self.trail_path = scene.add_line_segments("/mpc/trail", _segments(np.zeros((2, 3))), views.MPC_RGB,
                                                  thickness=0.015, visible=False)
        self._set_rod_length(self.session.params.l)

    def _set_rod_length(self, length: float) -> None:
        if self._rod_length == length:
            return
        self._rod_length = length
        scene = self.client.scene
        dims = (ROD_WIDTH, ROD_WIDTH, length)
        scene.add_box("/pendulum/true/rod", color=views.ROD_RGB, dimensions=dims, position=(0.0, 0.0, length / 2))
        for k, _frame in zip(views.GHOST_STEPS, self.ghost_frames):
            opacity = 0.55 - 0.4 * (k / views.GHOST_STEPS[-1])
            scene.add_box(f"/pendulum/ghost_{k}/rod", color=views.GHOST_RGB, dimensions=dims,
                          position=(0.0, 0.0, length / 2), opacity=opacity)

    # -- callbacks ------------------------------------------------------------------------------
    def _control_callback(self, name: str, handle: Any, identify: bool) -> Callable[[Any], None]:
        def callback(event: Any) -> None:
            if getattr(event, "client", None) is None:  # the server wrote the value (reset, next seed)
                return
            self._changed(identify, **{name: handle.value})
        return callback

    def _changed(self, identify: bool = True, **changes: Any) -> None:
        try:
            self.session.update(**changes)
        except ValueError as exc:  # outside the API's limits: keep the session, put the control back
            self._show_controls(self.session.params)
            with self._view_lock:
                self.status.content = f"**⚠ refused:** {exc}"
            return
        if identify:
            self.request_identify()

    def _show_controls(self, p: Any) -> None:
        """Set every control to the session's parameters ``p`` (no callback reacts)."""
        for name, slider in self.sliders.items():
            slider.value = float(getattr(p, name))
        self.seed.value = p.seed
        self.solver.value = p.solver
        self.samples.value = p.samples
        self.excitation.value = p.excitation

    def _next_seed(self) -> None:
        seed = int(self.session.params.seed) + 1
        try:
            self.session.update(seed=seed)
        except ValueError as exc:  # past the largest seed
            with self._view_lock:
                self.status.content = f"**⚠ refused:** {exc}"
            return
        self.seed.value = seed
        self.request_identify()

    def _reset(self) -> None:
        self._show_controls(self.session.reset())
        self.request_identify()

    def request_identify(self) -> None:
        """Recompute the identification with the tab's current parameters (coalesced)."""
        self._stop_playback()
        self.session.request("identify", self.show_identify)

    def request_mpc(self) -> None:
        """Run the swing-up with the current parameters, then play it back."""
        self._stop_playback()
        with self._view_lock:
            self.mpc_status.content = "running the closed loop (200 control steps)…"
        self.session.request("mpc", self.show_mpc)

    # -- views ----------------------------------------------------------------------------------
    def show_identify(self, result: IdentifyResult | Exception) -> None:
        """Publish an identification to this tab's GUI and scene (one atomic update)."""
        if isinstance(result, Exception):
            with self._view_lock:
                self.status.content = f"**⚠ identification failed:** {result}"
            return
        self._stop_playback()
        with self._view_lock, self.client.atomic():
            data, _ = views.window_plot(result)
            self.window_plot.data = data
            data, _, _ = views.prediction_plot(result, 0)
            self.theta_plot.data = data
            data, _, _ = views.prediction_plot(result, 1)
            self.theta_dot_plot.data = data
            data, _, scales = views.eigen_plot(result)
            self.eigen_plot.data = data
            self.eigen_plot.scales = scales
            self.frequency.content = views.frequency_markdown(result)
            self.timing.content = views.timing_markdown(result)
            self.ood.content = views.ood_markdown(result.in_distribution, TRAINING_LIMITS)
            self.status.content = (f"g = {result.g:.2f} m/s², m = {result.m:.2f} kg, l = {result.l:.2f} m · "
                                   f"seed {result.seed} · {result.timings['total']:.0f} ms")
            self._show_identify_scene(result)
        self.client.flush()

    def _show_identify_scene(self, r: IdentifyResult) -> None:
        self._set_rod_length(r.l)
        self.rod_frame.wxyz = views.rod_wxyz(float(r.state0[0]))
        pred_theta = r.pred_theta
        for k, frame in zip(views.GHOST_STEPS, self.ghost_frames):
            frame.wxyz = views.rod_wxyz(float(pred_theta[k - 1]))
            frame.visible = True
        self.window_path.points = _segments(views.tips(np.append(r.window_state[:, 0], r.state0[0]), r.l))
        self.truth_path.points = _segments(views.tips(np.append(r.state0[0], r.truth_state[:, 0]), r.l))
        self.pred_path.points = _segments(views.tips(np.append(r.state0[0], pred_theta), r.l))
        cloud = r.pred_theta_samples.reshape(-1)
        self.sample_cloud.points = (views.tips(cloud, r.l) if cloud.size else np.zeros((1, 3))).astype(np.float32)
        for handle in (self.window_path, self.truth_path, self.pred_path, self.sample_cloud):
            handle.visible = True
        self.plan_path.visible = False
        self.trail_path.visible = False

    def show_mpc(self, result: MPCResult | Exception) -> None:
        """Show a finished episode and start its real-time playback (plan, trail, running cost)."""
        if isinstance(result, Cancelled):
            with self._view_lock:
                self.mpc_status.content = "MPC stopped: the controls changed before the episode finished."
            return
        if isinstance(result, Exception):
            with self._view_lock:
                self.mpc_status.content = f"**⚠ MPC failed:** {result}"
            return
        with self._view_lock, self.client.atomic():
            if self.mpc_plot is None:
                with self.mpc_folder:
                    data, series = views.mpc_plot(result, 0)
                    self.mpc_plot = self.client.gui.add_uplot(data, series, title="closed loop θ and the 24-step plan",
                                                              scales=views.MPC_SCALES, aspect=1.4, legend=views.LEGEND)
                    data, series = views.cost_plot(result, 0)
                    self.cost_plot = self.client.gui.add_uplot(data, series, title="running cost",
                                                               scales=views.LINEAR_X, aspect=1.8, legend=views.LEGEND)
            self._set_rod_length(result.l)
            for frame in self.ghost_frames:
                frame.visible = False
            for handle in (self.window_path, self.truth_path, self.pred_path, self.sample_cloud):
                handle.visible = False
            self.plan_path.visible = True
            self.trail_path.visible = True
        self._playback_stop.clear()
        self._playback = threading.Thread(target=self._play, args=(result,), daemon=True,
                                          name=f"mpc-playback-{self.session.session_id}")
        self._playback.start()

    def show_mpc_frame(self, r: MPCResult, k: int) -> None:
        """The closed loop at step ``k``: rod pose, the plan made there, the trail and plots."""
        with self._view_lock, self.client.atomic():
            theta = float(r.states[k, 0])
            self.rod_frame.wxyz = views.rod_wxyz(theta)
            plan_k = min(k, len(r.plans_theta) - 1)
            plan = r.plans_theta[plan_k]
            if np.all(np.isfinite(plan)):
                self.plan_path.points = _segments(views.tips(plan, r.l))
                self.plan_path.visible = True
            else:
                self.plan_path.visible = False
            self.trail_path.points = _segments(views.tips(r.states[max(0, k - 60): k + 1, 0], r.l))
            if self.mpc_plot is not None and self.cost_plot is not None:
                self.mpc_plot.data = views.mpc_plot(r, k)[0]
                self.cost_plot.data = views.cost_plot(r, k)[0]
            self.mpc_status.content = views.mpc_markdown(r, k)
        self.client.flush()
        self.session.note_view(mpc_playback_step=k)

    def _play(self, r: MPCResult) -> None:
        T = len(r.torques)
        t_next = time.perf_counter()
        for k in range(T + 1):
            if self._playback_stop.is_set():
                return
            self.show_mpc_frame(r, k)
            t_next += r.dt
            delay = t_next - time.perf_counter()
            if delay > 0:
                self._playback_stop.wait(delay)

    def play_identify(self) -> None:
        """Replay the last identification in real time: the rod through the window, then the
        true rod and one ghost (the mean prediction) side by side through the 30 steps."""
        result = self.session.identify_result
        if result is None:
            return
        self._stop_playback()
        self._playback_stop.clear()
        self._playback = threading.Thread(target=self._play_identify, args=(result,), daemon=True,
                                          name=f"identify-playback-{self.session.session_id}")
        self._playback.start()

    def _play_identify(self, r: IdentifyResult) -> None:
        true_theta = np.concatenate([r.window_state[:, 0], [r.state0[0]], r.truth_state[:, 0]])
        pred_theta = np.concatenate([np.full(WINDOW + 1, r.state0[0]), r.pred_theta])
        ghost, others = self.ghost_frames[-1], self.ghost_frames[:-1]
        t_next = time.perf_counter()
        for k in range(len(true_theta)):
            if self._playback_stop.is_set():
                return
            with self._view_lock, self.client.atomic():
                self.rod_frame.wxyz = views.rod_wxyz(float(true_theta[k]))
                ghost.wxyz = views.rod_wxyz(float(pred_theta[k]))
                ghost.visible = k >= WINDOW
                for frame in others:
                    frame.visible = False
            self.client.flush()
            t_next += r.dt
            delay = t_next - time.perf_counter()
            if delay > 0:
                self._playback_stop.wait(delay)
        with self._view_lock:  # back to the still picture
            self._show_identify_scene(r)

    def _stop_playback(self) -> None:
        self._playback_stop.set()
        thread = self._playback
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0)
        self._playback = None

    def close(self) -> None:
        self._stop_playback()
        self.session.close()


def _placeholder_identify() -> IdentifyResult:
    """An all-zero result with the right shapes, for the plots before the first run."""
    z3, z2, z1 = np.zeros((30, 3)), np.zeros((30, 2)), np.zeros((30, 1))
    return IdentifyResult(
        g=10.0, m=1.0, l=1.0, seed=0, solver="exact", samples=0, dt=0.05, start_state=np.zeros(2),
        window_obs=z3, window_state=z2, window_u=z1, x0=np.array([1.0, 0.0, 0.0]), state0=np.zeros(2),
        u_future=z1, pred_mean=np.tile([1.0, 0.0, 0.0], (30, 1)), pred_samples=np.zeros((0, 30, 3)),
        truth_obs=z3, truth_state=z2, eigenvalues=np.ones(1, dtype=np.complex128),
        eigenvalue_samples=np.zeros((0, 1), dtype=np.complex128), mode_amplitude=np.zeros(1),
        identified_frequency=None, dominant_eigenvalue=None, true_frequency=3.873, rmse_theta=0.0,
        in_distribution={"g": True, "m": True, "l": True},
    )


class Explorer:
    """Attaches the explorer to a viser server: a tab per client, closed on disconnect.

    viser runs the connect and disconnect callbacks of a client on its thread pool, so a tab
    can go away while its GUI is still being built: the disconnect then marks it, and the
    connect closes the new tab itself. A tab that fails to build is closed too, so every
    session (its recording stream, threads and simulator) ends with its tab. ``pool``: the
    server's :class:`app.compute.ComputePool` (tabs compute on its workers), or None (each
    tab computes in viser's callback threads)."""

    def __init__(
        self,
        server: viser.ViserServer,
        predictor: Any,
        make_sim: Callable[[], Any],
        recordings: Path | None = None,
        model_path: str = "",
        pool: Any | None = None,
    ) -> None:
        self.server = server
        self._predictor = predictor
        self._make_sim = make_sim
        self._recordings = recordings
        self._model_path = model_path
        self._pool = pool
        self._tabs: dict[int, ExplorerTab] = {}
        self._building: set[int] = set()
        self._gone: set[int] = set()
        self._lock = threading.Lock()
        self._closed = False
        self._reaper = Reaper()
        # every new tab starts looking at the pendulum's swing plane (x-z) from +y, z up
        server.initial_camera.position = (0.0, 4.2, 0.3)
        server.initial_camera.look_at = (0.0, 0.0, 0.0)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def _recorder(self, session_id: str) -> SessionRecording | None:
        if self._recordings is None:
            return None
        card = getattr(getattr(self._predictor, "loaded", None), "card", None)
        return open_session_recording(self._recordings, session_id,
                                      {"model": self._model_path, **({"card": card} if card else {})})

    def _connect(self, client: viser.ClientHandle) -> None:
        cid = client.client_id
        with self._lock:
            if self._closed:
                return
            self._building.add(cid)
        session_id = f"tab{cid}-{int(time.time() * 1000) % 100000:05d}"
        session: Session | None = None
        recorder = None
        try:
            try:
                recorder = self._recorder(session_id)
            except Exception as exc:  # a bad recordings folder must not break the explorer
                print(f"explorer: recording off for {session_id}: {exc}")
            submit = None if self._pool is None else self._pool.submit_tab
            session = Session(session_id, self._predictor, self._make_sim(), recorder, submit=submit)
            tab = ExplorerTab(client, session)
        except Exception as exc:  # the tab went away while its GUI was built, or a bug: release it all
            if session is not None:
                session.close()
            elif recorder is not None:
                recorder.close()
            with self._lock:
                self._building.discard(cid)
                self._gone.discard(cid)
            print(f"explorer: tab {session_id} not opened: {type(exc).__name__}: {exc}")
            return
        with self._lock:
            self._building.discard(cid)
            gone = cid in self._gone or self._closed
            self._gone.discard(cid)
            if not gone:
                self._tabs[cid] = tab
        if gone:
            tab.close()
            return
        tab.request_identify()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        cid = client.client_id
        with self._lock:
            tab = self._tabs.pop(cid, None)
            if tab is None and cid in self._building:
                self._gone.add(cid)  # the connect, still building, closes it
        if tab is not None:
            tab.close()
            del tab
            self._reaper.request()

    def tabs(self) -> list[ExplorerTab]:
        with self._lock:
            return list(self._tabs.values())

    def sessions(self) -> list[Session]:
        """Sessions of the open tabs."""
        return [tab.session for tab in self.tabs()]

    def active_recordings(self) -> set[Path]:
        """Files still being written by open tabs (resolved paths)."""
        out = set()
        for s in self.sessions():
            recorder = getattr(s, "_recorder", None)
            if recorder is not None:
                out.add(recorder.path.resolve())
        return out

    def close(self) -> None:
        """Close every tab's session (flushing its recording); new tabs are refused."""
        with self._lock:
            self._closed = True
            tabs, self._tabs = list(self._tabs.values()), {}
        for tab in tabs:
            tab.close()
        self._reaper.stop()
