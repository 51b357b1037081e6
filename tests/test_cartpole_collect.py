"""Expert cart-pole data: the true-dynamics energy + LQR reference with exploration noise swings
the poles up, the file is reproducible from its seed and records its command, and bad input is
one error line that writes nothing."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcnode.data.generate import DatasetError
from vcnode.mpc.cartpole.collect import CartPoleCollectConfig, collect_cartpole
from vcnode.mpc.cartpole.success import score_episodes
from vcnode.systems.cartpole import CartPole

REPO = Path(__file__).resolve().parents[1]


def test_noisy_expert_swings_up_and_the_data_visits_upright_slowly():
    cfg = CartPoleCollectConfig(system="cartpole", episodes=40, steps=300, seed=3, start="swingup", noise_high=6.0)
    ds = collect_cartpole(cfg)
    assert ds.x.shape == (40, 300, 5) and ds.u.shape == (40, 300, 1) and ds.state.shape == (40, 300, 4)
    # the stored forces are the applied ones
    s = CartPole().step(ds.state[:, 10], ds.u[:, 10], ds.params)
    np.testing.assert_allclose(s, ds.state[:, 11], atol=1e-12)
    theta = np.arctan2(ds.x[..., 3], ds.x[..., 2])
    assert ((np.abs(theta) < 0.3) & (np.abs(ds.x[..., 4]) < 1)).mean() > 0.2  # caught and held, not only swinging
    assert np.abs(theta[:, 0]).min() > 3.0  # from hanging down
    assert score_episodes(ds.state, ds.u[:, :-1]).inside.mean() > 0.9
    again = collect_cartpole(cfg)
    np.testing.assert_array_equal(ds.x, again.x)
    assert ds.config["kind"] == "expert-collect" and "--policy energy_lqr" in ds.config["command"]


def test_bad_settings_raise_and_the_cli_writes_nothing(tmp_path):
    with pytest.raises(DatasetError, match="start"):
        collect_cartpole(CartPoleCollectConfig(system="cartpole", start="down"))
    with pytest.raises(DatasetError, match="noise"):
        collect_cartpole(CartPoleCollectConfig(system="cartpole", noise_low=2.0, noise_high=1.0))
    out = tmp_path / "e.npz"
    r = subprocess.run([sys.executable, "-m", "app.cli", "collect", "--system", "cartpole", "--policy", "mpc",
                        "--episodes", "2", "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and not out.exists() and len(lines) == 1 and lines[0].startswith("error: --policy"), r.stderr
