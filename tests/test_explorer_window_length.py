"""The explorer's window length (issue 40, item 3) below the server: the posterior-width helpers,
the identification from the last N of the window's 30 steps, the plots that show which steps were
read, the swing-up's width at every step and its Rerun entities.

Real model (the shipped default, trained at N = 30 only, whose posterior does widen for short
windows; ``-anyk``, whose posterior width is not calibrated, is exercised for running only), the
real MuJoCo simulator and the real latent MPC.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from app import views
from app.scenario import run_identify, run_mpc
from vcnode.models.posterior_width import eigenvalue_spread, growing_window_widths, posterior_width, window_width

ANYK = Path(__file__).resolve().parents[1] / "assets" / "models" / "mujoco-pendulum-vcnodeti-anyk"


@pytest.fixture(scope="module")
def sim():
    from vcnode.systems.mujoco_pendulum import MujocoPendulumSim

    return MujocoPendulumSim()


@pytest.fixture(scope="module")
def anyk():
    from vcnode.models.predictor import Predictor

    return Predictor.load(ANYK)


# -- vcnode.models.posterior_width -------------------------------------------------------------
def test_width_and_spread_on_arrays_whose_answer_is_known() -> None:
    assert posterior_width(np.array([[0.1, 0.3], [1.0, 2.0]])).tolist() == pytest.approx([0.2, 1.5])
    assert np.isnan(posterior_width(np.zeros((2, 0)))).all()  # no embedding: no width, and no warning
    mean = np.array([0.9 + 0.1j, 0.9 - 0.1j, 0.5])
    assert eigenvalue_spread(np.tile(mean, (4, 1)), mean) == 0.0  # draws equal to the mean
    # every draw 0.01 from its nearest mean eigenvalue, whatever its order
    draws = np.array([[0.5 + 0.01j, 0.9 - 0.11j, 0.91 + 0.1j]])
    assert eigenvalue_spread(draws, mean) == pytest.approx(0.01)
    assert math.isnan(eigenvalue_spread(np.zeros((0, 3), dtype=complex), mean))


def test_growing_window_widths_match_one_identification_per_step(shipped_predictor, sim) -> None:
    r = run_identify(shipped_predictor, sim, 10.0, 1.0, 1.0, seed=1, samples=0)
    obs = np.concatenate([r.window_obs, r.x0[None], r.truth_obs])  # 61 states
    u = np.concatenate([r.window_u, r.u_future])  # 60 torques
    width, window = growing_window_widths(shipped_predictor, obs, u)
    assert width.shape == window.shape == (60,)
    assert math.isnan(width[0]) and window[0] == 0 and window.tolist()[1:31] == list(range(1, 31))
    assert set(window[30:].tolist()) == {30}
    for t in (1, 7, 30, 31, 59):  # the batched full windows and the growing ones, each as identified alone
        lo = max(0, t - 30)
        assert width[t] == pytest.approx(window_width(shipped_predictor, obs[lo:t], u[lo:t]), rel=1e-4)
    assert math.isnan(window_width(shipped_predictor, obs[:0], u[:0]))
    with pytest.raises(ValueError, match="60 states"):
        growing_window_widths(shipped_predictor, obs[:10], u)


# -- the identification ----------------------------------------------------------------------
def test_a_short_window_reads_the_last_steps_and_widens_the_posterior(shipped_predictor, sim) -> None:
    full = run_identify(shipped_predictor, sim, 10.0, 1.0, 1.0, seed=2, samples=16)
    short = run_identify(shipped_predictor, sim, 10.0, 1.0, 1.0, seed=2, samples=16, window_length=2)
    assert full.window_length == 30 and short.window_length == 2
    # the experiment is the same: the same 30 simulated steps and the same truth
    np.testing.assert_array_equal(full.window_obs, short.window_obs)
    np.testing.assert_array_equal(full.truth_state, short.truth_state)
    # ... and the model read only its last two pairs
    ident = shipped_predictor.identify(full.window_obs[None, -2:], full.window_u[None, -2:])
    np.testing.assert_allclose(short.d_std, ident.d_std[0], rtol=1e-6)
    np.testing.assert_allclose(short.eigenvalues, ident.eigenvalues[0], rtol=1e-5, atol=1e-6)
    assert not np.allclose(short.pred_mean, full.pred_mean)
    # the default model (trained on 30-step windows) is far less sure from 2 steps
    assert short.posterior_width > 3 * full.posterior_width, (short.posterior_width, full.posterior_width)
    assert short.eigenvalue_spread > 3 * full.eigenvalue_spread, (short.eigenvalue_spread, full.eigenvalue_spread)
    spread = np.abs(short.eigenvalue_samples - short.eigenvalues[None]).mean()
    assert spread > np.abs(full.eigenvalue_samples - full.eigenvalues[None]).mean()
    text = views.posterior_markdown(short)
    assert "last **2 of 30**" in text and f"**{short.posterior_width:.3f}**" in text


@pytest.mark.parametrize("bad", [0, 31, -3, 2.5, True, "5"])
def test_a_window_length_outside_one_to_thirty_is_refused(shipped_predictor, sim, bad) -> None:
    with pytest.raises(ValueError, match="window_length"):
        run_identify(shipped_predictor, sim, 10.0, 1.0, 1.0, window_length=bad)


def test_the_any_length_model_identifies_from_every_length(anyk, sim) -> None:
    results = {n: run_identify(anyk, sim, 10.0, 1.0, 1.0, seed=3, samples=4, window_length=n) for n in (1, 2, 15, 30)}
    for n, r in results.items():
        assert r.window_length == n and np.isfinite(r.posterior_width) and np.all(np.isfinite(r.pred_mean))
        assert r.d_std.shape == (anyk.loaded.config["model_config"]["embed_dim"],)
    preds = [r.pred_mean for r in results.values()]
    assert all(not np.allclose(a, b) for i, a in enumerate(preds) for b in preds[i + 1:])


# -- the plots show which steps were read ---------------------------------------------------------
def test_the_window_plots_grey_the_steps_the_model_did_not_read(shipped_predictor, sim) -> None:
    r = run_identify(shipped_predictor, sim, 10.0, 1.0, 1.0, seed=0, samples=0, window_length=10)
    full = run_identify(shipped_predictor, sim, 10.0, 1.0, 1.0, seed=0, samples=0)

    def times(result, label: str, plot=views.timeline_plot) -> np.ndarray:
        data, series = plot(result)[:2]
        cols = [i for i, s in enumerate(series) if s.get("label") == label]
        assert len(cols) == 1, (label, [s.get("label") for s in series])
        first = cols[0]
        same = [first] + [i for i in range(first + 1, len(series)) if series[i].get("label") == ""
                          and series[i].get("stroke") == series[first]["stroke"] and i < first + 3]
        x = data[0]
        return np.unique(np.concatenate([x[np.isfinite(np.asarray(data[i], dtype=float))] for i in same]))

    dt = r.dt
    read, unread = times(r, "window"), times(r, "window, not read")
    assert read.min() == pytest.approx(-10 * dt) and read.max() == pytest.approx(0.0)  # 10 steps and x0
    assert unread.min() == pytest.approx(-30 * dt) and unread.max() == pytest.approx(-10 * dt)  # they meet
    assert len(times(full, "window, not read")) == 0 and times(full, "window").min() == pytest.approx(-30 * dt)
    series = views.timeline_plot(r)[1]
    assert next(s for s in series if s["label"] == "window, not read")["stroke"] != \
        next(s for s in series if s["label"] == "window")["stroke"]
    torque_read = times(r, "u in the window", views.torque_strip)
    assert torque_read.min() == pytest.approx(-10 * dt) and torque_read.max() == pytest.approx(-dt)
    assert "last 10 of 30" in views.timeline_legend(r) and "not read" not in views.timeline_legend(full)


# -- the swing-up -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def swing_up(shipped_predictor, sim):
    from app.scenario import MPCProgress

    streamed: list[MPCProgress] = []
    result = run_mpc(shipped_predictor, sim, 10.0, 1.0, 1.0, seed=0, steps=70, on_progress=streamed.append)
    return result, streamed


def test_the_swing_up_records_one_width_per_step_from_its_growing_window(swing_up, shipped_predictor) -> None:
    r, streamed = swing_up
    T = len(r.torques)
    assert r.posterior_width.shape == r.posterior_window.shape == (T,) == (70,)
    assert math.isnan(r.posterior_width[0]) and np.all(np.isfinite(r.posterior_width[1:]))
    assert r.posterior_window.tolist() == [min(t, 30) for t in range(T)]
    # the widths are those of the windows the controller was handed (none kept by the gate here)
    width, window = growing_window_widths(shipped_predictor, r.obs, r.torques)
    np.testing.assert_array_equal(window, r.posterior_window)
    np.testing.assert_allclose(r.posterior_width[1:], width[1:], rtol=1e-4)
    # the posterior tightens while the window grows: from one step it is many times wider
    assert r.posterior_width[1] > 5 * np.max(r.posterior_width[30:]), r.posterior_width[[1, 30]]
    assert np.median(r.posterior_width[1:6]) > np.median(r.posterior_width[10:20]) > np.median(r.posterior_width[30:])
    # streamed step by step: after step k, the first k widths
    assert [len(p.posterior_width) for p in streamed] == list(range(1, T + 1))
    np.testing.assert_array_equal(streamed[40].posterior_width, r.posterior_width[:41])
    # the panel's plot of it, and of a replay at step 12
    # (uPlot takes no NaN: step 0, with no width yet, is left out; the axis holds the largest width)
    data, series, scales, axes = views.posterior_width_plot(views.mpc_progress(r, 12), [0.0, 5.0])
    np.testing.assert_allclose(data[0], np.arange(1, 12) * r.dt)
    np.testing.assert_allclose(data[1], r.posterior_width[1:12])
    assert data[2].tolist() == list(range(1, 12)) and axes[1]["label"] == "σ(d)"
    assert all(np.all(np.isfinite(column)) for column in data)
    assert np.max(data[1]) < scales["y"]["range"][1] < 1.2 * np.max(data[1]) and scales["y"]["range"][0] == 0.0


def test_a_kept_model_keeps_its_width(shipped_predictor) -> None:
    from types import SimpleNamespace

    from app.scenario.posterior_track import PosteriorTrack

    class Gate:  # keeps its model from the second call on, as the persistent-excitation gate does
        name, needs_history = "gate", True

        def __init__(self) -> None:
            self.calls = 0

        def reset(self, n=None) -> None:
            self.calls = 0

        def act_batch(self, xh, uh, obs):
            self.calls += 1
            return np.zeros((1, 1)), SimpleNamespace(reused_model=np.array([self.calls > 1]))

    rng = np.random.default_rng(0)
    theta = rng.uniform(-3, 3, 40)
    obs = np.stack([np.cos(theta), np.sin(theta), rng.uniform(-2, 2, 40)], axis=1)
    u = rng.uniform(-2, 2, (40, 1))
    assert not hasattr(PosteriorTrack(Gate(), shipped_predictor), "min_history")
    gate = Gate()
    gate.min_history = 1  # what the closed loop reads to start controlling early: passed through
    track = PosteriorTrack(gate, shipped_predictor)
    assert track.min_history == 1
    track.reset(1)
    track.fill(0, obs, u)
    track.t = 5
    track.act_batch(obs[None, :5], u[None, :5], obs[None, 5])
    track.t = 35
    track.act_batch(obs[None, 5:35], u[None, 5:35], obs[None, 35])  # kept: the width of step 5's window
    width, window = track.arrays(36)
    assert window[5] == 5 and window[35] == 5 and width[35] == width[5]
    assert width[5] == pytest.approx(window_width(shipped_predictor, obs[:5], u[:5]))
    assert math.isnan(width[0]) and math.isnan(width[1]) and window[1] == 0  # never seen: none


def test_the_recording_holds_the_width_of_every_step(swing_up, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from vcnode.recording import layout as L
    from vcnode.recording import log as rlog
    from vcnode.recording.session import close_recording, open_recording

    r, _ = swing_up
    path = tmp_path / "swing.rrd"
    rec = open_recording(path, "vcnode-test", {"g": 10.0, "m": 1.0, "l": 1.0}, timeline=L.MPC_STEP)
    rlog.log_mpc_run(rec, r, m0=300)
    close_recording(rec)
    store = RrdReader(str(path)).stream().collect()
    for entity, want in ((L.MPC_POSTERIOR_WIDTH, r.posterior_width), (L.MPC_POSTERIOR_WINDOW, r.posterior_window)):
        df = store.reader(index=L.MPC_STEP, contents=entity).to_pandas()
        column = f"{entity}:Scalars:scalars"
        df = df[df[column].notna()]
        assert df[L.MPC_STEP].astype(int).tolist() == list(range(300, 370))
        np.testing.assert_allclose([v[0] for v in df[column]], want, equal_nan=True)
    from vcnode.recording.blueprint import build_blueprint

    assert L.MPC_POSTERIOR_WIDTH.startswith(L.MPC_PLOTS + "/")
    mpc_tab = build_blueprint(L.MPC_STEP).root_container.contents[1].contents[2]
    assert any("posterior width" in (v.name or "") for v in mpc_tab.contents)
