"""On-policy collection: the learned MPC's episodes, saved as a dataset that replays exactly on
the true simulator, reproducible from its seed, with exploration noise that changes them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcnode.data.generate import DatasetError, load_dataset
from vcnode.mpc.collect import CollectConfig, collect_dataset
from vcnode.systems import get_system
from vcnode.train.loop import generate_command

REPO = Path(__file__).resolve().parents[1]
MODEL = str(REPO / "assets" / "models" / "mujoco-pendulum-vcnodeti")


def small(**kw) -> CollectConfig:
    base = dict(model=MODEL, episodes=6, steps=60, seed=5, chunk=3, workers=1)
    base.update(kw)
    return CollectConfig(**base)


@pytest.fixture(scope="module")
def collected():
    return collect_dataset(small(), progress=False)


def test_episodes_replay_on_the_true_system(collected):
    ds = collected
    assert ds.x.shape == (6, 60, 3) and ds.u.shape == (6, 60, 1) and ds.state.shape == (6, 60, 2)
    assert np.all(np.abs(ds.u) <= 2.0) and np.all(ds.u[:, -1] == 0.0)
    system = get_system("mujoco-pendulum")
    state = ds.state[:, 0]
    for t in range(59):
        state = system.step(state, ds.u[:, t], ds.params)
        np.testing.assert_allclose(state, ds.state[:, t + 1], atol=1e-9)
    np.testing.assert_allclose(ds.x, system.observe(ds.state.reshape(-1, 2)).reshape(6, 60, 3), atol=1e-12)
    # parameters from the training distribution, starts from both sets
    assert np.all((ds.params >= 0.4 * np.array([10.0, 1.0, 1.0])) & (ds.params <= 1.6 * np.array([10.0, 1.0, 1.0])))
    assert ds.config["kind"] == "mpc-collect" and "vcnode-app collect" in ds.config["command"]
    # a model card trained on it names this command, not a generate call
    assert generate_command(dict(path="x.npz", config=ds.config)) == ds.config["command"]


def test_same_seed_same_arrays_and_noise_changes_the_controls(collected):
    again = collect_dataset(small(), progress=False)
    np.testing.assert_array_equal(again.u, collected.u)
    np.testing.assert_array_equal(again.x, collected.x)
    quiet = collect_dataset(small(noise_low=0.0, noise_high=0.0), progress=False)
    loud = collect_dataset(small(noise_low=1.0, noise_high=1.0), progress=False)
    # same instances and excitation; only the controlled steps differ
    np.testing.assert_array_equal(quiet.params, loud.params)
    np.testing.assert_array_equal(quiet.u[:, :30], loud.u[:, :30])
    assert np.abs(quiet.u[:, 30:-1] - loud.u[:, 30:-1]).mean() > 0.1


def test_heavy_instances_only_when_asked():
    from vcnode.mpc.collect import sample_heavy_params

    system = get_system("mujoco-pendulum")
    heavy = sample_heavy_params(system, 400, np.random.default_rng(0), 6.0)
    torque = heavy.prod(axis=1) / 2
    assert heavy.shape == (400, 3) and torque.min() >= 6.0
    # still the training distribution's support, and not a single repeated instance
    assert np.all((heavy >= 0.4 * system.nominal) & (heavy <= 1.6 * system.nominal))
    assert len(np.unique(heavy[:, 0])) == 400
    ds = collect_dataset(small(episodes=3, chunk=3, min_gravity_torque=6.0), progress=False)
    assert (ds.params.prod(axis=1) / 2).min() >= 6.0
    assert "--min-gravity-torque 6" in ds.config["command"]
    with pytest.raises(DatasetError, match="min_gravity_torque"):
        collect_dataset(small(min_gravity_torque=30.0), progress=False)


def test_uniform_parameters_when_asked():
    from vcnode.mpc.collect import sample_heavy_params

    system = get_system("mujoco-pendulum")
    normal = sample_heavy_params(system, 2000, np.random.default_rng(0), 4.0)
    uniform = sample_heavy_params(system, 2000, np.random.default_rng(0), 4.0, "uniform")
    assert (uniform.prod(axis=1) / 2).min() >= 4.0
    # the uniform spread reaches the short and long pendulums far more often
    short = lambda p: np.mean(p[:, 2] < 0.6 * system.nominal[2])
    assert short(uniform) > 2 * short(normal)
    ds = collect_dataset(small(episodes=3, chunk=3, params="uniform"), progress=False)
    assert "--params uniform" in ds.config["command"] and ds.config["params"] == "uniform"
    with pytest.raises(DatasetError, match="unknown parameter distribution"):
        collect_dataset(small(params="wide"), progress=False)


def test_controller_settings_are_recorded_and_change_the_episodes(collected):
    # the file records the full controller config, so it stays reproducible when defaults change
    assert collected.config["controller"]["sqp_iterations"] >= 1 and "--mpc" not in collected.config["command"]
    one = collect_dataset(small(mpc={"sqp_iterations": 1, "terminal_doublings": 2}), progress=False)
    assert one.config["controller"]["sqp_iterations"] == 1 and one.config["controller"]["terminal_doublings"] == 2
    assert "--mpc sqp_iterations=1 --mpc terminal_doublings=2" in one.config["command"]
    np.testing.assert_array_equal(one.params, collected.params)
    if collected.config["controller"]["sqp_iterations"] != 1:
        assert np.abs(one.u[:, 30:-1] - collected.u[:, 30:-1]).max() > 1e-3
    for bad, needle in (({"sqp": 2}, "unknown MPC setting"), ({"sqp_iterations": "two"}, "must be int"),
                        ({"cost_mode": "magic"}, "cost_mode"), ({"horizon": 10}, "set by the command")):
        with pytest.raises(DatasetError, match=needle):
            collect_dataset(small(mpc=bad), progress=False)


def test_bad_settings_are_refused():
    for kw, needle in ((dict(start="sideways"), "unknown start"), (dict(noise_low=2.0, noise_high=1.0), "noise_low"),
                       (dict(steps=20), "excitation"), (dict(system="cartpole"), "pendulum")):
        with pytest.raises(DatasetError, match=needle):
            collect_dataset(small(**kw), progress=False)


def test_cli_writes_a_loadable_file_and_fails_cleanly(tmp_path):
    out = tmp_path / "c.npz"
    cmd = [sys.executable, "-m", "app.cli", "collect", "--model", MODEL, "--episodes", "2", "--steps", "40",
           "--workers", "1", "--no-progress", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert load_dataset(out).x.shape == (2, 40, 3)
    bad = subprocess.run([*cmd[:-1], str(tmp_path / "d.npz"), "--noise", "x"], capture_output=True, text=True, cwd=REPO)
    assert bad.returncode == 2 and "--noise" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "d.npz").exists()
    for bad, needle in (("sqp_iterations", "NAME=VALUE"), ("nonsense=1", "unknown MPC setting")):
        r = subprocess.run([*cmd[:-1], str(tmp_path / "e.npz"), "--mpc", bad], capture_output=True, text=True, cwd=REPO)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "e.npz").exists()


def test_ilqr_policy_gives_expert_swing_ups_without_a_model():
    # the true-dynamics reference drives the episodes: no checkpoint is read, the file replays on
    # the true system like any other, records the iLQR settings, and its noise-free episodes swing
    # a nominal-range pendulum up (which random torques never do)
    cfg = CollectConfig(policy="ilqr", episodes=4, steps=160, seed=3, chunk=4, workers=1, start="down",
                        noise_low=0.0, noise_high=0.0)
    ds = collect_dataset(cfg, progress=False)
    system = get_system("mujoco-pendulum")
    state = ds.state[:, 0]
    for t in range(159):
        state = system.step(state, ds.u[:, t], ds.params)
    np.testing.assert_allclose(state, ds.state[:, -1], atol=1e-9)
    assert ds.config["controller"]["kind"] == "ilqr" and ds.config["controller"]["horizon"] == 24
    assert ds.config["model_weights_sha256"] is None
    assert "--policy ilqr" in ds.config["command"] and "--model" not in ds.config["command"]
    light = ds.params.prod(axis=1) / 2 < 6.0  # the README's light pendulums
    assert light.any()
    cos_end = ds.x[:, -20:, 0]
    assert np.all(cos_end[light] > 0.95), cos_end[light].min(axis=1)
    for kw, needle in ((dict(policy="ilqr", mpc={"sqp_iterations": 1}), "iLQR"),
                       (dict(policy="mpc", model=""), "needs a model"), (dict(policy="oracle"), "unknown policy")):
        with pytest.raises(DatasetError, match=needle):
            collect_dataset(CollectConfig(**{**dict(episodes=2, steps=40, workers=1), **kw}), progress=False)
