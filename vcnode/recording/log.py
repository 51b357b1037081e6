"""One small ``log_*`` function per concern of a vcnode recording.

Each function takes an explicit :class:`rerun.RecordingStream` (never the global one, so
recordings side by side never mix) and plain numpy arrays, writes to the entity paths of
:mod:`vcnode.recording.layout` and simulates nothing. Temporal series go through
``send_columns`` with explicit indexes; the few per-step objects (images, plans) are logged
row by row after ``reset_time`` so no time set elsewhere leaks into them.

Shapes and units (pendulum): θ in rad (continuous, not wrapped), θ̇ in rad/s, τ in N·m,
observations ``(cos θ, sin θ, θ̇)``; ``N = 30`` window steps, ``H = 30`` predicted steps,
``K`` posterior samples, ``nz`` latent dimension, ``T`` closed-loop steps.
"""

from __future__ import annotations

import io
from collections.abc import Mapping

import numpy as np
import rerun as rr

from vcnode.recording import layout as L

#: colours (RGBA) shared by all views
WINDOW_COLOR = (90, 130, 200, 255)
TRUTH_COLOR = (40, 160, 80, 255)
MEAN_COLOR = (230, 120, 30, 255)
SAMPLE_COLOR = (230, 120, 30, 60)
TORQUE_COLOR = (120, 120, 120, 255)
FUTURE_COLOR = (200, 60, 160, 255)
EIG_COLOR = (230, 120, 30, 255)
EIG_SAMPLE_COLOR = (230, 120, 30, 70)
REFERENCE_COLOR = (40, 160, 80, 255)
MPC_COLOR = (60, 90, 210, 255)
PLAN_COLOR = (200, 60, 160, 255)
REFERENCE_LINE_COLOR = (30, 30, 36, 255)
ROD_RADIUS = 0.04


# -- helpers ---------------------------------------------------------------------------------
def _vector(name: str, values, length: int | None = None) -> np.ndarray:
    """1-D float64 array; with a trailing axis of 1 squeezed (torques (T, 1) -> (T,))."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 2 and array.shape[1] == 1:
        array = array[:, 0]
    if array.ndim != 1 or (length is not None and len(array) != length):
        want = f"({length},)" if length is not None else "(T,)"
        raise ValueError(f"{name} must have shape {want}, got {np.shape(values)}")
    return array


def _obs(name: str, values, ndim: int) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != ndim or array.shape[-1] != 3:
        raise ValueError(f"{name} must be observations (..., 3) of (cos θ, sin θ, θ̇) with {ndim} axes, "
                         f"got shape {array.shape}")
    return array


def _steps(start: int, n: int) -> np.ndarray:
    return np.arange(int(start), int(start) + n, dtype=np.int64)


def _at(rec: rr.RecordingStream, timeline: str, step: int) -> None:
    """Make the next ``rec.log`` land at ``timeline = step`` and on no other timeline we set."""
    rec.reset_time()
    rec.set_time(timeline, sequence=int(step))


def log_scalars(rec: rr.RecordingStream, path: str, timeline: str | tuple[str, ...], steps: np.ndarray,
                values: np.ndarray) -> None:
    """``values`` at integer ``steps`` on ``timeline`` (or on each of several timelines, same steps)."""
    names = (timeline,) if isinstance(timeline, str) else timeline
    steps = np.asarray(steps, dtype=np.int64)
    rec.send_columns(path, indexes=[rr.TimeColumn(name, sequence=steps) for name in names],
                     columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))


def _style(rec: rr.RecordingStream, path: str, name: str, color, width: float = 2.0) -> None:
    rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)


def angle_from_obs(obs: np.ndarray, start: float | np.ndarray) -> np.ndarray:
    """Continuous θ (rad) from observations (..., T, 3): ``atan2(sin, cos)`` unwrapped along
    time and shifted by a multiple of 2π so the first value is nearest ``start`` (shape (...)),
    the θ one step earlier. Returns shape (..., T)."""
    obs = np.asarray(obs, dtype=np.float64)
    theta = np.unwrap(np.arctan2(obs[..., 1], obs[..., 0]), axis=-1)
    shift = 2 * np.pi * np.round((np.asarray(start, dtype=np.float64) - theta[..., 0]) / (2 * np.pi))
    return theta + shift[..., None]


def rod_quaternions(theta: np.ndarray) -> np.ndarray:
    """Rotation by θ about +y (the hinge) as quaternions (T, 4) in Rerun's (x, y, z, w) order:
    θ = 0 is upright (+z), a positive θ tips the rod towards +x (see ``assets/pendulum.xml``)."""
    half = 0.5 * np.asarray(theta, dtype=np.float64)
    zeros = np.zeros_like(half)
    return np.stack([zeros, np.sin(half), zeros, np.cos(half)], axis=-1)


def rod_tip(theta: np.ndarray, length: float) -> np.ndarray:
    """World position (..., 3) in m of the rod's free end for angles θ (...) and length l (m)."""
    theta = np.asarray(theta, dtype=np.float64)
    return np.stack([length * np.sin(theta), np.zeros_like(theta), length * np.cos(theta)], axis=-1)


