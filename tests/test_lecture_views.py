"""What the lecture explorer draws, checked without a browser: wrapped angles, one colour per
meaning, the zoomed eigenvalue plot, ω "not defined" for a window that is no swing, the stale
swing-up, the presets, and the swing-up streaming step by step from :func:`app.scenario.run_mpc`."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from app import plot_style as S
from app import presets, views
from app.limits import TRAINING_LIMITS
from app.scenario import run_identify, run_mpc


@pytest.fixture(scope="module")
def nominal(shipped_predictor):
    from app.main import make_sim

    return run_identify(shipped_predictor, make_sim("mujoco-pendulum"), 10.0, 1.0, 1.0, seed=0, samples=8)


def _strokes(series: tuple[dict, ...]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for s in series[1:]:
        if s.get("label"):
            out.setdefault(s["label"], set()).add(s["stroke"])
    return out


def test_wrapped_angles_stay_in_range_and_break_where_they_wrap() -> None:
    spin = np.linspace(0.0, 5 * math.pi, 200)  # two and a half turns
    hanging, upright = views.wrap_hanging(spin), views.wrap_upright(spin)
    assert np.nanmax(hanging) < 2 * math.pi and np.nanmin(hanging) >= 0.0
    assert np.nanmax(upright) < math.pi and np.nanmin(upright) >= -math.pi
    assert np.isnan(hanging).sum() == 2 and np.isnan(upright).sum() == 3  # one break per wrap
    assert np.all(np.abs(np.diff(hanging[np.isfinite(hanging)][:50])) < 0.2)
    pieces = views.pieces(np.arange(200.0), hanging, 4)
    assert len(pieces) == 4 and sum(len(x) for x, _ in pieces) == 198 and len(pieces[3][0]) == 0
    assert all(len(x) > 30 for x, _ in pieces[:3])
    assert all(np.all(np.abs(np.diff(y)) < math.pi) for _, y in pieces)


def test_one_colour_per_meaning_across_plots(nominal) -> None:
    _, timeline, _, _, _ = views.timeline_plot(nominal)
    _, theta_dot, _, _, _ = views.theta_dot_plot(nominal)
    progress = views.mpc_progress(_fake_mpc(), 60)
    _, mpc, _, _ = views.mpc_plot(progress, 24)
    t, d, m = _strokes(timeline), _strokes(theta_dot), _strokes(mpc)
    assert t["true"] == d["true"] == m["closed loop (true)"] == {S.CSS["truth"]}
    assert t["predicted"] == d["predicted"] == {S.CSS["prediction"]}
    assert t["window"] == d["window"] == m["excitation"] == {S.CSS["window"]}
    assert m["plan, 24 steps"] == {S.CSS["plan"]}
    # one legend entry for the posterior band, none for its lower edge
    legend = views.timeline_legend(nominal)
    assert legend.count("posterior band") == 1 and "samples max" not in legend and "samples min" not in legend


def test_timeline_is_one_continuous_time_axis(nominal) -> None:
    data, series, bands, scales, axes = views.timeline_plot(nominal)
    x = data[0]
    assert np.all(np.diff(x) >= 0) and x[0] == pytest.approx(-1.5) and x[-1] == pytest.approx(1.5)
    assert scales["y"]["range"][0] < 0 < 2 * math.pi < scales["y"]["range"][1]
    theta = np.concatenate([np.asarray(c)[np.isfinite(c)] for c, s in zip(data[1:], series[1:])
                            if s.get("label") in ("window", "true", "predicted", "")])
    assert np.all((theta >= -0.5) & (theta <= 2 * math.pi + 0.5))
    assert axes[1]["label"] == "θ (rad)" and views.torque_strip(nominal)[3][1]["label"] == "N·m"


def test_eigenvalues_zoomed_near_one_with_the_pairs_labelled(nominal) -> None:
    data, series, scales, _ = views.eigen_plot(nominal)
    lo, hi = scales["x"]["range"]
    ref = np.exp(1j * nominal.true_frequency * nominal.dt)
    assert lo < ref.real < 1.0 < hi and hi - lo < 0.8  # zoomed: far less than the unit disc
    assert scales["y"]["range"][1] - scales["y"]["range"][0] == pytest.approx(hi - lo)  # equal units
    legend = views.eigen_legend(nominal)
    assert f"ω = {nominal.identified_frequency:.2f} rad/s" in legend and f"ω₀ = {nominal.true_frequency:.2f}" in legend


def test_omega_not_defined_when_the_window_is_no_swing(nominal) -> None:
    assert views.window_oscillates(nominal) and "identified ω = **" in views.frequency_markdown(nominal)
    spin = np.stack([np.linspace(0.5, 0.5 + 3 * math.pi, 30), np.full(30, 6.0)], axis=1)
    spinning = replace(nominal, window_state=spin, state0=np.array([0.5 + 3.1 * math.pi, 6.0]))
    assert not views.window_oscillates(spinning)
    assert "not defined" in views.frequency_markdown(spinning)


def test_stale_swing_up_is_grey_and_says_what_it_ran_with() -> None:
    progress = views.mpc_progress(_fake_mpc(), 200)
    _, fresh, _, _ = views.mpc_plot(progress, 24)
    _, stale, _, _ = views.mpc_plot(progress, 24, stale=True)
    assert S.CSS["stale"] not in {s["stroke"] for s in fresh[1:]}
    assert {s["stroke"] for s in stale[1:] if s["label"] != "now"} == {S.CSS["stale"]}
    assert views.ran_with(10.0, 1.0, 1.0, 3) == "g = 10.0 m/s², m = 1.00 kg, l = 1.00 m, seed 3"
    text = views.mpc_markdown(views.mpc_progress(_fake_mpc(), 57))
    assert "step 57 / 200" in text and "swung up" not in text


def test_presets() -> None:
    presets.check_presets()
    assert {"nominal", "heavy", "short & fast", "Moon-ish", "unknown planet"} <= set(presets.NAMES)
    assert sum(not p.in_training_range for p in presets.PRESETS) == 2
    a, b, c = presets.preset("unknown planet", 1), presets.preset("unknown planet", 1), presets.preset("unknown planet", 2)
    assert (a.g, a.m, a.l) == (b.g, b.m, b.l) != (c.g, c.m, c.l)  # seeded draws
    for draw in range(20):
        p = presets.unknown_planet(draw)
        assert all(TRAINING_LIMITS[n][0] <= getattr(p, n) <= TRAINING_LIMITS[n][1] for n in ("g", "m", "l"))
    with pytest.raises(ValueError, match="unknown preset"):
        presets.preset("Mars")


@pytest.mark.closed_loop
def test_run_mpc_streams_every_step(shipped_predictor) -> None:
    from app.main import make_sim

    seen = []
    result = run_mpc(shipped_predictor, make_sim("mujoco-pendulum"), 10.0, 1.0, 1.0, steps=45, on_progress=seen.append)
    assert [p.k for p in seen] == list(range(1, 46))
    last = seen[-1]
    np.testing.assert_allclose(last.states, result.states, atol=1e-9)
    np.testing.assert_allclose(last.torques, result.torques, atol=1e-9)
    np.testing.assert_allclose(last.costs, result.costs, atol=1e-9)
    assert all(p.plan_theta is None for p in seen[:30])  # the excitation has no plan
    assert all(p.plan_theta is not None and p.plan_theta.shape == (25,) for p in seen[30:])
    np.testing.assert_allclose(seen[40].plan_theta, result.plans_theta[40], atol=1e-5)
    assert all(np.isfinite(p.solve_s) for p in seen[30:]) and seen[-1].elapsed_s > seen[0].elapsed_s


def _fake_mpc():
    """An MPCResult of 200 steps whose θ spins once and settles upright (no model needed)."""
    from app.scenario import MPCResult

    T, H = 200, 24
    theta = np.concatenate([np.full(30, math.pi), np.linspace(math.pi, 4 * math.pi, 60), np.full(T + 1 - 90, 4 * math.pi)])
    states = np.stack([theta, np.gradient(theta) / 0.05], axis=1)
    plans = np.full((T, H + 1), np.nan)
    plans[30:] = theta[30:T, None] + np.linspace(0, 0.1, H + 1)[None]
    torques = np.full((T, H, 1), np.nan)
    torques[30:] = 0.5
    p = views.placeholder_identify()
    return MPCResult(g=p.g, m=p.m, l=p.l, seed=0, dt=0.05, horizon=H, excitation_steps=30, states=states,
                     obs=np.zeros((T + 1, 3)), torques=np.full((T, 1), 0.5), costs=np.ones(T), plans_theta=plans,
                     plans_torque=torques, solve_times=np.full(T, 0.02), used_safe_action=np.zeros(T, bool),
                     success=True, success_rule="strict", in_distribution=p.in_distribution)


def _fake_reference(T: int = 200):
    """A ReferenceResult that swings up along a different path and costs less than _fake_mpc."""
    from app.scenario import ReferenceResult

    theta = np.concatenate([np.full(30, math.pi), np.linspace(math.pi, 0.0, 40), np.zeros(T + 1 - 70)])
    return ReferenceResult(g=10.0, m=1.0, l=1.0, seed=0, dt=0.05, excitation="pump", excitation_steps=30,
                           states=np.stack([theta, np.gradient(theta) / 0.05], axis=1),
                           torques=np.full((T, 1), -0.25), costs=np.full(T, 0.5), success=True)


def test_reference_is_drawn_beside_the_learned_swing_up_up_to_the_same_step() -> None:
    result = replace(_fake_mpc(), reference=_fake_reference())
    k = 60
    progress = views.mpc_progress(result, k)
    data, series, _, _ = views.mpc_plot(progress, 24)
    cols = [c for c, s in zip(data[1:], series[1:]) if s["stroke"] == S.CSS["reference"]]
    assert [s["label"] for s in series[1:] if s["stroke"] == S.CSS["reference"]][0] == views.REFERENCE_LABEL
    x = data[0]
    drawn = np.concatenate([x[np.isfinite(c)] for c in cols])
    values = np.concatenate([np.asarray(c)[np.isfinite(c)] for c in cols])
    # from the end of the excitation (t = 1.5 s) to step k, the reference's own θ wrapped to [-π, π)
    assert drawn.min() == pytest.approx(30 * 0.05) and drawn.max() == pytest.approx(k * 0.05)
    expected = views.wrap_upright(result.reference.states[30:k + 1, 0])
    np.testing.assert_allclose(np.sort(values), np.sort(expected[np.isfinite(expected)]))
    # without a reference nothing is drawn in its colour; the torque and cost plots carry it too
    _, plain, _, _ = views.mpc_plot(views.mpc_progress(_fake_mpc(), k), 24)
    plain_data = views.mpc_plot(views.mpc_progress(_fake_mpc(), k), 24)[0]
    assert all(not np.any(np.isfinite(c)) for c, s in zip(plain_data[1:], plain[1:]) if s["stroke"] == S.CSS["reference"])
    tdata, tseries, _, _ = views.mpc_torque_plot(progress, 24)
    ref_u = [c for c, s in zip(tdata[1:], tseries[1:]) if s["stroke"] == S.CSS["reference"]][0]
    assert np.isfinite(ref_u).sum() == k - 30 and np.nanmax(ref_u) == pytest.approx(-0.25)
    cdata = views.cost_plot(progress, 24)[0]
    assert cdata[3][-1] == pytest.approx(0.5 * k)


def test_both_returns_and_the_cost_of_identifying_are_shown() -> None:
    result = replace(_fake_mpc(), reference=_fake_reference())
    done = views.mpc_progress(result, 200)
    text = views.mpc_markdown(done, result)
    # learned: cost 1 per step -> return -200; reference: 0.5 per step -> -100; gap 100
    assert "learned MPC **-200.0** ✓" in text and f"{views.REFERENCE_LABEL} **-100.0** ✓" in text
    assert "cost of identifying **100.0**" in text
    running = views.mpc_markdown(views.mpc_progress(result, 80))
    assert "return so far: learned MPC **-80.0**" in running and f"{views.REFERENCE_LABEL} **-40.0**" in running
    better = replace(_fake_mpc(), reference=replace(_fake_reference(), costs=np.full(200, 2.0)))
    assert "learned MPC ahead by **200.0**" in views.mpc_markdown(views.mpc_progress(better, 200), better)
    waiting = views.mpc_markdown(views.mpc_progress(_fake_mpc(), 80))
    assert f"{views.REFERENCE_LABEL}: computing…" in waiting


def test_step_through_stages() -> None:
    from app import walkthrough

    assert [s.name for s in walkthrough.STAGES] == ["Excite", "Identify", "Predict", "Control"]
    assert walkthrough.clamp(-3) == 0 and walkthrough.clamp(9) == len(walkthrough.STAGES) - 1
    text = walkthrough.stage_markdown(1)
    assert text.startswith("**2 / 4 · Identify**") and "λ*" in text
    assert len({s.action for s in walkthrough.STAGES}) == len(walkthrough.STAGES)


def test_theta_ticks_are_multiples_of_pi(nominal) -> None:
    y = views.timeline_plot(nominal)[4][1]
    assert y["splits"] == pytest.approx([0.0, math.pi / 2, math.pi, 1.5 * math.pi, 2 * math.pi])
    assert y["values"] == ["0", "π/2", "π", "3π/2", "2π"]
    m = views.mpc_plot(views.empty_progress(), 24)[3][1]
    assert m["splits"] == pytest.approx([-math.pi, -math.pi / 2, 0.0, math.pi / 2, math.pi]) and "−π" in m["values"]
    assert "splits" not in views.torque_strip(nominal)[3][1]  # torques keep their numbers
