"""The cart-pole's recordings: one small ``log_*`` per concern, and :data:`CARTPOLE`, the family
a :class:`~vcnode.recording.session.SessionRecording` takes to record cart-pole runs.

Shapes and units: states ``(x, ẋ, θ, θ̇)`` in m, m/s, rad (θ from upright, continuous), rad/s;
observations ``(x, ẋ, cos θ, sin θ, θ̇)``; the force F in N; ``N = 30`` window steps, ``H = 30``
predicted steps, ``K`` posterior samples, ``T`` closed-loop steps (0.02 s each). Results are
read by field name (the explorer's :class:`app.scenario.CartPoleIdentifyResult` and
:class:`app.scenario.CartPoleMPCResult`); nothing is simulated here. Entity paths:
:mod:`vcnode.recording.layout`; the blueprint: :mod:`vcnode.recording.cartpole_blueprint`.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from vcnode.recording import layout as L
from vcnode.recording.cartpole_blueprint import build_cartpole_blueprint
from vcnode.recording.log import (
    EIG_COLOR,
    EIG_SAMPLE_COLOR,
    FUTURE_COLOR,
    MEAN_COLOR,
    MPC_COLOR,
    PLAN_COLOR,
    REFERENCE_COLOR,
    REFERENCE_LINE_COLOR,
    SAMPLE_COLOR,
    TORQUE_COLOR,
    TRUTH_COLOR,
    WINDOW_COLOR,
    _at,
    _steps,
    _style,
    from_upright,
    log_camera_frames,
    log_scalars,
    rod_quaternions,
)
from vcnode.recording.session import RecordingFamily

#: the hinge relative to the cart's centre, the cart's half sizes and the pole's radius (m), as assets/cartpole.xml
PIVOT = (0.0, -0.12, 0.0)
CART_HALF = (0.2, 0.08, 0.1)
POLE_RADIUS = 0.03
CART_COLOR = (64, 102, 178, 255)


def _theta(obs: np.ndarray, start: float) -> np.ndarray:
    """Continuous θ (…, T) of observations (…, T, 5), its first value nearest ``start`` (rad)."""
    theta = np.unwrap(np.arctan2(obs[..., 3], obs[..., 2]), axis=-1)
    shift = 2 * np.pi * np.round((np.asarray(start, dtype=np.float64) - theta[..., 0]) / (2 * np.pi))
    return theta + shift[..., None]


def log_cartpole_scene_setup(rec: rr.RecordingStream) -> None:
    """Static parts, as the pendulum's (:func:`vcnode.recording.log.log_scene_setup`): the
    z-up world frame, the unit circle of the eigenvalue plane, the rail and the styles (names,
    colours) of every fixed time series."""
    rec.log(L.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(L.MPC_PLAN, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    angle = np.linspace(0.0, 2 * np.pi, 129)
    rec.log(L.UNIT_CIRCLE, rr.LineStrips2D([np.stack([np.cos(angle), np.sin(angle)], axis=1)],
                                           colors=[(150, 150, 150, 255)], radii=[0.001]), static=True)
    rec.log(L.CARTPOLE_TRACK, rr.Boxes3D(centers=[(0.0, 0.05, -0.12)], half_sizes=[(2.4, 0.02, 0.02)],
                                         colors=[(50, 50, 60, 255)]), static=True)
    for role, name, color, width in ((L.WINDOW_ROLE, "window", WINDOW_COLOR, 2.0), (L.TRUTH_ROLE, "truth", TRUTH_COLOR, 2.0),
                                     (L.MEAN_ROLE, "prediction mean", MEAN_COLOR, 3.0)):
        _style(rec, L.series(L.X, role), f"{name} x (m)", color, width)
        _style(rec, L.series(L.THETA, role), f"{name} θ (rad)", color, width)
    _style(rec, L.series(L.FORCE, L.WINDOW_ROLE), "window F (N)", TORQUE_COLOR)
    _style(rec, L.series(L.FORCE, L.FUTURE_ROLE), "future F (N)", FUTURE_COLOR)
    _style(rec, L.MPC_THETA_UP, "learned MPC: θ from up (rad)", TRUTH_COLOR, 3.0)
    _style(rec, L.MPC_COST, "stage cost", TORQUE_COLOR)
    _style(rec, L.MPC_COST_TOTAL, "cumulative cost", MPC_COLOR)
    _style(rec, L.MPC_X, "learned MPC: x (m)", TRUTH_COLOR, 3.0)
    _style(rec, L.MPC_FORCE, "applied F (N)", FUTURE_COLOR)
    _style(rec, L.MPC_REFERENCE_X, "true dynamics: x (m)", REFERENCE_LINE_COLOR)
    _style(rec, L.MPC_REFERENCE_FORCE, "true dynamics: F (N)", REFERENCE_LINE_COLOR)
    _style(rec, L.MPC_REFERENCE_THETA_UP, "true dynamics: θ from up (rad)", REFERENCE_LINE_COLOR)
    _style(rec, L.MPC_REFERENCE_COST_TOTAL, "true dynamics: cumulative cost", REFERENCE_LINE_COLOR)


def log_cartpole_geometry(rec: rr.RecordingStream, entity: str, half_length: float, step: int, timeline: str,
                          pole_color=(205, 77, 51, 255), cart_color=CART_COLOR) -> None:
    """The cart's box and the pole (a capsule of length 2 l along the pole frame's +z, the
    frame at the hinge) of ``entity``, from ``timeline = step`` on."""
    _at(rec, timeline, step)
    rec.log(f"{entity}/{L.CART}", rr.Boxes3D(half_sizes=[CART_HALF], colors=[cart_color]))
    rec.log(f"{entity}/{L.POLE}/{L.ROD}", rr.Capsules3D(lengths=[2.0 * float(half_length)], radii=[POLE_RADIUS],
                                                        colors=[pole_color]))


def log_cartpole_poses(rec: rr.RecordingStream, entity: str, x, theta, steps, timeline: str = L.STEP) -> None:
    """Poses of ``entity``: the cart at x (T,) m, the pole turned by θ (T,) rad about +y, at ``steps`` (T,)."""
    x, theta = np.asarray(x, dtype=np.float64).reshape(-1), np.asarray(theta, dtype=np.float64).reshape(-1)
    steps = np.asarray(steps, dtype=np.int64)
    if not (x.shape == theta.shape == steps.shape):
        raise ValueError(f"cart-pole poses need x, θ and steps of one length, got {x.shape}, {theta.shape}, {steps.shape}")
    index = [rr.TimeColumn(timeline, sequence=steps)]
    rec.send_columns(entity, indexes=index, columns=rr.Transform3D.columns(
        translation=np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)))
    rec.send_columns(f"{entity}/{L.POLE}", indexes=index, columns=rr.Transform3D.columns(
        translation=np.tile(PIVOT, (len(x), 1)), quaternion=rod_quaternions(theta)))


def log_cartpole_identify_run(rec: rr.RecordingStream, result, t0: int = 0, frames=None) -> None:
    """One identify-and-predict run (the fields of :class:`app.scenario.CartPoleIdentifyResult`)
    at steps ``t0 .. t0+60``: window, truth, prediction (mean, samples) of θ and x, the forces,
    both 3D cart-poles, the eigenvalues with the true pole's pairs, the parameters and the summary;
    ``frames`` (61, height, width, 3) uint8, optional: MuJoCo camera images of the true states."""
    ws, s0, ts = (np.asarray(a, dtype=np.float64) for a in (result.window_state, result.state0, result.truth_state))
    n = len(ws)
    mean, samples = np.asarray(result.pred_mean, dtype=np.float64), np.asarray(result.pred_samples, dtype=np.float64)
    w_steps, t_steps, p_steps = _steps(t0, n), _steps(t0 + n, len(ts) + 1), _steps(t0 + n + 1, len(mean))
    truth = np.concatenate([s0[None], ts])
    pred_theta = _theta(mean, s0[2])
    for quantity, col, pred in ((L.THETA, 2, pred_theta), (L.X, 0, mean[:, 0])):
        log_scalars(rec, L.series(quantity, L.WINDOW_ROLE), L.STEP, w_steps, ws[:, col])
        log_scalars(rec, L.series(quantity, L.TRUTH_ROLE), L.STEP, t_steps, truth[:, col])
        log_scalars(rec, L.series(quantity, L.MEAN_ROLE), L.STEP, p_steps, pred)
    if len(samples):
        sample_theta = _theta(samples, np.full(len(samples), s0[2]))
        for k in range(len(samples)):
            for quantity, values in ((L.THETA, sample_theta[k]), (L.X, samples[k, :, 0])):
                path = L.sample_series(quantity, k)
                rec.log(path, rr.SeriesLines(colors=[SAMPLE_COLOR], widths=[1.0], names=[f"sample {k}"]), static=True)
                log_scalars(rec, path, L.STEP, p_steps, values)
    log_scalars(rec, L.series(L.FORCE, L.WINDOW_ROLE), L.STEP, w_steps, np.asarray(result.window_u).reshape(-1))
    log_scalars(rec, L.series(L.FORCE, L.FUTURE_ROLE), L.STEP, _steps(t0 + n, len(result.u_future)),
                np.asarray(result.u_future).reshape(-1))
    half = float(result.params["l"])
    log_cartpole_geometry(rec, L.CARTPOLE_TRUE, half, t0, L.STEP)
    log_cartpole_geometry(rec, L.CARTPOLE_PREDICTED, half, t0, L.STEP, pole_color=(230, 120, 30, 110),
                          cart_color=(230, 120, 30, 80))
    true_all = np.concatenate([ws, truth])
    log_cartpole_poses(rec, L.CARTPOLE_TRUE, true_all[:, 0], true_all[:, 2], _steps(t0, len(true_all)))
    log_cartpole_poses(rec, L.CARTPOLE_PREDICTED, np.append(s0[0], mean[:, 0]), np.append(s0[2], pred_theta),
                       _steps(t0 + n, len(mean) + 1))
    log_cartpole_eigenvalues(rec, result, t0)
    values = {**{k: float(v) for k, v in result.params.items()}, "omega_pole": float(result.pole_frequency),
              "rmse_x": float(result.rmse_x), "rmse_theta": float(result.rmse_theta), "seed": int(result.seed),
              "samples": int(result.samples), "solver": str(result.solver),
              "in_distribution": bool(all(result.in_distribution.values()))}
    _at(rec, L.STEP, t0)
    rec.log(L.IDENTIFY_PARAMS, rr.AnyValues(**values))
    if result.timings:
        rec.log(L.IDENTIFY_TIMINGS, rr.AnyValues(**{f"{k}_ms": float(v) for k, v in result.timings.items()}))
    p = result.params
    lines = [f"**g = {p['g']:.2f} m/s², m_cart = {p['m_cart']:.2f} kg, m_pole = {p['m_pole']:.3f} kg, "
             f"l = {p['l']:.2f} m**, seed {int(result.seed)}"
             f"{'' if all(result.in_distribution.values()) else ' (out of the training range)'}", "",
             f"- RMSE over the prediction: x {result.rmse_x:.3f} m, θ {result.rmse_theta:.3f} rad "
             f"({result.solver}, K = {int(result.samples)})",
             f"- true pole ω₀ = {result.pole_frequency:.2f} rad/s",
             f"- total {float(result.timings.get('total', float('nan'))):.0f} ms"]
    rec.log(L.IDENTIFY_SUMMARY, rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN))
    if frames is not None:
        log_camera_frames(rec, frames, _steps(t0, len(frames)))


def log_cartpole_eigenvalues(rec: rr.RecordingStream, result, t0: int = 0) -> None:
    """λ of A_d (mean and posterior samples) as points (Re, Im), the true pole's pairs about
    hanging down exp(±i ω₀ dt) and about upright exp(±ω₀ dt), from step ``t0``."""
    lam = np.asarray(result.eigenvalues, dtype=np.complex128).ravel()
    _at(rec, L.STEP, t0)
    rec.log(L.EIG_IDENTIFIED, rr.Points2D(np.stack([lam.real, lam.imag], axis=1), colors=[EIG_COLOR], radii=[0.004]))
    cloud = np.asarray(result.eigenvalue_samples, dtype=np.complex128).ravel()
    if cloud.size:
        rec.log(L.EIG_SAMPLES, rr.Points2D(np.stack([cloud.real, cloud.imag], axis=1), colors=[EIG_SAMPLE_COLOR],
                                           radii=[0.002]))
    w = float(result.pole_frequency) * float(result.dt)
    hanging, upright = np.exp(np.array([1j, -1j]) * w), np.exp(np.array([w, -w]))
    rec.log(L.EIG_REFERENCE, rr.Points2D(np.stack([hanging.real, hanging.imag], axis=1), colors=[REFERENCE_COLOR],
                                         radii=[0.005], labels=[f"hanging ω₀ = {result.pole_frequency:.2f} rad/s", ""]))
    rec.log(L.EIG_REFERENCE_UPRIGHT, rr.Points2D(np.stack([upright, np.zeros(2)], axis=1),
                                                 colors=[REFERENCE_LINE_COLOR], radii=[0.005], labels=["upright", ""]))


def log_cartpole_mpc_run(rec: rr.RecordingStream, result, m0: int = 0) -> None:
    """One closed loop (the fields of :class:`app.scenario.CartPoleMPCResult`) at ``m0 .. m0+T``:
    θ from upright, x, forces, costs, the cart-pole, every plan (stages ahead: θ, x, F and the
    pole tip's path), the reference beside it and the outcome."""
    states = np.asarray(result.states, dtype=np.float64)
    forces, costs = np.asarray(result.forces, dtype=np.float64).reshape(-1), np.asarray(result.costs, dtype=np.float64)
    n = len(forces)
    both = (L.MPC_STEP, L.STEP)
    half = float(result.params["l"])
    log_scalars(rec, L.MPC_THETA_UP, both, _steps(m0, n + 1), from_upright(states[:, 2]))
    log_scalars(rec, L.MPC_X, both, _steps(m0, n + 1), states[:, 0])
    log_scalars(rec, L.MPC_FORCE, both, _steps(m0, n), forces)
    log_scalars(rec, L.MPC_COST, both, _steps(m0, n), costs)
    log_scalars(rec, L.MPC_COST_TOTAL, both, _steps(m0, n), np.cumsum(costs))
    log_cartpole_geometry(rec, L.MPC_CARTPOLE, half, m0, L.MPC_STEP, pole_color=MPC_COLOR)
    log_cartpole_poses(rec, L.MPC_CARTPOLE, states[:, 0], states[:, 2], _steps(m0, n + 1), timeline=L.MPC_STEP)
    plans_theta, plans_x = np.asarray(result.plans_theta), np.asarray(result.plans_x)
    plans_force = np.asarray(result.plans_force).reshape(len(plans_theta), -1)
    for k in range(len(plans_theta)):
        if not np.all(np.isfinite(plans_theta[k])):
            continue
        theta = plans_theta[k] - 2 * np.pi * np.floor((plans_theta[k][0] + np.pi) / (2 * np.pi))
        ahead = np.arange(len(theta), dtype=np.float64)
        _at(rec, L.MPC_STEP, m0 + k)
        zero = np.zeros_like(ahead)
        rec.log(L.MPC_PLAN_THETA, rr.LineStrips3D([np.stack([ahead, zero, theta], axis=1)], colors=[PLAN_COLOR],
                                                  radii=[0.02], labels=["θ plan (rad)"]))
        rec.log(L.MPC_PLAN_X, rr.LineStrips3D([np.stack([ahead, zero, plans_x[k]], axis=1)], colors=[MPC_COLOR],
                                              radii=[0.02], labels=["x plan (m)"]))
        rec.log(L.MPC_PLAN_TORQUE, rr.LineStrips3D([np.stack([ahead[:-1], zero[:-1], plans_force[k]], axis=1)],
                                                   colors=[TORQUE_COLOR], radii=[0.02], labels=["F plan (N)"]))
        tip = np.stack([plans_x[k] + 2 * half * np.sin(theta), np.full_like(theta, PIVOT[1]), 2 * half * np.cos(theta)],
                       axis=1)
        rec.log(L.MPC_PLAN_3D, rr.LineStrips3D([tip], colors=[PLAN_COLOR], radii=[0.01]))
    ref = getattr(result, "reference", None)
    extra: dict[str, object] = {}
    if ref is not None and len(ref.forces):
        rs = np.asarray(ref.states, dtype=np.float64)
        rn = len(ref.forces)
        log_scalars(rec, L.MPC_REFERENCE_THETA_UP, both, _steps(m0, rn + 1), from_upright(rs[:, 2]))
        log_scalars(rec, L.MPC_REFERENCE_X, both, _steps(m0, rn + 1), rs[:, 0])
        log_scalars(rec, L.MPC_REFERENCE_FORCE, both, _steps(m0, rn), np.asarray(ref.forces).reshape(-1))
        log_scalars(rec, L.MPC_REFERENCE_COST_TOTAL, both, _steps(m0, rn), np.cumsum(ref.costs))
        log_cartpole_geometry(rec, L.MPC_REFERENCE_CARTPOLE, half, m0, L.MPC_STEP, pole_color=(30, 30, 36, 90),
                              cart_color=(30, 30, 36, 60))
        log_cartpole_poses(rec, L.MPC_REFERENCE_CARTPOLE, rs[:, 0], rs[:, 2], _steps(m0, rn + 1), timeline=L.MPC_STEP)
        extra = {"reference_total_cost": float(np.sum(ref.costs)), "reference_success": bool(ref.success),
                 "reference_controller": str(ref.controller)}
    total = float(np.sum(costs))
    _at(rec, L.MPC_STEP, m0)
    rec.log(L.MPC_SUMMARY, rr.AnyValues(
        success=bool(result.success), total_cost=total, steps=int(n), success_rule=str(result.success_rule),
        horizon=int(result.horizon), excitation_steps=int(result.excitation_steps), cancelled=bool(result.cancelled),
        safe_actions=int(np.sum(result.used_safe_action)), seed=int(result.seed),
        **{k: float(v) for k, v in result.params.items()}, **extra))
    verdict = "✓ swung up and held" if result.success else "✗ not swung up"
    p = result.params
    lines = [f"**{verdict}** ({result.success_rule})", "",
             f"- g = {p['g']:.2f} m/s², m_cart = {p['m_cart']:.2f} kg, m_pole = {p['m_pole']:.3f} kg, l = {p['l']:.2f} m",
             f"- return, learned MPC: **{-total:.1f}**"]
    if extra:
        lines.append(f"- return, true dynamics ({ref.controller}): **{-extra['reference_total_cost']:.1f}** "
                     f"{'✓' if ref.success else '✗'}")
    rec.log(L.MPC_OUTCOME, rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN))


#: the cart-pole's family for :class:`~vcnode.recording.session.SessionRecording`
CARTPOLE = RecordingFamily(
    required=L.CARTPOLE_PARAMS, blueprint=build_cartpole_blueprint, setup=log_cartpole_scene_setup,
    log_identify=lambda rec, result, t0, frames=None: log_cartpole_identify_run(rec, result, t0=t0, frames=frames),
    log_mpc=lambda rec, result, m0: log_cartpole_mpc_run(rec, result, m0=m0),
    identify_steps=lambda result: len(result.window_state) + 1 + len(result.truth_state))

__all__ = ["CARTPOLE", "log_cartpole_eigenvalues", "log_cartpole_geometry", "log_cartpole_identify_run",
           "log_cartpole_mpc_run", "log_cartpole_poses", "log_cartpole_scene_setup"]
