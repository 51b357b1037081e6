"""The embedding calibration (its file, its measurement, ``vcnode-app calibrate``) and the
pendulum task's ``embedding_shift`` (:mod:`vcnode.mpc.pendulum.embedding_shift`): windows that
end away from upright (cos θ at most ``upright_cos``) are identified from the moved embedding,
held ones and those ending at rest near upright from the encoder's own, and the instances
identified as heavy (``embedding_shift_heavy_gravity``, from the episode's first window, kept
for the episode) by ``embedding_shift_heavy``."""

import json
import shutil

import numpy as np
import pytest

from vcnode.evaluate.embedding_calibration import calibrate_embedding
from vcnode.models.checkpoint import CheckpointError, load_checkpoint
from vcnode.models.embedding_calibration import CALIBRATION, EmbeddingCalibration, read_calibration, write_calibration
from vcnode.models.predictor import Predictor
from vcnode.mpc.pendulum import PendulumSwingUp
from vcnode.mpc.pendulum.embedding_shift import embedding_shift_for
from vcnode.mpc.pendulum.heaviness import identified_gravity_torque
from vcnode.mpc.qp import QPSettings
from vcnode.mpc.sqp import rollout
from vcnode.mpc.tasks import controller_settings, latent_mpc
from vcnode.systems import get_system


