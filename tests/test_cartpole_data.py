"""Cart-pole training data: the ``random`` start set, the ``track`` feedback that keeps the cart
on the track, the ``balance`` feedback that keeps the pole up with forces that still identify
it, and the stored forces being the ones the simulator received."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcnode.data.generate import DatasetError, GenerateConfig, generate_dataset
from vcnode.systems import get_system
from vcnode.systems.cartpole import CartPole

REPO = Path(__file__).resolve().parents[1]


def test_random_start_covers_the_whole_circle_within_its_ranges():
    state = CartPole().initial_state(np.random.default_rng(0), 4000, "random")
    lo, hi = state.min(axis=0), state.max(axis=0)
    assert np.all(lo >= [-1, -1, -np.pi, -2]) and np.all(hi <= [1, 1, np.pi, 2])
    assert hi[2] - lo[2] > 6.2 and (np.abs(state[:, 2]) < 0.3).mean() > 0.05  # upright starts too
    with pytest.raises(ValueError, match="random"):
        CartPole().initial_state(np.random.default_rng(0), 1, "sideways")


def test_track_feedback_keeps_the_cart_on_the_track_where_the_excitation_alone_does_not():
    common = dict(system="cartpole", episodes=300, steps=300, seed=4, actions="mixed", start="swingup")
    free = generate_dataset(GenerateConfig(**common))
    held = generate_dataset(GenerateConfig(**common, feedback="track"))
    assert (np.abs(free.x[..., 0]).max(axis=1) > 2.4).mean() > 0.4
    assert (np.abs(held.x[..., 0]).max(axis=1) > 2.4).mean() < 0.01
    assert np.abs(held.u).max() <= 10.0 and (np.abs(held.u) > 9.99).mean() > 0.01  # still saturating at times
    # the pole still swings widely: the data is not a cart held still
    assert np.percentile(np.abs(held.x[..., 4]), 99) > 5.0


def test_balance_feedback_keeps_the_pole_up_with_forces_that_are_not_a_state_feedback():
    common = dict(system="cartpole", episodes=200, steps=300, seed=5, actions="mixed", start="gym")
    free = generate_dataset(GenerateConfig(**common, feedback="track"))
    held = generate_dataset(GenerateConfig(**common, feedback="balance"))
    up = lambda ds: (ds.x[..., 2] >= np.cos(0.5)).all(axis=1).mean()  # noqa: E731
    assert up(free) < 0.05 and up(held) > 0.95
    assert (np.abs(held.x[..., 0]) > 2.4).mean() == 0.0
    # the force is far from a function of the state: regressed on it, a large share is left over
    S = np.concatenate([held.state[:, :-1].reshape(-1, 4), np.ones((200 * 299, 1))], axis=1)
    u = held.u[:, :-1].reshape(-1)
    rest = u - S @ np.linalg.lstsq(S, u, rcond=None)[0]
    assert rest.std() > 0.3 * u.std()
    # and the gain is the nominal LQR's, which the evaluation's excitation also uses
    from vcnode.mpc.cartpole.excitation import CartPoleExcitation
    from vcnode.systems.cartpole import nominal_upright_gain

    np.testing.assert_allclose(nominal_upright_gain(), CartPoleExcitation(1).K[0], rtol=1e-6)


@pytest.mark.parametrize("system", ["cartpole", "mujoco-cartpole"])
def test_stored_forces_are_the_applied_ones(system):
    ds = generate_dataset(GenerateConfig(system=system, episodes=6, steps=60, seed=2, actions="perlin",
                                         start="random", feedback="track"))
    sim = get_system(system)
    s = ds.state[:, 0]
    for t in range(ds.n_steps - 1):
        s = sim.step(s, ds.u[:, t], ds.params)
        np.testing.assert_allclose(s, ds.state[:, t + 1], atol=1e-9)
    # and the force is the excitation minus a pull back to the centre: it opposes the offset on average
    x, u = ds.x[..., 0].ravel(), ds.u[..., 0].ravel()
    assert np.corrcoef(x, u)[0, 1] < 0


def test_feedback_without_one_keeps_the_dataset_bit_for_bit():
    a = generate_dataset(GenerateConfig(system="cartpole", episodes=5, steps=20, seed=9))
    b = generate_dataset(GenerateConfig(system="cartpole", episodes=5, steps=20, seed=9, feedback="none"))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)


def test_unknown_feedback_is_one_error_line_and_writes_nothing(tmp_path):
    with pytest.raises(DatasetError, match="feedback 'bogus'.*none, track, balance"):
        generate_dataset(GenerateConfig(system="cartpole", episodes=2, steps=5, feedback="bogus"))
    with pytest.raises(DatasetError, match="choose from none$"):
        generate_dataset(GenerateConfig(system="pendulum", episodes=2, steps=5, feedback="track"))
    out = tmp_path / "d.npz"
    r = subprocess.run([sys.executable, "-m", "app.cli", "generate", "cartpole", "--episodes", "2", "--steps", "5",
                        "--feedback", "bogus", "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and not out.exists()
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: --feedback:"), r.stderr


def test_the_recorded_command_regenerates_the_file(tmp_path):
    from vcnode.data.generate import load_dataset
    from vcnode.train.loop import generate_command

    first = tmp_path / "a.npz"
    r = subprocess.run([sys.executable, "-m", "app.cli", "generate", "cartpole", "--episodes", "4", "--steps", "40",
                        "--seed", "6", "--start", "random", "--feedback", "track", "--out", str(first)], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    ds = load_dataset(first)
    again = tmp_path / "b.npz"
    command = generate_command(dict(path=str(again), config=ds.config))
    assert "--feedback track" in command
    r = subprocess.run([sys.executable, "-m", "app.cli", *command.split()[1:]], cwd=REPO, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert first.read_bytes() == again.read_bytes()
