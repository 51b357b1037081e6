"""Pure functions from scenario results to what the explorer draws (no viser objects here).

Plots are uPlot data tuples ``(x, y1, y2, …)`` of 1-D float arrays plus their series, axes
and scales (colours and fonts from :mod:`app.plot_style`); the scene is described by rod
angles and tip paths in metres. Keeping this apart from :mod:`app.explorer` makes every
number on screen testable without a browser.

Angles on the plots are θ measured from upright (θ = 0 the rod points up) and wrapped, so
they never climb past 2π when the rod spins: the identification's plots wrap to [0, 2π)
(hanging down is π, in the middle, so a swing is one continuous curve), the swing-up's to
[-π, π) (the goal, upright, is 0). A line is broken (NaN) where the wrapped angle jumps.
uPlot needs one shared, sorted x: a series is NaN where the x belongs to another.

Coordinates of the 3D scene: z up, the rod swings in the x-z plane about the +y hinge axis,
θ = 0 upright, the tip of a rod of length l at ``(l sin θ, 0, l cos θ)`` (as MuJoCo's model).
"""

from __future__ import annotations

import math

import numpy as np

from app import plot_style as S
from app.scenario import HORIZON, MPC_STEPS, WINDOW, IdentifyResult, MPCProgress, MPCResult, ReferenceResult

#: future steps at which a translucent ghost rod shows the predicted pose
GHOST_STEPS = (5, 10, 15, 20, 25, 30)
TWO_PI = 2.0 * math.pi
#: the label of the true-dynamics reference in every MPC plot and text
REFERENCE_LABEL = "true dynamics (iLQR)"


def placeholder_identify() -> IdentifyResult:
    """A result with the right shapes (the rod hanging still), for the plots before the first run."""
    z3, z1 = np.zeros((30, 3)), np.zeros((30, 1))
    down = np.tile([np.pi, 0.0], (30, 1))
    return IdentifyResult(
        g=10.0, m=1.0, l=1.0, seed=0, solver="exact", samples=0, dt=0.05, start_state=np.array([np.pi, 0.0]),
        window_obs=z3, window_state=down, window_u=z1, x0=np.array([-1.0, 0.0, 0.0]), state0=np.array([np.pi, 0.0]),
        u_future=z1, pred_mean=np.tile([-1.0, 0.0, 0.0], (30, 1)), pred_samples=np.zeros((0, 30, 3)),
        truth_obs=z3, truth_state=down, eigenvalues=np.ones(1, dtype=np.complex128),
        eigenvalue_samples=np.zeros((0, 1), dtype=np.complex128), mode_amplitude=np.zeros(1),
        identified_frequency=None, dominant_eigenvalue=None, true_frequency=3.873, rmse_theta=0.0,
        in_distribution={"g": True, "m": True, "l": True},
    )


def empty_progress(steps: int = MPC_STEPS) -> MPCProgress:
    """The swing-up before its first step: the rod hanging down at rest."""
    return MPCProgress(k=0, steps=steps, dt=0.05, excitation_steps=30, states=np.array([[np.pi, 0.0]]),
                       torques=np.zeros((0, 1)), costs=np.zeros(0), plan_theta=None, plan_torque=None,
                       solve_s=float("nan"), elapsed_s=0.0)


def rod_wxyz(theta: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) turning the rod's +z by θ (rad) about +y."""
    return (math.cos(theta / 2.0), 0.0, math.sin(theta / 2.0), 0.0)


def tips(theta: np.ndarray, length: float) -> np.ndarray:
    """Tip positions (T, 3) in metres for angles θ (T,) rad of a rod of ``length`` m."""
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    return np.stack([length * np.sin(theta), np.zeros_like(theta), length * np.cos(theta)], axis=1)


def wrap_hanging(theta: np.ndarray) -> np.ndarray:
    """θ from upright wrapped to [0, 2π) (hanging down = π), rad, NaN where it jumps."""
    return _break_jumps(np.mod(np.asarray(theta, dtype=np.float64), TWO_PI))


def wrap_upright(theta: np.ndarray) -> np.ndarray:
    """θ from upright wrapped to [-π, π) (upright = 0), rad, NaN where it jumps."""
    return _break_jumps(np.mod(np.asarray(theta, dtype=np.float64) + math.pi, TWO_PI) - math.pi)