# -- static scene ------------------------------------------------------------------------------
def log_scene_setup(rec: rr.RecordingStream) -> None:
    """Static parts: z-up world frame, the unit circle of the eigenvalue plane, the styles
    (names, colours) of every fixed time series."""
    rec.log(L.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(L.MPC_PLAN, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    angle = np.linspace(0.0, 2 * np.pi, 129)
    rec.log(L.UNIT_CIRCLE, rr.LineStrips2D([np.stack([np.cos(angle), np.sin(angle)], axis=1)],
                                           colors=[(150, 150, 150, 255)], radii=[0.004]), static=True)
    # the viewer's font has no combining dot: θ̇ is spelled dθ/dt in names it shows
    for quantity, unit in ((L.THETA, "θ (rad)"), (L.THETA_DOT, "dθ/dt (rad/s)")):
        _style(rec, L.series(quantity, L.WINDOW_ROLE), f"window {unit}", WINDOW_COLOR)
        _style(rec, L.series(quantity, L.TRUTH_ROLE), f"truth {unit}", TRUTH_COLOR)
        _style(rec, L.series(quantity, L.MEAN_ROLE), f"prediction mean {unit}", MEAN_COLOR, 3.0)
    _style(rec, L.series(L.TORQUE, L.WINDOW_ROLE), "window τ (N·m)", TORQUE_COLOR)
    _style(rec, L.series(L.TORQUE, L.FUTURE_ROLE), "future τ (N·m)", FUTURE_COLOR)
    _style(rec, L.MPC_THETA, "closed-loop θ (rad)", MPC_COLOR)
    _style(rec, L.MPC_THETA_DOT, "closed-loop dθ/dt (rad/s)", TRUTH_COLOR)
    _style(rec, L.MPC_TORQUE, "applied τ (N·m)", FUTURE_COLOR)
    _style(rec, L.MPC_COST, "stage cost", TORQUE_COLOR)
    _style(rec, L.MPC_COST_TOTAL, "cumulative cost", MPC_COLOR)
    _style(rec, L.MPC_THETA_UP, "learned MPC: θ from up (rad)", TRUTH_COLOR, 3.0)
    _style(rec, L.MPC_REFERENCE_THETA_UP, "true dynamics (iLQR): θ from up (rad)", REFERENCE_LINE_COLOR)
    _style(rec, L.MPC_REFERENCE_TORQUE, "true dynamics (iLQR): τ (N·m)", REFERENCE_LINE_COLOR)
    _style(rec, L.MPC_REFERENCE_COST_TOTAL, "true dynamics (iLQR): cumulative cost", REFERENCE_LINE_COLOR)


def log_timelines(rec: rr.RecordingStream) -> None:
    """One 0 at ``step`` 0 and ``mpc_step`` 0 (``/run/timelines``): sent first, so a viewer
    knows both timelines before the rest of the file arrives."""
    log_scalars(rec, L.RUN_TIMELINES, (L.STEP, L.MPC_STEP), np.zeros(1, dtype=np.int64), np.zeros(1))


def from_upright(theta) -> np.ndarray:
    """θ (T,) rad wrapped to [-π, π) (0 = upright), NaN where it wraps (a gap in the plot)."""
    wrapped = np.mod(np.asarray(theta, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
    out = wrapped.copy()
    out[1:][np.abs(np.diff(wrapped)) > np.pi] = np.nan
    return out


def _number(value: float | None, digits: int = 2) -> str:
    """A float rounded for text (``"n/a"`` for None or NaN)."""
    if value is None or not np.isfinite(value):
        return "n/a"
    return f"{value:.{digits}f}"


# -- identification ------------------------------------------------------------------------
def log_window(rec: rr.RecordingStream, theta, theta_dot, torque, t0: int = 0) -> None:
    """The inference window at steps ``t0 .. t0+N-1``: θ (N,) rad, θ̇ (N,) rad/s and the
    torque τ (N,) or (N, 1) N·m applied at each of those states."""
    theta = _vector("window theta", theta)
    n = len(theta)
    theta_dot = _vector("window theta_dot", theta_dot, n)
    torque = _vector("window torque", torque, n)
    steps = _steps(t0, n)
    log_scalars(rec, L.series(L.THETA, L.WINDOW_ROLE), L.STEP, steps, theta)
    log_scalars(rec, L.series(L.THETA_DOT, L.WINDOW_ROLE), L.STEP, steps, theta_dot)
    log_scalars(rec, L.series(L.TORQUE, L.WINDOW_ROLE), L.STEP, steps, torque)


def log_future_controls(rec: rr.RecordingStream, torque, t0: int = 0, window: int = L.WINDOW) -> None:
    """Future controls τ (H,) or (H, 1) N·m at steps ``t0+N .. t0+N+H-1`` (applied at x0 first)."""
    torque = _vector("future torque", torque)
    log_scalars(rec, L.series(L.TORQUE, L.FUTURE_ROLE), L.STEP, _steps(t0 + window, len(torque)), torque)


def log_truth(rec: rr.RecordingStream, state0, truth_state, t0: int = 0, window: int = L.WINDOW) -> None:
    """The true trajectory: the current state ``state0`` = (θ0 rad, θ̇0 rad/s) at step
    ``t0+N`` and the simulated states ``truth_state`` (H, 2) after each future control at
    ``t0+N+1 .. t0+N+H`` (θ continuous with the window)."""
    state0 = _vector("state0", state0, 2)
    truth = np.asarray(truth_state, dtype=np.float64)
    if truth.ndim != 2 or truth.shape[1] != 2:
        raise ValueError(f"truth states must be (H, 2) of (θ, θ̇), got {truth.shape}")
    states = np.concatenate([state0[None], truth])
    steps = _steps(t0 + window, len(states))
    log_scalars(rec, L.series(L.THETA, L.TRUTH_ROLE), L.STEP, steps, states[:, 0])
    log_scalars(rec, L.series(L.THETA_DOT, L.TRUTH_ROLE), L.STEP, steps, states[:, 1])


def log_prediction(rec: rr.RecordingStream, theta0: float, mean_obs, samples_obs=None, t0: int = 0,
                   window: int = L.WINDOW) -> np.ndarray:
    """Predicted observations after each future control at steps ``t0+N+1 .. t0+N+H``: the
    mean ``mean_obs`` (H, 3) and optionally ``samples_obs`` (K, H, 3), one series per sample.
    ``theta0`` (rad) is the true θ at x0, the anchor for unwrapping. Returns the mean's θ (H,)."""
    mean = _obs("prediction mean", mean_obs, 2)
    steps = _steps(t0 + window + 1, len(mean))
    theta = angle_from_obs(mean, theta0)
    log_scalars(rec, L.series(L.THETA, L.MEAN_ROLE), L.STEP, steps, theta)
    log_scalars(rec, L.series(L.THETA_DOT, L.MEAN_ROLE), L.STEP, steps, mean[:, 2])
    if samples_obs is not None:
        samples = _obs("prediction samples", samples_obs, 3)
        if samples.shape[1] != len(mean):
            raise ValueError(f"prediction samples cover {samples.shape[1]} steps, the mean {len(mean)}")
        sample_theta = angle_from_obs(samples, np.full(len(samples), float(theta0)))
        for k in range(len(samples)):
            for quantity, values in ((L.THETA, sample_theta[k]), (L.THETA_DOT, samples[k, :, 2])):
                path = L.sample_series(quantity, k)
                rec.log(path, rr.SeriesLines(colors=[SAMPLE_COLOR], widths=[1.0], names=[f"sample {k}"]),
                        static=True)
                log_scalars(rec, path, L.STEP, steps, values)
    return theta


def log_pendulum_geometry(rec: rr.RecordingStream, pendulum: str, length: float, step: int = 0,
                          timeline: str = L.STEP, color=(205, 77, 51, 255)) -> None:
    """The rod of ``pendulum`` (e.g. ``layout.PENDULUM_TRUE``): a capsule from the hinge along
    the entity's +z, ``length`` metres long, from ``timeline = step`` on."""
    _at(rec, timeline, step)
    rec.log(L.rod(pendulum), rr.Capsules3D(lengths=[float(length)], radii=[ROD_RADIUS], colors=[color]))


def log_pendulum_poses(rec: rr.RecordingStream, pendulum: str, theta, steps, timeline: str = L.STEP) -> None:
    """Rod poses of ``pendulum``: rotation by θ (T,) rad about +y at the sequence ``steps`` (T,)."""
    theta = _vector("pendulum theta", theta)
    steps = np.asarray(steps, dtype=np.int64)
    if steps.shape != theta.shape:
        raise ValueError(f"pendulum poses need one step per angle, got {steps.shape} and {theta.shape}")
    rec.send_columns(pendulum, indexes=[rr.TimeColumn(timeline, sequence=steps)],
                     columns=rr.Transform3D.columns(quaternion=rod_quaternions(theta)))


def log_camera_frames(rec: rr.RecordingStream, frames, steps, jpeg_quality: int = 85) -> None:
    """MuJoCo offscreen images (T, height, width, 3) uint8 RGB at ``steps`` (T,), JPEG-encoded."""
    from PIL import Image

    frames = np.asarray(frames)
    steps = np.asarray(steps, dtype=np.int64)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) != len(steps):
        raise ValueError(f"camera frames must be (T, height, width, 3) uint8 with one step each, "
                         f"got {frames.shape} {frames.dtype} and {steps.shape} steps")
    for frame, step in zip(frames, steps):
        buffer = io.BytesIO()
        Image.fromarray(frame).save(buffer, format="JPEG", quality=int(jpeg_quality))
        _at(rec, L.STEP, int(step))
        rec.log(L.CAMERA_IMAGE, rr.EncodedImage(contents=buffer.getvalue(), media_type="image/jpeg"))


def log_eigenvalues(rec: rr.RecordingStream, eigenvalues, sample_eigenvalues=None, *, omega_true: float | None = None,
                    dominant: complex | None = None, dt: float = 0.05, t0: int = 0) -> None:
    """Eigenvalues of the identified discrete-time latent system, λ (nz,) complex, as points
    (Re λ, Im λ); ``sample_eigenvalues`` (K, nz) those of posterior samples; ``dominant`` (the
    λ* whose angle gives the identified frequency) is labelled; ``omega_true`` (rad/s) draws
    the reference pair exp(±i ω_true dt) on the unit circle (its label rounded to 0.01 rad/s).
    From step ``t0`` on."""
    eigenvalues = np.asarray(eigenvalues, dtype=np.complex128).ravel()
    labels = None
    if dominant is not None:
        star = int(np.argmin(np.abs(eigenvalues - complex(dominant))))
        omega = abs(float(np.angle(complex(dominant)))) / float(dt)
        labels = [f"λ*: ω = {omega:.2f} rad/s" if i == star else "" for i in range(len(eigenvalues))]
    _at(rec, L.STEP, t0)
    rec.log(L.EIG_IDENTIFIED, rr.Points2D(np.stack([eigenvalues.real, eigenvalues.imag], axis=1),
                                          colors=[EIG_COLOR], radii=[0.02], labels=labels))
    if sample_eigenvalues is not None:
        samples = np.asarray(sample_eigenvalues, dtype=np.complex128).ravel()
        rec.log(L.EIG_SAMPLES, rr.Points2D(np.stack([samples.real, samples.imag], axis=1),
                                           colors=[EIG_SAMPLE_COLOR], radii=[0.008]))
    if omega_true is not None:
        reference = np.exp(np.array([1j, -1j]) * float(omega_true) * float(dt))
        rec.log(L.EIG_REFERENCE, rr.Points2D(np.stack([reference.real, reference.imag], axis=1),
                                             colors=[REFERENCE_COLOR], radii=[0.025],
                                             labels=[f"true ω₀ = {omega_true:.2f} rad/s", ""]))


def log_identify_params(rec: rr.RecordingStream, g: float, m: float, l: float, *,  # noqa: E741
                        omega_identified: float | None = None, omega_true: float | None = None,
                        t0: int = 0, **extra: float | int | bool | str) -> None:
    """The true g (m/s²), m (kg), l (m) of this run, the identified and true dominant
    frequencies (rad/s; NaN when none was identified) and any ``extra`` values, from ``t0``."""
    values: dict[str, object] = {"g": float(g), "m": float(m), "l": float(l)}
    if omega_true is not None:
        values["omega_true"] = float(omega_true)
    values["omega_identified"] = float("nan") if omega_identified is None else float(omega_identified)
    values.update(extra)
    _at(rec, L.STEP, t0)
    rec.log(L.IDENTIFY_PARAMS, rr.AnyValues(**values))


def log_timings(rec: rr.RecordingStream, timings_ms: Mapping[str, float], t0: int = 0) -> None:
    """Wall-clock milliseconds per stage (e.g. ``{"identify": 4.1, "predict": 9.8}``), stored
    as ``identify_ms`` etc., from step ``t0``."""
    if timings_ms:
        _at(rec, L.STEP, t0)
        rec.log(L.IDENTIFY_TIMINGS, rr.AnyValues(**{f"{k}_ms": float(v) for k, v in timings_ms.items()}))


def log_identify_summary(rec: rr.RecordingStream, result, t0: int = 0) -> None:
    """The run in words with its numbers rounded (Markdown, ``/identify/summary``, from ``t0``):
    parameters, identified vs true ω, λ*, the prediction error and the total time."""
    omega, true = result.identified_frequency, float(result.true_frequency)
    lam = result.dominant_eigenvalue
    rel = "" if omega is None else f" ({100.0 * (omega - true) / true:+.0f} %)"
    lines = [f"**g = {result.g:.2f} m/s², m = {result.m:.2f} kg, l = {result.l:.2f} m**, seed {int(result.seed)}"
             f"{'' if all(result.in_distribution.values()) else ' (out of the training range)'}",
             "",
             f"- identified ω = **{_number(omega)} rad/s**{rel}, true small-angle ω₀ = {true:.2f} rad/s",
             f"- λ* = {'none (all real)' if lam is None else f'{lam.real:.3f} ± {abs(lam.imag):.3f}i, |λ*| = {abs(lam):.3f}'}",
             f"- RMSE θ over the prediction: {result.rmse_theta:.3f} rad ({result.solver}, K = {int(result.samples)})",
             f"- total {_number(result.timings.get('total'), 0)} ms"]
    _at(rec, L.STEP, t0)
    rec.log(L.IDENTIFY_SUMMARY, rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN))


# -- MPC -------------------------------------------------------------------------------------
def log_mpc_closed_loop(rec: rr.RecordingStream, states, torques, costs, m0: int = 0) -> None:
    """The closed loop: states (T+1, 2) of (θ rad, θ̇ rad/s) at ``m0 .. m0+T``, the torques
    (T,) or (T, 1) N·m and stage costs (T,) applied at ``m0 .. m0+T-1`` (and their running sum)."""
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != 2 or len(states) < 1:
        raise ValueError(f"closed-loop states must be (T+1, 2) of (θ, θ̇), got {states.shape}")
    n = len(states) - 1
    torques = _vector("closed-loop torques", torques, n)
    costs = _vector("closed-loop costs", costs, n)
    # the plots also carry ``step`` (same values), so the MPC tab is not empty while the time
    # panel is on ``step``, the timeline a recording opens on
    both = (L.MPC_STEP, L.STEP)
    log_scalars(rec, L.MPC_THETA, both, _steps(m0, n + 1), states[:, 0])
    log_scalars(rec, L.MPC_THETA_DOT, both, _steps(m0, n + 1), states[:, 1])
    log_scalars(rec, L.MPC_TORQUE, both, _steps(m0, n), torques)
    log_scalars(rec, L.MPC_COST, both, _steps(m0, n), costs)
    log_scalars(rec, L.MPC_COST_TOTAL, both, _steps(m0, n), np.cumsum(costs))
    log_scalars(rec, L.MPC_THETA_UP, both, _steps(m0, n + 1), from_upright(states[:, 0]))
    log_pendulum_poses(rec, L.MPC_PENDULUM, states[:, 0], _steps(m0, n + 1), timeline=L.MPC_STEP)


def log_mpc_posterior(rec: rr.RecordingStream, width, window=None, m0: int = 0) -> None:
    """The posterior width (T,) (mean std of d, NaN where none) of the identification behind each
    closed-loop step and, if given, the window length (T,) it read, at ``m0 .. m0+T-1``."""
    width = _vector("posterior width", width)
    both = (L.MPC_STEP, L.STEP)
    log_scalars(rec, L.MPC_POSTERIOR_WIDTH, both, _steps(m0, len(width)), width)
    if window is not None and len(window):
        log_scalars(rec, L.MPC_POSTERIOR_WINDOW, both, _steps(m0, len(width)),
                    _vector("posterior window", window, len(width)))


def log_mpc_plan(rec: rr.RecordingStream, step: int, plan_theta, plan_torque, *,
                 length: float | None = None) -> None:
    """The plan made at closed-loop step ``step``: predicted θ (H+1,) rad from the current state
    on and torques (H,) or (H, 1) N·m, drawn against the steps ahead (x = j, one step = dt;
    z = value, y = 0; θ shifted by a multiple of 2π so the plan starts in [-π, π), 0 =
    upright) and, with the rod ``length`` (m), as the path of the rod's tip in the 3D scene."""
    theta = _vector("plan theta", plan_theta)
    torque = _vector("plan torque", plan_torque)
    theta = theta - 2 * np.pi * np.floor((theta[0] + np.pi) / (2 * np.pi))
    ahead_theta = np.arange(len(theta), dtype=np.float64)
    ahead_torque = np.arange(len(torque), dtype=np.float64)
    zeros = np.zeros_like
    _at(rec, L.MPC_STEP, step)
    rec.log(L.MPC_PLAN_THETA, rr.LineStrips3D([np.stack([ahead_theta, zeros(theta), theta], axis=1)],
                                              colors=[PLAN_COLOR], radii=[0.01], labels=["θ plan (rad)"]))
    rec.log(L.MPC_PLAN_TORQUE, rr.LineStrips3D([np.stack([ahead_torque, zeros(torque), torque], axis=1)],
                                               colors=[TORQUE_COLOR], radii=[0.01], labels=["τ plan (N·m)"]))
    if length is not None:
        rec.log(L.MPC_PLAN_3D, rr.LineStrips3D([rod_tip(theta, float(length))], colors=[PLAN_COLOR],
                                               radii=[0.01]))


def log_mpc_plans(rec: rr.RecordingStream, plan_theta, plan_torque, *, length: float | None = None,
                  m0: int = 0) -> np.ndarray:
    """All plans of a closed loop: θ (T, H+1) and τ (T, H) or (T, H, 1), plan k made at
    ``m0+k``. Steps without a plan (θ all NaN, e.g. the excitation before MPC acts) are skipped.
    Returns the steps that got a plan."""
    plan_theta = np.asarray(plan_theta, dtype=np.float64)
    plan_torque = np.asarray(plan_torque, dtype=np.float64)
    if plan_theta.ndim != 2 or len(plan_torque) != len(plan_theta):
        raise ValueError(f"plans must be θ (T, H+1) and τ (T, H); got {plan_theta.shape} and {plan_torque.shape}")
    planned = [k for k in range(len(plan_theta)) if np.all(np.isfinite(plan_theta[k]))]
    for k in planned:
        log_mpc_plan(rec, m0 + k, plan_theta[k], plan_torque[k], length=length)
    return np.asarray(planned, dtype=np.int64) + int(m0)


def log_mpc_reference(rec: rr.RecordingStream, states, torques, costs, m0: int = 0) -> None:
    """The same swing-up solved with the true dynamics, at the learned closed loop's steps:
    θ from up (T+1,) from ``states (T+1, 2)``, torques (T,) or (T, 1) N·m and the running
    sum of the stage costs (T,)."""
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != 2 or len(states) < 1:
        raise ValueError(f"reference states must be (T+1, 2) of (θ, θ̇), got {states.shape}")
    n = len(states) - 1
    torques = _vector("reference torques", torques, n)
    costs = _vector("reference costs", costs, n)
    both = (L.MPC_STEP, L.STEP)
    log_scalars(rec, L.MPC_REFERENCE_THETA_UP, both, _steps(m0, n + 1), from_upright(states[:, 0]))
    log_scalars(rec, L.MPC_REFERENCE_TORQUE, both, _steps(m0, n), torques)
    log_scalars(rec, L.MPC_REFERENCE_COST_TOTAL, both, _steps(m0, n), np.cumsum(costs))


def mpc_outcome_markdown(success: bool, total_cost: float, success_rule: str, *, excitation: str,
                         reference_cost: float | None = None, reference_success: bool | None = None,
                         g: float, m: float, l: float, excitation_steps: int | None = None) -> str:  # noqa: E741
    """The outcome of a swing-up in words, rounded: success, Gymnasium's return (minus the
    summed cost) and, with a reference, its return and the cost of identifying; with
    ``excitation_steps`` K, how many steps the excitation ran before the MPC acted."""
    verdict = "✓ swung up and held" if success else "✗ not swung up"
    steps = "" if excitation_steps is None else f" for {int(excitation_steps)} step{'' if excitation_steps == 1 else 's'}"
    lines = [f"**{verdict}** ({success_rule})", "",
             f"- g = {g:.2f} m/s², m = {m:.2f} kg, l = {l:.2f} m, excitation {excitation}{steps}",
             f"- return, learned MPC: **{-total_cost:.1f}**"]
    if reference_cost is not None:
        mark = "✓" if reference_success else "✗"
        gap = total_cost - reference_cost
        lines += [f"- return, true dynamics (iLQR): **{-reference_cost:.1f}** {mark}",
                  f"- cost of identifying: **{gap:.1f}**" if gap >= 0 else
                  f"- learned MPC ahead of iLQR by **{-gap:.1f}** (iLQR plans locally: no optimum)"]
    return "\n".join(lines)


def log_mpc_summary(rec: rr.RecordingStream, *, success: bool, total_cost: float, steps: int,
                    m0: int = 0, **extra: float | int | bool | str) -> None:
    """Outcome of a closed loop (success flag, total cost, number of steps, any ``extra``
    values such as the success rule) from ``m0`` on."""
    values: dict[str, object] = {"success": bool(success), "total_cost": float(total_cost), "steps": int(steps)}
    values.update(extra)
    _at(rec, L.MPC_STEP, m0)
    rec.log(L.MPC_SUMMARY, rr.AnyValues(**values))


# -- whole runs (the fields of app.scenario's result dataclasses) ------------------------
def log_identify_run(rec: rr.RecordingStream, result, t0: int = 0, frames=None) -> None:
    """Everything of one identify-and-predict run from the fields of
    :class:`app.scenario.IdentifyResult` (read by name, nothing recomputed but the unwrap
    of predicted angles): window, x0, future controls, truth, prediction mean and samples,
    both 3D rods, eigenvalues, parameters, frequencies and timings, at steps ``t0 .. t0+60``.
    ``frames`` (61, height, width, 3) uint8, optional: camera images of the true states."""
    window_state = np.asarray(result.window_state, dtype=np.float64)
    n = len(window_state)
    state0 = np.asarray(result.state0, dtype=np.float64)
    truth_state = np.asarray(result.truth_state, dtype=np.float64)
    log_window(rec, window_state[:, 0], window_state[:, 1], result.window_u, t0=t0)
    log_future_controls(rec, result.u_future, t0=t0, window=n)
    log_truth(rec, state0, truth_state, t0=t0, window=n)
    pred_theta = log_prediction(rec, float(state0[0]), result.pred_mean,
                                result.pred_samples if len(result.pred_samples) else None, t0=t0, window=n)
    true_theta = np.concatenate([window_state[:, 0], [state0[0]], truth_state[:, 0]])
    log_pendulum_geometry(rec, L.PENDULUM_TRUE, result.l, step=t0)
    log_pendulum_geometry(rec, L.PENDULUM_PREDICTED, result.l, step=t0, color=(230, 120, 30, 110))
    log_pendulum_poses(rec, L.PENDULUM_TRUE, true_theta, _steps(t0, len(true_theta)))
    log_pendulum_poses(rec, L.PENDULUM_PREDICTED, np.concatenate([[state0[0]], pred_theta]),
                       _steps(t0 + n, len(pred_theta) + 1))
    log_eigenvalues(rec, result.eigenvalues,
                    result.eigenvalue_samples if len(result.eigenvalue_samples) else None,
                    omega_true=result.true_frequency, dominant=result.dominant_eigenvalue, dt=result.dt, t0=t0)
    log_identify_params(rec, result.g, result.m, result.l, omega_identified=result.identified_frequency,
                        omega_true=result.true_frequency, t0=t0, rmse_theta=float(result.rmse_theta),
                        seed=int(result.seed), samples=int(result.samples), solver=str(result.solver),
                        in_distribution=bool(all(result.in_distribution.values())),
                        window_length=int(getattr(result, "window_length", L.WINDOW)),
                        posterior_width=float(getattr(result, "posterior_width", float("nan"))))
    log_timings(rec, result.timings, t0=t0)
    log_identify_summary(rec, result, t0=t0)
    if frames is not None:
        log_camera_frames(rec, frames, _steps(t0, len(frames)))


def log_mpc_run(rec: rr.RecordingStream, result, m0: int = 0) -> None:
    """Everything of one closed loop from the fields of :class:`app.scenario.MPCResult`:
    states, torques, costs, the rod, every plan (the first ``result.excitation_steps``, the
    excitation, have none; the MPC plans from that step on) and the outcome, at closed-loop steps
    ``m0 .. m0+T``."""
    states = np.asarray(result.states, dtype=np.float64)
    log_pendulum_geometry(rec, L.MPC_PENDULUM, result.l, step=m0, timeline=L.MPC_STEP, color=MPC_COLOR)
    log_mpc_closed_loop(rec, states, result.torques, result.costs, m0=m0)
    log_mpc_plans(rec, result.plans_theta, result.plans_torque, length=result.l, m0=m0)
    width = getattr(result, "posterior_width", None)
    if width is not None and len(width):
        log_mpc_posterior(rec, width, getattr(result, "posterior_window", None), m0=m0)
    extra: dict[str, float | int | bool | str] = {
        "success_rule": str(result.success_rule), "horizon": int(result.horizon),
        "excitation_steps": int(result.excitation_steps), "excitation": str(result.excitation),
        "cancelled": bool(result.cancelled),
        "safe_actions": int(np.sum(result.used_safe_action)), "g": float(result.g), "m": float(result.m),
        "l": float(result.l), "seed": int(result.seed),
    }
    extra.update({f"{k}_ms": float(v) for k, v in result.timings.items()})
    ref = getattr(result, "reference", None)
    if ref is not None and len(ref.torques):
        log_mpc_reference(rec, ref.states, ref.torques, ref.costs, m0=m0)
        extra.update(reference_total_cost=float(np.sum(ref.costs)), reference_success=bool(ref.success),
                     reference_controller=str(ref.controller))
    total = float(np.sum(result.costs))
    log_mpc_summary(rec, success=result.success, total_cost=total, steps=len(states) - 1, m0=m0, **extra)
    _at(rec, L.MPC_STEP, m0)
    rec.log(L.MPC_OUTCOME, rr.TextDocument(mpc_outcome_markdown(
        bool(result.success), total, str(result.success_rule), excitation=str(result.excitation),
        reference_cost=float(np.sum(ref.costs)) if ref is not None and len(ref.torques) else None,
        reference_success=bool(ref.success) if ref is not None else None,
        g=float(result.g), m=float(result.m), l=float(result.l), excitation_steps=int(result.excitation_steps)),
        media_type=rr.MediaType.MARKDOWN))
