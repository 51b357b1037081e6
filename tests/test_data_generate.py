"""Dataset generation: the u/x convention on the real simulator, Gymnasium agreement,
determinism to the byte, atomic writes and clear errors for foreign or damaged files."""

import os
import zipfile

import gymnasium as gym
import numpy as np
import pytest

from vcnode.data import generate as gen
from vcnode.data.generate import DatasetError, GenerateConfig, generate_dataset, load_dataset, save_dataset
from vcnode.systems import get_system


def test_shapes_and_convention():
    cfg = GenerateConfig("pendulum", episodes=2500, steps=40, seed=9, actions="mixed", chunk_episodes=1000)
    ds = generate_dataset(cfg)
    assert ds.x.shape == (2500, 40, 3) and ds.u.shape == (2500, 40, 1) and ds.state.shape == (2500, 40, 2)
    assert ds.params.shape == (2500, 3) and ds.param_names == ("g", "m", "l") and ds.dt == 0.05
    assert ds.config["actions"] == "mixed" and ds.config["seed"] == 9
    pend = get_system("pendulum")
    # u[:, t] applied at x[:, t] produces x[:, t+1], across chunk boundaries too
    for t in (0, 17, 38):
        nxt = pend.step(ds.state[:, t], ds.u[:, t], ds.params)
        assert np.array_equal(ds.state[:, t + 1], nxt)
        assert np.array_equal(ds.x[:, t + 1], pend.observe(nxt))
    assert len({p.tobytes() for p in ds.params}) == 2500  # every episode its own instance
    assert np.all(np.abs(ds.x[:, 0, 2]) <= 1.0)  # gym start: θ̇ ~ U(-1, 1)


def test_matches_gymnasium_pendulum():
    ds = generate_dataset(GenerateConfig("pendulum", episodes=3, steps=150, seed=1))
    for e in range(3):
        env = gym.make("Pendulum-v1", g=float(ds.params[e, 0]), max_episode_steps=1000)
        env.reset(seed=0)
        env.unwrapped.m, env.unwrapped.l = float(ds.params[e, 1]), float(ds.params[e, 2])
        env.unwrapped.state = ds.state[e, 0].copy()
        for t in range(149):
            obs, *_ = env.step(ds.u[e, t].astype(np.float32))
            assert np.allclose(obs, ds.x[e, t + 1], atol=1e-4)
        env.close()


def test_same_seed_same_bytes(tmp_path):
    for system in ("pendulum", "spiral"):
        cfg = GenerateConfig(system, episodes=30, steps=70, seed=5)
        a, b = tmp_path / f"{system}-a.npz", tmp_path / f"{system}-b.npz"
        save_dataset(generate_dataset(cfg), a)
        save_dataset(generate_dataset(cfg), b)
        assert a.read_bytes() == b.read_bytes()
        c = tmp_path / f"{system}-c.npz"
        save_dataset(generate_dataset(GenerateConfig(system, episodes=30, steps=70, seed=6)), c)
        assert a.read_bytes() != c.read_bytes()
        back = load_dataset(a)
        assert back.system == system and back.seed == 5 and back.config["episodes"] == 30
        assert np.array_equal(back.x, generate_dataset(cfg).x)
        with np.load(a, allow_pickle=False) as z:  # a plain .npz for anyone
            assert set(z.files) >= {"x", "u", "state", "params", "param_names", "dt", "system", "seed", "config"}


def test_nominal_start_modes_and_bad_configs():
    ds = generate_dataset(GenerateConfig("pendulum", episodes=4, steps=5, start="down", randomize=False))
    assert np.all(ds.params == [10.0, 1.0, 1.0]) and np.allclose(ds.state[:, 0], [np.pi, 0.0])
    for bad, msg in ((dict(system="nope"), "unknown system"), (dict(episodes=0), "episodes"),
                     (dict(steps=-1), "steps"), (dict(actions="sine"), "action kind"),
                     (dict(start="sideways"), "start mode"), (dict(seed=-3), "seed")):
        kw = dict(system="pendulum", episodes=2, steps=3) | bad
        with pytest.raises(DatasetError, match=msg):
            generate_dataset(GenerateConfig(**kw))


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    ds = generate_dataset(GenerateConfig("pendulum", episodes=3, steps=5))
    out = tmp_path / "d.npz"

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(gen.np.lib.format, "write_array", boom)
    with pytest.raises(DatasetError, match="No space left"):
        save_dataset(ds, out)
    assert os.listdir(tmp_path) == []
    with pytest.raises(DatasetError, match="does not exist"):
        save_dataset(ds, tmp_path / "missing" / "d.npz")


def test_load_rejects_foreign_and_corrupt_files(tmp_path):
    good = tmp_path / "good.npz"
    save_dataset(generate_dataset(GenerateConfig("pendulum", episodes=3, steps=5)), good)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.arange(3))
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(os.urandom(500))
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:-200])
    objects = tmp_path / "objects.npz"
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    np.savez(objects, **(arrays | {"x": np.array([None, 1], dtype=object)}))
    wrong = tmp_path / "wrong.npz"
    np.savez(wrong, **(arrays | {"params": np.zeros((4, 3))}))
    cases = {foreign: "missing", garbage: "not a readable", truncated: "not a readable",
             objects: "not a readable", wrong: "params", tmp_path / "absent.npz": "does not exist"}
    for path, msg in cases.items():
        with pytest.raises(DatasetError, match=msg):
            load_dataset(path)
    assert zipfile.is_zipfile(good)


@pytest.mark.parametrize("name", ["pendulum", "mujoco-pendulum", "cartpole", "spiral"])
def test_every_registered_system_generates(name):
    system = get_system(name)
    ds = generate_dataset(GenerateConfig(name, episodes=4, steps=20, seed=2, actions="mixed"))
    assert ds.x.shape == (4, 20, system.obs_dim) and ds.u.shape == (4, 20, system.action_dim)
    assert ds.state.shape == (4, 20, system.state_dim) and ds.params.shape == (4, len(system.param_names))
    assert np.all(ds.u >= system.action_low) and np.all(ds.u <= system.action_high)
    for t in (0, 10):
        nxt = system.step(ds.state[:, t], ds.u[:, t], ds.params)
        assert np.allclose(ds.state[:, t + 1], nxt, atol=1e-12)
        assert np.allclose(ds.x[:, t + 1], system.observe(nxt), atol=1e-12)
