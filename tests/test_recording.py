"""Rerun recordings: a real run logged, read back with RrdReader, checked against its own arrays.

The identify-and-predict run is the real scenario (MuJoCo pendulum, a real VCNODE-TI model
saved with ``save_checkpoint`` and loaded through ``Predictor``; its weights are untrained,
which does not matter for what is checked here: that the file holds exactly the run's values).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import torch
from rerun.chunk import RrdReader

from vcnode.data.normalize import MinMaxNormalizer
from vcnode.models.checkpoint import load_checkpoint, save_checkpoint
from vcnode.models.config import VCNODETIConfig
from vcnode.models.predictor import Predictor
from vcnode.models.vcnodeti import VCNODETI
from vcnode.recording import layout as L
from vcnode.recording import log as rlog
from vcnode.recording.session import RecordingError, close_recording, open_recording
from vcnode.recording.viewer import private_env, rerun_binary
from app.scenario import run_identify, run_mpc
from vcnode.systems.mujoco_pendulum import MujocoPendulumSim

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
PARAMS = {"g": 8.5, "m": 1.3, "l": 0.8}


# -- fixtures ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    model = VCNODETI(VCNODETIConfig(obs_dim=3, action_dim=1, latent_dim=6, embed_dim=4, hidden=32,
                                    hidden_layers=2, lstm_hidden=8, delta_init_scale=0.2))
    norm = {"x": MinMaxNormalizer([-1.0, -1.0, -8.0], [1.0, 1.0, 8.0]), "u": MinMaxNormalizer.from_bounds([-2.0], [2.0])}
    directory = tmp_path_factory.mktemp("ckpt") / "model"
    save_checkpoint(directory, model, norm, {"command": "test_recording", "seed": 0}, system="mujoco-pendulum")
    return directory


@pytest.fixture(scope="module")
def identify_result(checkpoint):
    predictor = Predictor(load_checkpoint(checkpoint))
    return run_identify(predictor, MujocoPendulumSim(), seed=3, solver="exact", samples=4, **PARAMS)


@pytest.fixture(scope="module")
def mpc_result(checkpoint):
    """A real (short) closed loop: 30 excitation steps, then 6 steps of the latent MPC."""
    predictor = Predictor(load_checkpoint(checkpoint))
    return run_mpc(predictor, MujocoPendulumSim(), seed=3, steps=36, **PARAMS)


def _store(path: Path):
    return RrdReader(path).stream().collect()


def _column(store, path: str, component: str, timeline: str | None):
    """(steps or None, values) of one component column of one entity."""
    df = store.reader(index=timeline, contents=path).to_pandas()
    name = f"{path}:{component}"
    assert name in df.columns, f"{name} missing; columns: {list(df.columns)}"
    df = df[df[name].notna()]
    steps = None if timeline is None else df[timeline].to_numpy().astype(np.int64)
    return steps, list(df[name])


def _series(store, path: str, timeline: str = L.STEP):
    steps, values = _column(store, path, "Scalars:scalars", timeline)
    return steps, np.array([v[0] for v in values])


def _entities(store) -> set[str]:
    return {line.split()[0] for line in store.summary().splitlines() if line.startswith("/")}


# -- the identify run ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def recorded(tmp_path_factory, identify_result, mpc_result, checkpoint):
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    result = identify_result
    card = load_checkpoint(checkpoint).card
    rec = open_recording(path, "vcnode-test", {**PARAMS, "seed": 3, "card": card}, recording_id="run-a")
    rlog.log_identify_run(rec, result)
    rlog.log_mpc_run(rec, mpc_result)
    close_recording(rec)
    close_recording(rec)  # idempotent
    return path


def test_the_file_holds_every_entity_of_the_layout_on_its_timeline(recorded):
    path = recorded
    store = _store(path)
    entities = _entities(store)
    expected = {
        L.RUN_INFO, L.RUN_PARAMS, L.WORLD, L.PENDULUM_TRUE, L.rod(L.PENDULUM_TRUE), L.PENDULUM_PREDICTED,
        L.rod(L.PENDULUM_PREDICTED), L.MPC_PENDULUM, L.rod(L.MPC_PENDULUM), L.MPC_PLAN_3D,
        L.series(L.THETA, L.WINDOW_ROLE), L.series(L.THETA, L.TRUTH_ROLE), L.series(L.THETA, L.MEAN_ROLE),
        L.sample_series(L.THETA, 0), L.sample_series(L.THETA, 3), L.series(L.THETA_DOT, L.WINDOW_ROLE),
        L.series(L.TORQUE, L.WINDOW_ROLE), L.series(L.TORQUE, L.FUTURE_ROLE), L.IDENTIFY_PARAMS,
        L.IDENTIFY_TIMINGS, L.UNIT_CIRCLE, L.EIG_IDENTIFIED, L.EIG_SAMPLES, L.EIG_REFERENCE, L.MPC_THETA,
        L.MPC_THETA_DOT, L.MPC_TORQUE, L.MPC_COST, L.MPC_COST_TOTAL, L.MPC_PLAN_THETA, L.MPC_PLAN_TORQUE,
        L.MPC_SUMMARY,
    }
    assert expected <= entities, sorted(expected - entities)
    assert L.sample_series(L.THETA, 4) not in entities  # exactly K = 4 samples
    # only our two timelines: log_tick / log_time are off
    timelines = set(store.reader(index=L.STEP).to_pandas().columns) & {"log_tick", "log_time"}
    assert not timelines
    assert RrdReader(path).blueprints(), "the default blueprint is stored in the file"
    (entry,) = RrdReader(path).recordings()
    assert (entry.application_id, entry.recording_id) == ("vcnode-test", "run-a")


def test_window_truth_and_prediction_equal_the_runs_arrays(recorded, identify_result):
    path = recorded
    store, r = _store(path), identify_result
    steps, theta = _series(store, L.series(L.THETA, L.WINDOW_ROLE))
    np.testing.assert_array_equal(steps, np.arange(30))
    np.testing.assert_allclose(theta, r.window_state[:, 0])
    _, theta_dot = _series(store, L.series(L.THETA_DOT, L.WINDOW_ROLE))
    np.testing.assert_allclose(theta_dot, r.window_state[:, 1])
    steps, torque = _series(store, L.series(L.TORQUE, L.WINDOW_ROLE))
    np.testing.assert_allclose(torque, r.window_u[:, 0])
    steps, future = _series(store, L.series(L.TORQUE, L.FUTURE_ROLE))
    np.testing.assert_array_equal(steps, np.arange(30, 60))
    np.testing.assert_allclose(future, r.u_future[:, 0])
    # truth: x0 at step 30, then the state after each future control
    steps, truth = _series(store, L.series(L.THETA, L.TRUTH_ROLE))
    np.testing.assert_array_equal(steps, np.arange(30, 61))
    np.testing.assert_allclose(truth, np.concatenate([[r.state0[0]], r.truth_state[:, 0]]))
    # prediction: the mean's angle equals the run's own continuous θ, and its cos/sin
    steps, mean = _series(store, L.series(L.THETA, L.MEAN_ROLE))
    np.testing.assert_array_equal(steps, np.arange(31, 61))
    np.testing.assert_allclose(mean, r.pred_theta, atol=1e-9)
    wrapped = np.arctan2(r.pred_mean[:, 1], r.pred_mean[:, 0])  # (cos, sin) need not be unit-norm
    np.testing.assert_allclose(np.angle(np.exp(1j * (mean - wrapped))), 0.0, atol=1e-9)
    _, mean_dot = _series(store, L.series(L.THETA_DOT, L.MEAN_ROLE))
    np.testing.assert_allclose(mean_dot, r.pred_mean[:, 2])
    for k in range(r.samples):
        _, sample = _series(store, L.sample_series(L.THETA, k))
        np.testing.assert_allclose(sample, r.pred_theta_samples[k], atol=1e-9)
        _, sample_dot = _series(store, L.sample_series(L.THETA_DOT, k))
        np.testing.assert_allclose(sample_dot, r.pred_samples[k, :, 2])


def test_pendulum_poses_and_rod_follow_the_true_angle(recorded, identify_result):
    path = recorded
    store, r = _store(path), identify_result
    steps, quats = _column(store, L.PENDULUM_TRUE, "Transform3D:quaternion", L.STEP)
    np.testing.assert_array_equal(steps, np.arange(61))
    true_theta = np.concatenate([r.window_state[:, 0], [r.state0[0]], r.truth_state[:, 0]])
    quats = np.array([q[0] for q in quats], dtype=np.float64)
    # a rotation by θ about +y sends the rod (+z) to (sin θ, 0, cos θ): the MuJoCo rod's direction
    angle = 2 * np.arctan2(quats[:, 1], quats[:, 3])
    np.testing.assert_allclose(np.sin(angle), np.sin(true_theta), atol=1e-6)
    np.testing.assert_allclose(np.cos(angle), np.cos(true_theta), atol=1e-6)
    np.testing.assert_allclose(quats[:, [0, 2]], 0.0)
    sim = MujocoPendulumSim(params=(r.g, r.m, r.l))
    sim.reset(r.truth_state[7])
    tip = sim.pose().tip
    np.testing.assert_allclose(rlog.rod_tip(angle[38], r.l), tip, atol=1e-5)
    _, lengths = _column(store, L.rod(L.PENDULUM_TRUE), "Capsules3D:lengths", L.STEP)
    assert float(lengths[0][0]) == pytest.approx(r.l)
    steps, _ = _column(store, L.PENDULUM_PREDICTED, "Transform3D:quaternion", L.STEP)
    np.testing.assert_array_equal(steps, np.arange(30, 61))


def test_eigenvalues_parameters_and_frequencies_are_the_runs(recorded, identify_result):
    path = recorded
    store, r = _store(path), identify_result
    _, points = _column(store, L.EIG_IDENTIFIED, "Points2D:positions", L.STEP)
    points = np.array([list(p) for p in points[0]], dtype=np.float64)
    np.testing.assert_allclose(points[:, 0] + 1j * points[:, 1], r.eigenvalues, atol=1e-6)
    _, cloud = _column(store, L.EIG_SAMPLES, "Points2D:positions", L.STEP)
    cloud = np.array([list(p) for p in cloud[0]], dtype=np.float64)
    np.testing.assert_allclose(cloud[:, 0] + 1j * cloud[:, 1], r.eigenvalue_samples.ravel(), atol=1e-6)
    _, reference = _column(store, L.EIG_REFERENCE, "Points2D:positions", L.STEP)
    reference = np.array([list(p) for p in reference[0]], dtype=np.float64)
    np.testing.assert_allclose(np.angle(reference[:, 0] + 1j * reference[:, 1]),
                               [r.true_frequency * r.dt, -r.true_frequency * r.dt], atol=1e-6)
    _, circle = _column(store, L.UNIT_CIRCLE, "LineStrips2D:strips", None)
    circle = np.array([list(p) for p in circle[0][0]], dtype=np.float64)
    np.testing.assert_allclose(np.hypot(circle[:, 0], circle[:, 1]), 1.0, atol=1e-6)
    df = store.reader(index=L.STEP, contents=L.IDENTIFY_PARAMS).to_pandas()
    row = df.iloc[0]
    assert row[f"{L.IDENTIFY_PARAMS}:g"][0] == pytest.approx(r.g)
    assert row[f"{L.IDENTIFY_PARAMS}:l"][0] == pytest.approx(r.l)
    assert row[f"{L.IDENTIFY_PARAMS}:omega_true"][0] == pytest.approx(np.sqrt(1.5 * r.g / r.l))
    omega = row[f"{L.IDENTIFY_PARAMS}:omega_identified"][0]
    assert (np.isnan(omega) if r.identified_frequency is None else omega == pytest.approx(r.identified_frequency))
    static = store.reader(index=None).to_pandas().iloc[0]
    assert [static[f"{L.RUN_PARAMS}:{k}"][0] for k in ("g", "m", "l")] == pytest.approx([8.5, 1.3, 0.8])
    card_text = static[f"{L.RUN_INFO}:TextDocument:text"][0]
    assert "test_recording" in card_text and "model card" in card_text
    timings = store.reader(index=L.STEP, contents=L.IDENTIFY_TIMINGS).to_pandas().iloc[0]
    assert timings[f"{L.IDENTIFY_TIMINGS}:total_ms"][0] == pytest.approx(r.timings["total"])


def test_closed_loop_plans_and_cost_are_logged_per_step(recorded, mpc_result):
    path, r = recorded, mpc_result
    store = _store(path)
    steps, theta = _series(store, L.MPC_THETA, L.MPC_STEP)
    np.testing.assert_array_equal(steps, np.arange(37))
    np.testing.assert_allclose(theta, r.states[:, 0])
    _, theta_dot = _series(store, L.MPC_THETA_DOT, L.MPC_STEP)
    np.testing.assert_allclose(theta_dot, r.states[:, 1])
    _, torque = _series(store, L.MPC_TORQUE, L.MPC_STEP)
    np.testing.assert_allclose(torque, r.torques[:, 0])
    _, cost = _series(store, L.MPC_COST, L.MPC_STEP)
    np.testing.assert_allclose(cost, r.costs)
    _, total = _series(store, L.MPC_COST_TOTAL, L.MPC_STEP)
    np.testing.assert_allclose(total, r.running_cost)
    # the same plots on ``step``, the timeline the viewer opens on, so the MPC tab is not empty
    for path, expected in ((L.MPC_THETA, r.states[:, 0]), (L.MPC_TORQUE, r.torques[:, 0]), (L.MPC_COST, r.costs)):
        on_step, values = _series(store, path, L.STEP)
        np.testing.assert_array_equal(on_step, np.arange(len(expected)))
        np.testing.assert_allclose(values, expected)
    # a plan at every controlled step (none during the 30 excitation steps)
    steps, strips = _column(store, L.MPC_PLAN_THETA, "LineStrips3D:strips", L.MPC_STEP)
    np.testing.assert_array_equal(steps, np.arange(r.excitation_steps, 36))
    horizon = r.horizon
    for step, strip in zip(steps, strips):
        points = np.array([list(p) for p in strip[0]], dtype=np.float64)
        shift = points[0, 2] - r.plans_theta[step, 0]  # z = θ (float32) + 2πk, starting in [-π, π)
        assert -np.pi <= points[0, 2] < np.pi and abs(shift / (2 * np.pi) - round(shift / (2 * np.pi))) < 1e-6
        np.testing.assert_allclose(points[:, 2], r.plans_theta[step] + shift, atol=1e-5)
        np.testing.assert_allclose(points[:, 0], np.arange(horizon + 1))  # x = steps ahead
    _, torque_plans = _column(store, L.MPC_PLAN_TORQUE, "LineStrips3D:strips", L.MPC_STEP)
    points = np.array([list(p) for p in torque_plans[-1][0]], dtype=np.float64)
    np.testing.assert_allclose(points[:, 2], r.plans_torque[35, :, 0], atol=1e-5)
    _, tips = _column(store, L.MPC_PLAN_3D, "LineStrips3D:strips", L.MPC_STEP)
    tip = np.array([list(p) for p in tips[2][0]], dtype=np.float64)
    np.testing.assert_allclose(tip, rlog.rod_tip(r.plans_theta[r.excitation_steps + 2], r.l), atol=1e-5)
    steps, quats = _column(store, L.MPC_PENDULUM, "Transform3D:quaternion", L.MPC_STEP)
    np.testing.assert_array_equal(steps, np.arange(37))
    summary = store.reader(index=L.MPC_STEP, contents=L.MPC_SUMMARY).to_pandas().iloc[0]
    assert summary[f"{L.MPC_SUMMARY}:total_cost"][0] == pytest.approx(r.total_cost)
    assert summary[f"{L.MPC_SUMMARY}:success"][0] == r.success
    assert summary[f"{L.MPC_SUMMARY}:steps"][0] == 36
    assert summary[f"{L.MPC_SUMMARY}:success_rule"][0] == r.success_rule


def test_rerun_rrd_verify_accepts_the_file_without_any_analytics(recorded, tmp_path):
    path = recorded
    env = private_env(tmp_path / "home")
    done = subprocess.run([str(rerun_binary()), "rrd", "verify", str(path)], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "verified without error" in done.stdout + done.stderr
    assert "Welcome to Rerun" not in done.stdout + done.stderr  # no first-run analytics opt-in
    events = tmp_path / "home" / "data" / "rerun" / "analytics"
    assert not events.exists() or not any(events.iterdir()), "the CLI queued an analytics event"


# -- sessions side by side -------------------------------------------------------------------
def test_two_streams_side_by_side_write_separate_files(tmp_path):
    paths = [tmp_path / "a.rrd", tmp_path / "b.rrd"]
    recs = [open_recording(p, "vcnode-test", {"g": g, "m": 1.0, "l": 1.0}) for p, g in zip(paths, (9.0, 11.0))]
    sim = MujocoPendulumSim()
    trajectories = []
    for offset in (0.0, 1.0):  # two real trajectories, logged interleaved from two threads
        sim.reset((np.pi - 0.5 - offset, 0.0))
        trajectories.append(np.array([sim.step(0.5) for _ in range(30)]))

    def log(rec, states):
        for t in range(0, 30, 10):
            rlog.log_window(rec, states[t:t + 10, 0], states[t:t + 10, 1], np.full(10, 0.5), t0=t)

    threads = [threading.Thread(target=log, args=(rec, states)) for rec, states in zip(recs, trajectories)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for rec in recs:
        close_recording(rec)
    ids = set()
    for path, rec, states, g in zip(paths, recs, trajectories, (9.0, 11.0)):
        (entry,) = RrdReader(path).recordings()
        assert entry.recording_id == rec.get_recording_id()
        ids.add(entry.recording_id)
        store = _store(path)
        steps, theta = _series(store, L.series(L.THETA, L.WINDOW_ROLE))
        np.testing.assert_array_equal(steps, np.arange(30))
        np.testing.assert_allclose(theta, states[:, 0])
        static = store.reader(index=None).to_pandas().iloc[0]
        assert static[f"{L.RUN_PARAMS}:g"][0] == g
    assert len(ids) == 2


# -- bad input -------------------------------------------------------------------------------
def test_open_recording_rejects_bad_input_and_keeps_existing_files(tmp_path):
    existing = tmp_path / "keep.rrd"
    existing.write_bytes(b"precious")
    with pytest.raises(RecordingError, match=r"\.rrd file"):
        open_recording(tmp_path / "run.txt", "vcnode", PARAMS)
    with pytest.raises(RecordingError, match="does not exist"):
        open_recording(tmp_path / "missing" / "run.rrd", "vcnode", PARAMS)
    (tmp_path / "dir.rrd").mkdir()
    with pytest.raises(RecordingError, match="is a folder"):
        open_recording(tmp_path / "dir.rrd", "vcnode", PARAMS)
    for bad in ({"g": 9.0, "m": 1.0}, {"g": float("nan"), "m": 1.0, "l": 1.0}, {"g": "9", "m": 1.0, "l": 1.0}):
        with pytest.raises(RecordingError, match="finite number"):
            open_recording(existing, "vcnode", bad)
    assert existing.read_bytes() == b"precious"
    rec = rr.RecordingStream("vcnode-test")
    with pytest.raises(ValueError, match=r"\(N,\)|shape"):
        rlog.log_window(rec, np.zeros(30), np.zeros(29), np.zeros(30))
    with pytest.raises(ValueError, match="observations"):
        rlog.log_prediction(rec, 0.0, np.zeros((30, 2)))


# -- the CLI ---------------------------------------------------------------------------------
def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


def test_record_cli_writes_the_same_run_as_the_library(tmp_path, checkpoint, mpc_result):
    out = tmp_path / "cli.rrd"
    done = _cli("record", "--g", "8.5", "--m", "1.3", "--l", "0.8", "--seed", "3", "--samples", "4",
                "--mpc", "--mpc-steps", "36", "--model", str(checkpoint), "--out", str(out), cwd=REPO)
    assert done.returncode == 0, done.stderr
    assert f"wrote {out}" in done.stdout and "+ MPC" in done.stdout
    result = run_identify(Predictor(load_checkpoint(checkpoint)), MujocoPendulumSim(), seed=3, samples=4, **PARAMS)
    store = _store(out)
    _, theta = _series(store, L.series(L.THETA, L.WINDOW_ROLE))
    np.testing.assert_allclose(theta, result.window_state[:, 0])
    _, mean = _series(store, L.series(L.THETA, L.MEAN_ROLE))
    np.testing.assert_allclose(mean, result.pred_theta, atol=1e-6)
    steps, images = _column(store, L.CAMERA_IMAGE, "EncodedImage:blob", L.STEP)
    np.testing.assert_array_equal(steps, np.arange(61))  # one MuJoCo camera image per true state
    assert bytes(np.asarray(images[0][0], dtype=np.uint8)[:2]) == b"\xff\xd8"  # JPEG
    static = store.reader(index=None).to_pandas().iloc[0]
    assert "vcnode-app record" in static[f"{L.RUN_INFO}:TextDocument:text"][0]
    _, theta = _series(store, L.MPC_THETA, L.MPC_STEP)  # the CLI's closed loop is the library's
    np.testing.assert_allclose(theta, mpc_result.states[:, 0])


def test_record_cli_bad_input_prints_one_error_and_writes_nothing(tmp_path, checkpoint):
    from typer.testing import CliRunner

    from app.cli import cli

    out = tmp_path / "run.rrd"
    out.write_bytes(b"old")
    cases = [
        (["--out", str(tmp_path / "run.txt")], ".rrd file"),
        (["--out", str(tmp_path / "nope" / "run.rrd")], "does not exist"),
        (["--g", "-3", "--out", str(out)], "parameter g"),
        (["--l", "nan", "--out", str(out)], "parameter l"),
        (["--model", str(tmp_path / "no-model"), "--out", str(out)], "cannot load the model"),
        (["--solver", "magic", "--model", str(checkpoint), "--out", str(out)], "unknown solver"),
        (["--mpc", "--excitation-steps", "31", "--model", str(checkpoint), "--out", str(out)], "--excitation-steps"),
        (["--system", "cartpole", "--excitation-steps", "5", "--out", str(out)], "--excitation-steps"),
    ]
    for args, message in cases:
        done = CliRunner().invoke(cli, ["record", "--no-camera", *args])
        assert done.exit_code == 2, (args, done.output)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], done.stderr
        assert done.exception is None or isinstance(done.exception, SystemExit)
    assert out.read_bytes() == b"old"


def test_record_cli_acts_after_the_excitation_steps_it_is_given(tmp_path, checkpoint):
    out = tmp_path / "k5.rrd"
    done = _cli("record", "--g", "8.5", "--m", "1.3", "--l", "0.8", "--seed", "3", "--samples", "0", "--no-camera",
                "--mpc", "--mpc-steps", "36", "--excitation-steps", "5", "--model", str(checkpoint), "--out", str(out),
                cwd=REPO)
    assert done.returncode == 0, done.stderr
    expected = run_mpc(Predictor(load_checkpoint(checkpoint)), MujocoPendulumSim(), seed=3, steps=36,
                       excitation_steps=5, **PARAMS)
    assert expected.excitation_steps == 5 and np.isfinite(expected.plans_torque[5:]).all() and np.isnan(expected.plans_torque[:5]).all()
    _, theta = _series(_store(out), L.MPC_THETA, L.MPC_STEP)  # the CLI's closed loop is the library's, from step 5
    np.testing.assert_allclose(theta, expected.states[:, 0])


def test_a_session_recording_places_runs_side_by_side(tmp_path, identify_result, mpc_result):
    from vcnode.recording.session import SessionRecording

    path = tmp_path / "session.rrd"
    with SessionRecording(path, "vcnode-test", PARAMS) as session:
        starts = [session.log_identify(identify_result), session.log_identify(identify_result)]
        mpc_starts = [session.log_mpc(mpc_result), session.log_mpc(mpc_result)]
    assert session.log_identify(identify_result) is None  # after close: ignored, no error
    session.close()
    assert starts == [0, 100] and mpc_starts == [0, 100]
    store = _store(path)
    steps, theta = _series(store, L.series(L.THETA, L.WINDOW_ROLE))
    np.testing.assert_array_equal(steps, np.r_[0:30, 100:130])
    np.testing.assert_allclose(theta, np.tile(identify_result.window_state[:, 0], 2))
    steps, _ = _series(store, L.series(L.THETA, L.MEAN_ROLE))
    np.testing.assert_array_equal(steps, np.r_[31:61, 131:161])
    steps, cost = _series(store, L.MPC_COST, L.MPC_STEP)
    np.testing.assert_array_equal(steps, np.r_[0:36, 100:136])
    np.testing.assert_allclose(cost, np.tile(mpc_result.costs, 2))
    steps, _ = _column(store, L.EIG_IDENTIFIED, "Points2D:positions", L.STEP)
    np.testing.assert_array_equal(steps, [0, 100])