def test_a_zero_shift_identifies_as_before_and_a_shift_moves_the_embedding(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    plain = model.identify(xh, uh)
    zero = model.identify(xh, uh, d_shift=np.zeros_like(plain.d_mean))
    np.testing.assert_array_equal(zero.A_d, plain.A_d)
    np.testing.assert_array_equal(zero.B_d, plain.B_d)
    step = np.zeros_like(plain.d_mean)
    step[::2] = model.embedding_calibration.direction * 0.1
    moved = model.identify(xh, uh, d_shift=step)
    np.testing.assert_allclose(moved.d_mean, plain.d_mean + step, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(moved.A_d[1::2], plain.A_d[1::2])  # rows without a shift are untouched
    assert np.abs(moved.A_d[::2] - plain.A_d[::2]).max() > 1e-4
    with pytest.raises(ValueError, match="d_shift must be"):
        model.identify(xh, uh, d_shift=step[:, :3])


def test_the_shift_goes_to_the_windows_that_end_away_from_upright(shipped_predictor):
    model = shipped_predictor
    cal = model.embedding_calibration
    shift = embedding_shift_for(model, 0.25)
    xh = np.zeros((3, 30, 3))
    xh[:, -1, 0] = [1.0, cal.max_cos, -0.5]  # upright, at the threshold, below horizontal
    d = shift(xh)
    assert d.dtype == np.float32 and d.shape == (3, len(cal.held))
    np.testing.assert_array_equal(d[0], 0.0)
    np.testing.assert_allclose(d[1], 0.25 * (cal.held - cal.away), rtol=1e-6)
    np.testing.assert_array_equal(d[1], d[2])
    # the away region's bound given: only the window below it is shifted
    d = embedding_shift_for(model, 0.25, max_cos=0.0)(xh)
    np.testing.assert_array_equal(d[:2], 0.0)
    np.testing.assert_allclose(d[2], 0.25 * (cal.held - cal.away), rtol=1e-6)
    assert embedding_shift_for(model, 0.0) is None


def test_a_window_that_ends_at_rest_near_upright_is_not_shifted(shipped_predictor):
    model = shipped_predictor
    cal = model.embedding_calibration
    xh = np.zeros((4, 30, 3))
    xh[:, -1, 0] = [0.95, 0.95, 0.85, cal.max_cos + 0.01]  # all but the last outside max_cos
    xh[:, -1, 2] = [0.3, -1.0, 0.0, 0.0]  # rad/s
    assert np.all(embedding_shift_for(model, 0.2)(xh)[:3] != 0)  # by default only the angle decides
    d = embedding_shift_for(model, 0.2, rest_speed=0.5, rest_min_cos=0.9)(xh)
    np.testing.assert_array_equal(d[0], 0.0)  # at rest near upright: held
    np.testing.assert_allclose(d[1], 0.2 * cal.direction, rtol=1e-6)  # moving: a swing
    np.testing.assert_allclose(d[2], 0.2 * cal.direction, rtol=1e-6)  # at rest but low (cos 0.85): a swing
    np.testing.assert_array_equal(d[3], 0.0)
    for bad in ({"embedding_shift_rest_speed": -0.1}, {"embedding_shift_rest_cos": 1.5}):
        with pytest.raises(ValueError, match="embedding_shift_rest"):
            controller_settings(bad)


def test_the_controller_plans_swinging_instances_on_the_moved_embedding(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    task = PendulumSwingUp()
    away = xh[:, -1, 0] <= task.upright_cos
    assert away.any()
    # no offset correction or integral, B unscaled: the controller plans on the identification itself
    fixed = dict(offset_steps=0, held_integral_gain=0.0, sqp_starts="shifted", swing_torque_scale=1.0)
    ctrl = latent_mpc(model, settings=fixed)  # the default shift, with its rest exemption and weight gate
    _, info = ctrl.act_batch(xh, uh, obs)
    heavy = ctrl.shaping.weight >= task.embedding_shift_heavy_gravity
    fractions = np.where(heavy, task.embedding_shift_heavy, task.embedding_shift)
    shift = embedding_shift_for(model, task.embedding_shift, task.embedding_shift_rest_speed,
                                task.embedding_shift_rest_cos, max_cos=task.upright_cos)
    moved = model.identify(xh, uh, d_shift=shift(xh, fractions))
    Am, Bm, om = (np.asarray(m, dtype=np.float64) for m in (moved.A_d, moved.B_d, moved.o_d))
    np.testing.assert_allclose(info.z_pred, rollout(Am, Bm, om, z0, info.plan), rtol=1e-9, atol=1e-9)
    assert not np.allclose(rollout(A, B, o, z0, info.plan)[away], info.z_pred[away], atol=1e-3)


def test_instances_identified_as_heavy_are_shifted_by_the_heavy_fraction(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    fixed = dict(offset_steps=0, held_integral_gain=0.0, sqp_starts="shifted", swing_torque_scale=1.0)
    qp = QPSettings(eps_abs=1e-8, eps_rel=1e-8)  # some of these QPs are ill-conditioned: at 1e-6 they end 0.03 N·m apart
    light, heavy = (latent_mpc(model, settings=dict(embedding_shift=s, embedding_shift_heavy_gravity=0.0,
                                                    **fixed), qp=qp).act_batch(xh, uh, obs)[1] for s in (0.2, 0.1))
    # how the gate weighs them: from the window identified with the heavy fraction
    heavy_shift = embedding_shift_for(model, 0.1, 0.5, 0.9, max_cos=PendulumSwingUp().upright_cos)
    first = model.identify(xh, uh, d_shift=heavy_shift(xh))
    weight = identified_gravity_torque(model, first.A_d, first.B_d, first.o_d)
    threshold = float(np.median(weight))
    gated = latent_mpc(model, settings=dict(embedding_shift=0.2, embedding_shift_heavy=0.1,
                                            embedding_shift_heavy_gravity=threshold, **fixed), qp=qp)
    _, info = gated.act_batch(xh, uh, obs)
    np.testing.assert_allclose(gated.shaping.weight, weight, rtol=1e-5)
    is_heavy = weight >= threshold
    assert 0 < is_heavy.sum() < len(is_heavy)
    # (the SQP turns float32 rounding of a differently batched identification into ~1e-3 N·m)
    expected = np.where(is_heavy[:, None, None], heavy.plan, light.plan)
    np.testing.assert_allclose(info.plan, expected, atol=0.02)
    apart = np.abs(light.plan - heavy.plan).max(axis=(1, 2)) > 0.1  # where the two fractions plan differently
    assert (apart & is_heavy).any() and (apart & ~is_heavy).any()
    with pytest.raises(ValueError, match="embedding_shift_heavy"):
        controller_settings({"embedding_shift_heavy_gravity": -1.0})


def test_the_identified_weight_is_kept_for_the_episode(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    ctrl = latent_mpc(model)
    ctrl.act_batch(xh, uh, obs)
    first = ctrl.shaping.weight.copy()
    assert np.all(np.isfinite(first))
    ctrl.act_batch(xh[::-1], uh[::-1], obs[::-1])  # later windows (here other instances') leave it
    np.testing.assert_array_equal(ctrl.shaping.weight, first)
    ctrl.reset(len(A))
    assert ctrl.shaping.weight is None


def test_a_model_without_a_calibration_refuses_the_shift_clearly(tmp_path, shipped_model_dir):
    bare = tmp_path / "bare"
    shutil.copytree(shipped_model_dir, bare)
    (bare / CALIBRATION).unlink()
    model = Predictor(load_checkpoint(bare))
    assert model.embedding_calibration is None
    with pytest.raises(ValueError, match="vcnode-app calibrate"):
        latent_mpc(model, settings=dict(embedding_shift=0.1))
    latent_mpc(model, settings=dict(embedding_shift=0.0))  # off: nothing needed


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON"),
    (json.dumps({"format": "something-else"}), "not an embedding calibration"),
    (json.dumps({"format": "vcnode-embedding-calibration", "held": [0.0] * 3, "away": [0.0] * 16, "max_cos": 0.98}),
     "'held' must be a list of 16"),
    (json.dumps({"format": "vcnode-embedding-calibration", "held": [0.0] * 16, "away": [float("nan")] * 16,
                 "max_cos": 0.98}), "'away' must be a list of 16 finite"),
    (json.dumps({"format": "vcnode-embedding-calibration", "held": [0.0] * 16, "away": [0.0] * 16, "max_cos": 3}),
     "'max_cos' must be"),
])
def test_a_bad_calibration_file_fails_the_checkpoint_load_with_its_reason(tmp_path, shipped_model_dir, content, message):
    bad = tmp_path / "bad"
    shutil.copytree(shipped_model_dir, bad)
    (bad / CALIBRATION).write_text(content)
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(bad)


def test_calibration_round_trips_through_its_file(tmp_path):
    cal = EmbeddingCalibration(np.arange(4, dtype=np.float32) / 3, -np.ones(4, np.float32), 0.9, {"seed": 1})
    write_calibration(tmp_path, cal)
    back = read_calibration(tmp_path, 4)
    np.testing.assert_array_equal(back.held, cal.held)
    np.testing.assert_array_equal(back.away, cal.away)
    assert back.max_cos == 0.9 and back.provenance == {"seed": 1}
    assert read_calibration(tmp_path / "nowhere", 4) is None


@pytest.mark.closed_loop
def test_the_shipped_calibration_is_what_its_recorded_command_measures(shipped_predictor):
    shipped = shipped_predictor.embedding_calibration
    p = shipped.provenance
    assert p["command"].startswith("vcnode-app calibrate --model ")
    again = calibrate_embedding(shipped_predictor, get_system(p["system"]), instances=p["instances"], seed=p["seed"],
                                max_cos=shipped.max_cos)
    np.testing.assert_array_equal(again.held, shipped.held)
    np.testing.assert_array_equal(again.away, shipped.away)
    assert (again.provenance["windows_held"], again.provenance["windows_away"]) == (p["windows_held"], p["windows_away"])
    assert p["windows_held"] > 0 and p["windows_away"] > 0
    # held and swinging windows sit apart: the shift has a direction
    assert np.linalg.norm(shipped.direction) > 1.0


@pytest.mark.cli
def test_calibrate_command_writes_the_file_and_refuses_bad_input(tmp_path, shipped_model_dir):
    from typer.testing import CliRunner

    from app.cli import cli

    target = tmp_path / "model"
    shutil.copytree(shipped_model_dir, target)
    (target / CALIBRATION).unlink()
    done = CliRunner().invoke(cli, ["calibrate", "--model", str(target), "--instances", "6", "--seed", "3"])
    assert done.exit_code == 0, done.output
    cal = Predictor(load_checkpoint(target)).embedding_calibration
    assert cal is not None and cal.provenance["instances"] == 6 and cal.provenance["seed"] == 3
    assert np.all(np.isfinite(cal.held)) and np.all(np.isfinite(cal.away))
    for args, message in ((["--model", str(tmp_path / "missing")], "checkpoint directory not found"),
                          (["--model", str(target), "--system", "cartpole"], "not a pendulum system")):
        done = CliRunner().invoke(cli, ["calibrate", "--instances", "2", *args])
        assert done.exit_code == 2, (args, done.output)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], done.stderr


def test_the_shift_is_a_checked_setting_and_the_calibration_measured_the_same_away_region(shipped_predictor):
    # the calibration's held and away means were measured with the boundary the task shifts by
    assert shipped_predictor.embedding_calibration.max_cos == PendulumSwingUp().upright_cos
    assert controller_settings({"embedding_shift": 0})[1].embedding_shift == 0.0
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="embedding_shift"):
            controller_settings({"embedding_shift": bad})


@pytest.mark.closed_loop
def test_the_explorer_runs_a_calibrated_model_with_the_shift_and_an_uncalibrated_one_without(
        tmp_path, shipped_model_dir, shipped_predictor):
    from app.scenario import MPC_HORIZON, run_mpc
    from vcnode.systems.mujoco_pendulum import MujocoPendulumSim

    bare = tmp_path / "bare"
    shutil.copytree(shipped_model_dir, bare)
    (bare / CALIBRATION).unlink()
    calibrated, uncalibrated = shipped_predictor, Predictor(load_checkpoint(bare))
    params = dict(g=10.0, m=1.3, l=1.2, seed=2, steps=40)  # 30 excitation steps, 10 swinging MPC steps

    def explicit(model, shift):
        return latent_mpc(model, settings=dict(embedding_shift=shift), horizon=MPC_HORIZON)

    default_on = run_mpc(calibrated, MujocoPendulumSim(), **params)
    default_off = run_mpc(uncalibrated, MujocoPendulumSim(), **params)  # no error: the shift is left off
    shifted = run_mpc(calibrated, MujocoPendulumSim(), controller=explicit(calibrated, 0.2), **params)
    unshifted = run_mpc(calibrated, MujocoPendulumSim(), controller=explicit(calibrated, 0.0), **params)
    np.testing.assert_array_equal(default_on.torques, shifted.torques)
    np.testing.assert_array_equal(default_off.torques, unshifted.torques)
    assert np.abs(default_on.torques[30:] - default_off.torques[30:]).max() > 1e-3