def _break_jumps(y: np.ndarray) -> np.ndarray:
    y = y.copy()
    finite = np.flatnonzero(np.isfinite(y))
    if len(finite) > 1:
        jumps = finite[1:][np.abs(np.diff(y[finite])) > math.pi]
        y[jumps] = np.nan  # no vertical line across the plot where the angle wraps
    return y


def pieces(x: np.ndarray, y: np.ndarray, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """A polyline cut at its NaNs into exactly ``n`` pieces (empty ones padded; pieces past the
    ``n``-th joined to the last). uPlot draws across NaN, so each piece is its own series."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    cuts = np.flatnonzero(~np.isfinite(y))
    bounds = [0, *cuts.tolist(), len(y)]
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        a = a + 1 if a in cuts else a
        if b > a:
            out.append((x[a:b], y[a:b]))
    while len(out) > n:
        (xa, ya), (xb, yb) = out[-2], out.pop()
        out[-1] = (np.concatenate([xa, xb]), np.concatenate([ya, yb]))
    empty = (np.zeros(0), np.zeros(0))
    return out + [empty] * (n - len(out))


def _pieces_series(n: int, first: dict) -> list[dict]:
    """``first`` and ``n - 1`` unlabelled copies (no legend entry) for the other pieces."""
    return [first] + [{**first, "label": ""} for _ in range(n - 1)]


#: pieces of a wrapped angle per line (a 30-step window wraps at most twice at 8 rad/s)
PIECES = 3
#: pieces of the swing-up's closed loop (200 steps)
MPC_PIECES = 6


def merge(groups: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, ...]:
    """Polylines ``[(x_i, y_i), …]`` -> ``(x, y_1, …, y_n)`` on one sorted x (stable: equal x
    keep their order), each y NaN at the others' points."""
    x = np.concatenate([np.asarray(gx, dtype=np.float64) for gx, _ in groups])
    order = np.argsort(x, kind="stable")
    columns, offset = [], 0
    for gx, gy in groups:
        col = np.full(x.shape, np.nan)
        col[offset:offset + len(gx)] = np.asarray(gy, dtype=np.float64)
        columns.append(col[order])
        offset += len(gx)
    return (x[order], *columns)


def _now(t: float, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """A vertical "now" line at time ``t`` from ``lo`` to ``hi``."""
    return np.array([t, t]), np.array([lo, hi])


def ran_with(g: float, m: float, l: float, seed: int, extra: str = "") -> str:  # noqa: E741
    """The parameters a result ran with, rounded: ``g = 10.0 m/s², m = 1.00 kg, l = 1.00 m, seed 0``."""
    return f"g = {g:.1f} m/s², m = {m:.2f} kg, l = {l:.2f} m, seed {seed}{extra}"


# -- identify ---------------------------------------------------------------------------------
def timeline_plot(r: IdentifyResult, scale: float = 1.0, stale: bool = False) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """The window and the prediction on one time axis (s): the window's θ for t ∈ [-1.5, 0],
    then the truth, the mean prediction and the band of the posterior samples for t ∈ [0, 1.5],
    and a "now" line at t = 0 (the current state x0). θ from upright in [0, 2π) rad, each
    line in :data:`PIECES` series (cut where it wraps). Series: x, band high, band low, now,
    then the pieces of window, truth, prediction.
    Returns ``(data, series, bands, scales, axes)``."""
    dt = r.dt
    t_win = (np.arange(WINDOW + 1) - WINDOW) * dt
    t_fut = np.arange(HORIZON + 1) * dt
    window = np.append(r.window_state[:, 0], r.state0[0])
    truth = np.append(r.state0[0], r.truth_state[:, 0])
    mean = np.append(r.state0[0], r.pred_theta)
    samples = r.pred_theta_samples
    if len(samples):
        full = np.concatenate([np.full((len(samples), 1), r.state0[0]), samples], axis=1)
        hi, lo = full.max(axis=0), full.min(axis=0)
    else:
        hi = lo = mean
    # the band is drawn continuous from x0, shifted by x0's multiple of 2π (the y range clips it)
    shift = float(np.mod(r.state0[0], TWO_PI) - r.state0[0])
    lines = [pieces(t_win, wrap_hanging(window), PIECES), pieces(t_fut, wrap_hanging(truth), PIECES),
             pieces(t_fut, wrap_hanging(mean), PIECES)]
    groups = [(t_fut, hi + shift), (t_fut, lo + shift), _now(0.0, 0.0, TWO_PI)] + [g for line in lines for g in line]
    data = merge(groups)
    K = len(samples)
    series = ({"label": "t (s)"},
              {**S.line(f"band (K = {K})", "prediction", scale, 1.0, stale), "stroke": S.CSS["band"]},
              S.hidden(),
              S.line("now", "now", scale, 1.5, False, dash=[4, 4]),
              *_pieces_series(PIECES, S.line("window", "window", scale, 2.5, stale)),
              *_pieces_series(PIECES, S.line("true", "truth", scale, 2.5, stale)),
              *_pieces_series(PIECES, S.line("predicted", "prediction", scale, 2.5, stale)))
    bands = ({"series": [1, 2], "fill": S.CSS["stale_band"] if stale else S.CSS["band"]},)
    scales = {"x": {"time": False, "range": [float(t_win[0]), float(t_fut[-1])]},
              "y": {"range": [-0.1, TWO_PI + 0.1]}}
    return data, series, bands, scales, S.axes("", "θ (rad)", scale, y_ticks=S.PI_TICKS_HANGING)


def torque_strip(r: IdentifyResult, scale: float = 1.0) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """Torques (N·m) on the same time axis (it carries the axis title for the θ plot above):
    the window's, then the fresh ones applied from x0."""
    dt = r.dt
    t_win = (np.arange(WINDOW) - WINDOW) * dt
    t_fut = np.arange(HORIZON) * dt
    data = merge([(t_win, r.window_u[:, 0]), (t_fut, r.u_future[:, 0]), _now(0.0, -2.0, 2.0)])
    series = ({"label": "t (s)"}, S.line("u in the window", "torque", scale, 1.5),
              S.line("u applied from now", "torque", scale, 1.5, dash=[5, 3]), S.line("", "now", scale, 1.5, dash=[4, 4]))
    scales = {"x": {"time": False, "range": [float(t_win[0]), float(HORIZON * dt)]}, "y": {"range": [-2.2, 2.2]}}
    return data, series, scales, S.axes("time t (s), 0 = now", "N·m", scale, strip=True)


def timeline_legend(r: IdentifyResult, scale: float = 1.0, caption: str | None = None) -> str:
    """The legend of :func:`timeline_plot` (HTML), after a caption: the parameters the plot
    ran with (default) or what is being computed."""
    caption = caption if caption is not None else f"ran with {ran_with(r.g, r.m, r.l, r.seed)}"
    return f'<div class="vc-caption">{caption}</div>' + S.legend_html(
        [("window", "window", "line"), ("true", "truth", "line"), ("predicted", "prediction", "line"),
         (f"posterior band (K = {r.samples})", "prediction", "band"), ("now", "now", "dash")], scale,
        note="θ from upright, π = hanging down")


def torque_legend(scale: float = 1.0) -> str:
    """The legend of :func:`torque_strip` (HTML)."""
    return S.legend_html([("in the window", "torque", "line"), ("applied from now", "torque", "dash")], scale,
                         note="torque u (N·m)")


def theta_dot_plot(r: IdentifyResult, scale: float = 1.0) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """θ̇ (rad/s): window, truth, mean prediction and posterior band on the same time axis."""
    dt = r.dt
    t_win = (np.arange(WINDOW + 1) - WINDOW) * dt
    t_fut = np.arange(HORIZON + 1) * dt
    window = np.append(r.window_state[:, 1], r.state0[1])
    truth = np.append(r.state0[1], r.truth_state[:, 1])
    mean = np.append(r.state0[1], r.pred_mean[:, 2])
    if len(r.pred_samples):
        full = np.concatenate([np.full((len(r.pred_samples), 1), r.state0[1]), r.pred_samples[:, :, 2]], axis=1)
        hi, lo = full.max(axis=0), full.min(axis=0)
    else:
        hi = lo = mean
    data = merge([(t_win, window), (t_fut, truth), (t_fut, mean), (t_fut, hi), (t_fut, lo)])
    series = ({"label": "t (s)"}, S.line("window", "window", scale), S.line("true", "truth", scale),
              S.line("predicted", "prediction", scale),
              {**S.line("posterior band", "prediction", scale, 1.0), "stroke": S.CSS["band"]}, S.hidden())
    bands = ({"series": [4, 5], "fill": S.CSS["band"]},)
    return data, series, bands, {"x": {"time": False}}, S.axes("time t (s)", "θ̇ (rad/s)", scale)


def theta_dot_legend(r: IdentifyResult, scale: float = 1.0) -> str:
    """The legend of :func:`theta_dot_plot` (HTML)."""
    return S.legend_html([("window", "window", "line"), ("true", "truth", "line"), ("predicted", "prediction", "line"),
                          (f"posterior band (K = {r.samples})", "prediction", "band")], scale)


def window_oscillates(r: IdentifyResult) -> bool:
    """Is the window a swing about hanging down? The rod never passes over the top (θ stays
    within one turn between two upright positions) and turns back at least once."""
    theta = np.append(r.window_state[:, 0], r.state0[0])
    turns = np.floor(np.asarray(theta) / TWO_PI)
    speed = np.append(r.window_state[:, 1], r.state0[1])
    reverses = bool(np.any(np.sign(speed[1:]) * np.sign(speed[:-1]) < 0))
    return bool(np.all(turns == turns[0])) and reverses


def eigen_plot(r: IdentifyResult, scale: float = 1.0) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """The complex plane zoomed near λ = 1 (where a pendulum's slow modes live): the unit
    circle, the posterior cloud, the dominant pair λ* (ringed), the true small-angle pair
    ``exp(±i ω₀ dt)`` and the other, decaying modes muted. Fixed, equal-unit ranges
    (the plot is drawn square). Returns ``(data, series, scales, axes)``."""
    lam = np.asarray(r.eigenvalues, dtype=np.complex128)
    cloud = np.asarray(r.eigenvalue_samples, dtype=np.complex128).reshape(-1)
    ref = np.exp(np.array([1j, -1j]) * r.true_frequency * r.dt)
    star = r.dominant_eigenvalue
    dominant = np.array([star, np.conj(star)]) if star is not None else np.zeros(0, dtype=np.complex128)
    others = np.array([z for z in lam if star is None or min(abs(z - star), abs(z - np.conj(star))) > 1e-9])
    focus = np.concatenate([ref, dominant, [1.0 + 0j]])
    half = max(0.15, 1.25 * float(np.max(np.abs(focus - (1.0 + 0j)))))
    center = 1.0 - 0.6 * half
    # the arc of the unit circle inside the view, upper and lower half (each monotonic in Re λ)
    angles = np.linspace(0.0, min(math.pi, 2.2 * half), 61)
    upper, lower = np.exp(1j * angles), np.exp(-1j * angles)
    groups = [(upper.real, upper.imag), (lower.real, lower.imag), (cloud.real, cloud.imag),
              (others.real, others.imag), (dominant.real, dominant.imag), (ref.real, ref.imag)]
    data = merge(groups)
    if star is None:
        dom_label = "λ* dominant: none (all real)"
    else:
        dom_label = f"λ* identified: ω = {abs(np.angle(star)) / r.dt:.2f} rad/s"
    series = ({"label": "Re λ"},
              S.line("|λ| = 1", "circle", scale, 1.5),
              S.line("", "circle", scale, 1.5),
              S.dots(f"samples (K = {r.samples})", "samples", 4, scale),
              S.dots("other modes (decaying)", "muted", 6, scale),
              S.dots(dom_label, "prediction", 12, scale, ring=True),
              S.dots(f"true pair: ω₀ = {r.true_frequency:.2f} rad/s", "truth", 10, scale))
    scales = {"x": {"time": False, "range": [center - half, center + half]}, "y": {"range": [-half, half]}}
    return data, series, scales, S.axes("Re λ", "Im λ", scale)


def eigen_legend(r: IdentifyResult, scale: float = 1.0) -> str:
    """The legend of :func:`eigen_plot` (HTML): λ* and the true pair with their ω."""
    star = r.dominant_eigenvalue
    dom = "λ* identified: none (all real)" if star is None else \
        f"λ* identified: ω = {abs(np.angle(star)) / r.dt:.2f} rad/s"
    return S.legend_html([(dom, "prediction", "ring"), (f"true pair: ω₀ = {r.true_frequency:.2f} rad/s", "truth", "dot"),
                          (f"posterior samples (K = {r.samples})", "samples", "dot"),
                          ("other modes (decaying)", "muted", "dot"), ("|λ| = 1", "circle", "line")], scale)


def frequency_markdown(r: IdentifyResult) -> str:
    """Identified vs true frequency, rounded; "not defined" when the window is no swing."""
    true = r.true_frequency
    true_txt = f"true small-angle ω₀ = √(3g/2l) = **{true:.2f} rad/s**"
    if not window_oscillates(r):
        return (f"identified ω: **not defined**: the window is not a swing (the rod passes over the top "
                f"or never turns back), so no frequency is measured.  \n{true_txt}")
    if r.identified_frequency is None:
        return f"identified ω: **none**: every eigenvalue is real (no oscillating mode).  \n{true_txt}"
    w = r.identified_frequency
    lam = r.dominant_eigenvalue
    lam_txt = "" if lam is None else f"  \nλ* = {lam.real:.3f} {'+' if lam.imag >= 0 else '−'} {abs(lam.imag):.3f}i, |λ*| = {abs(lam):.3f}"
    return f"identified ω = **{w:.2f} rad/s** ({100.0 * (w - true) / true:+.0f} %)  \n{true_txt}{lam_txt}"


def timing_markdown(r: IdentifyResult) -> str:
    """Stage timings (ms) and the prediction error, rounded."""
    t = r.timings
    return (f"RMSE θ over 30 steps: **{r.rmse_theta:.2f} rad** · identify {t.get('identify', 0):.0f} ms · "
            f"predict ({r.solver}, K = {r.samples}) {t.get('predict', 0):.0f} ms · total {t.get('total', 0):.0f} ms")


def ood_markdown(in_distribution: dict[str, bool], training: dict[str, tuple[float, float]]) -> str:
    """A warning naming the parameters outside the training range, or a note that all are in."""
    out = [name for name, ok in in_distribution.items() if not ok]
    if not out:
        return "in distribution: every parameter inside the training range (0.4–1.6 × nominal)"
    names = ", ".join(f"{n} (trained on {training[n][0]:g}–{training[n][1]:g})" for n in out)
    return f"**⚠ out of distribution**: {names}. The model never saw such a pendulum: expect worse predictions."


# -- MPC ---------------------------------------------------------------------------------------
def mpc_progress(r: MPCResult, k: int) -> MPCProgress:
    """A finished episode seen after ``k`` steps (for replaying it like a stream)."""
    T = len(r.torques)
    k = int(min(max(k, 0), T))
    plan_at = k - 1
    plan = r.plans_theta[plan_at] if 0 <= plan_at < T else None
    has_plan = plan is not None and bool(np.all(np.isfinite(plan)))
    return MPCProgress(k=k, steps=T, dt=r.dt, excitation_steps=r.excitation_steps, states=r.states[: k + 1],
                       torques=r.torques[:k], costs=r.costs[:k], plan_theta=plan if has_plan else None,
                       plan_torque=r.plans_torque[plan_at] if has_plan else None,
                       solve_s=float(r.solve_times[plan_at]) if 0 <= plan_at < T else float("nan"),
                       elapsed_s=float("nan"), reference=r.reference)


def reference_upto(p: MPCProgress) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The reference's (t (n+1,) s, θ (n+1,) rad, torques (n,) N·m) from the end of the
    excitation up to step ``p.k`` (the two swing-ups advance together); None without one."""
    ref = p.reference
    if ref is None or len(ref.torques) == 0:
        return None
    n_exc = p.excitation_steps
    k = min(p.k, len(ref.torques))
    if k <= n_exc:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    t = np.arange(n_exc, k + 1) * p.dt
    return t, np.asarray(ref.states[n_exc:k + 1, 0], dtype=np.float64), \
        np.asarray(ref.torques[n_exc:k], dtype=np.float64).reshape(-1)


def _mpc_x_range(p: MPCProgress, horizon: int) -> list[float]:
    return [0.0, float((p.steps + horizon) * p.dt)]


def mpc_plot(p: MPCProgress, horizon: int, scale: float = 1.0, stale: bool = False) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """The closed loop so far: θ from upright in [-π, π) rad (0 = the goal), the excitation
    steps in the window's colour, then the controlled steps (each cut where it wraps into
    :data:`PIECES` / :data:`MPC_PIECES` series); the same pendulum swung up with the true
    dynamics (:data:`REFERENCE_LABEL`, dashed black, up to the same step) when ``p`` carries
    it; the whole 24-step plan made at the last step (dashed) and a "now" line.
    Series: x, plan, now, excitation pieces, reference pieces, closed-loop pieces.
    Returns ``(data, series, scales, axes)``."""
    k, n_exc = p.k, p.excitation_steps
    t = np.arange(k + 1) * p.dt
    theta = np.asarray(p.states[:, 0], dtype=np.float64)
    cut = min(n_exc, k) + 1
    exc = pieces(t[:cut], wrap_upright(theta[:cut]), PIECES)
    if k >= n_exc:
        ctrl = pieces(t[cut - 1:], wrap_upright(theta[cut - 1:]), MPC_PIECES)
    else:
        ctrl = pieces(np.zeros(0), np.zeros(0), MPC_PIECES)
    if p.plan_theta is not None:
        plan_t = (k - 1 + np.arange(len(p.plan_theta))) * p.dt
        start = float(np.mod(p.plan_theta[0] + math.pi, TWO_PI) - math.pi)
        plan = (plan_t, start + (np.asarray(p.plan_theta) - p.plan_theta[0]))
    else:
        plan = (np.zeros(0), np.zeros(0))
    ref = reference_upto(p)
    if ref is not None and len(ref[0]):
        reference = pieces(ref[0], wrap_upright(ref[1]), MPC_PIECES)
    else:
        reference = pieces(np.zeros(0), np.zeros(0), MPC_PIECES)
    data = merge([plan, _now(k * p.dt, -math.pi, math.pi), *exc, *reference, *ctrl])
    series = ({"label": "t (s)"},
              S.line("plan, 24 steps", "plan", scale, 2.5, stale, dash=[7, 4]),
              S.line("now", "now", scale, 1.5, False, dash=[4, 4]),
              *_pieces_series(PIECES, S.line("excitation", "window", scale, 2.5, stale)),
              # every piece labelled: a reader of the chart finds the whole curve by its label
              *[S.line(REFERENCE_LABEL, "reference", scale, 1.5, stale, dash=[9, 4]) for _ in range(MPC_PIECES)],
              *_pieces_series(MPC_PIECES, S.line("closed loop (true)", "truth", scale, 2.5, stale)))
    scales = {"x": {"time": False, "range": _mpc_x_range(p, horizon)}, "y": {"range": [-3.3, 3.3]}}
    return data, series, scales, S.axes("time t (s)", "θ (rad)", scale, y_ticks=S.PI_TICKS_UPRIGHT)


def mpc_legend(scale: float = 1.0) -> str:
    """The legend of :func:`mpc_plot` (HTML)."""
    return S.legend_html([("excitation", "window", "line"), ("learned MPC (true pendulum)", "truth", "line"),
                          (REFERENCE_LABEL, "reference", "dash"), ("plan, 24 steps", "plan", "dash"),
                          ("now", "now", "dash")], scale, note="θ from upright, 0 = up (the goal)")


def mpc_torque_legend(scale: float = 1.0) -> str:
    """The legend of :func:`mpc_torque_plot` (HTML)."""
    return S.legend_html([("applied", "torque", "line"), ("planned", "plan", "dash"),
                          (REFERENCE_LABEL, "reference", "dash")], scale, note="torque u (N·m)")


def cost_legend(scale: float = 1.0) -> str:
    """The legend of :func:`cost_plot` (HTML)."""
    return S.legend_html([("stage cost (left)", "torque", "line"), ("running cost (right)", "truth", "line"),
                          (f"running cost, {REFERENCE_LABEL}", "reference", "dash")], scale)


def mpc_torque_plot(p: MPCProgress, horizon: int, scale: float = 1.0, stale: bool = False) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """Torques (N·m) applied so far, the planned ones (dashed) and the reference's, on the MPC's time axis."""
    k = p.k
    applied = (np.arange(k) * p.dt, np.asarray(p.torques).reshape(-1))
    if p.plan_torque is not None:
        planned = ((k - 1 + np.arange(len(p.plan_torque))) * p.dt, np.asarray(p.plan_torque).reshape(-1))
    else:
        planned = (np.zeros(0), np.zeros(0))
    ref = reference_upto(p)
    reference = (ref[0][:-1], ref[2]) if ref is not None and len(ref[0]) else (np.zeros(0), np.zeros(0))
    data = merge([applied, planned, _now(k * p.dt, -2.0, 2.0), reference])
    series = ({"label": "t (s)"}, S.line("u applied", "torque", scale, 1.5, stale),
              S.line("u planned", "plan", scale, 1.5, stale, dash=[5, 3]), S.line("", "now", scale, 1.5, dash=[4, 4]),
              S.line(f"u, {REFERENCE_LABEL}", "reference", scale, 1.0, stale, dash=[6, 3]))
    scales = {"x": {"time": False, "range": _mpc_x_range(p, horizon)}, "y": {"range": [-2.2, 2.2]}}
    return data, series, scales, S.axes("time t (s)", "N·m", scale, strip=True)


def cost_plot(p: MPCProgress, horizon: int, scale: float = 1.0) -> tuple[tuple[np.ndarray, ...], tuple[dict, ...], dict, tuple[dict, ...]]:
    """Stage cost (left axis) and running cost (right axis, its own scale) so far, and the
    reference's running cost up to the same step."""
    t = np.arange(p.k) * p.dt
    costs = np.asarray(p.costs, dtype=np.float64)
    ref = p.reference
    if p.k:
        ref_run = np.full(p.k, np.nan)
        if ref is not None and len(ref.costs):
            n = min(p.k, len(ref.costs))
            ref_run[:n] = np.cumsum(np.asarray(ref.costs, dtype=np.float64))[:n]
        data = (t, costs, np.cumsum(costs), ref_run)
    else:
        data = (np.zeros(1), np.full(1, np.nan), np.full(1, np.nan), np.full(1, np.nan))
    series = ({"label": "t (s)"}, S.line("stage cost", "torque", scale, 1.5),
              {**S.line("running cost (right axis)", "truth", scale, 2.0), "scale": "run"},
              {**S.line(f"running cost, {REFERENCE_LABEL}", "reference", scale, 1.5, dash=[6, 3]), "scale": "run"})
    scales = {"x": {"time": False, "range": _mpc_x_range(p, horizon)}, "y": {"auto": True}, "run": {"auto": True}}
    return data, series, scales, S.axes("time t (s)", "stage cost", scale, right=("running cost", "run"))


def returns_markdown(p: MPCProgress, result: MPCResult | None = None) -> str:
    """Both returns (Gymnasium's: minus the summed stage cost, rounded to 0.1): the learned
    MPC's and the true-dynamics reference's, so far (up to step k) or of the whole episode,
    and their difference, the cost of identifying."""
    learned = -float(np.sum(p.costs))
    ref: ReferenceResult | None = p.reference
    done = result is not None and p.k >= p.steps
    so_far = "" if done else " so far"
    mark = lambda ok: " ✓" if ok else " ✗"  # noqa: E731
    text = f"return{so_far}: learned MPC **{learned:.1f}**{mark(result.success) if done else ''}"
    if ref is None:
        return text + f" · {REFERENCE_LABEL}: computing…" if not done else text + f" · {REFERENCE_LABEL}: not available"
    n = min(p.k, len(ref.costs))
    best = -float(np.sum(ref.costs[:n]))
    return text + f" · {REFERENCE_LABEL} **{best:.1f}**{mark(ref.success) if done else ''} · {gap_markdown(best - learned)}"


def gap_markdown(gap: float) -> str:
    """The reference's return minus the learned one: the cost of identifying, or, when the
    learned MPC did better (iLQR plans locally, it is no optimum), by how much."""
    if gap >= 0:
        return f"cost of identifying **{gap:.1f}**"
    return f"learned MPC ahead by **{-gap:.1f}** (iLQR plans locally: no optimum)"


def mpc_markdown(p: MPCProgress, result: MPCResult | None = None, compute_s: list[float] | None = None) -> str:
    """The counter while the loop runs ("step k / 200"), the outcome once it is done; both
    returns (:func:`returns_markdown`) once the controller acts."""
    running = float(np.sum(p.costs))
    per_step = ""
    if compute_s:
        per_step = f" · compute {1000.0 * float(np.median(compute_s)):.0f} ms/step (median)"
    phase = "excitation" if p.k < p.excitation_steps else "MPC"
    head = f"**step {p.k} / {p.steps}** · t = {p.k * p.dt:.2f} s · {phase} · running cost {running:.1f}{per_step}"
    returns = f"  \n{returns_markdown(p, result)}" if p.k > p.excitation_steps else ""
    if result is None or p.k < p.steps:
        return head + returns
    verdict = "**✓ swung up and held**" if result.success else "**✗ not swung up**"
    return f"{verdict} ({result.success_rule}) · total cost {result.total_cost:.1f}  \n{head}{returns}"
