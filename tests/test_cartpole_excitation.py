"""The cart-pole's first 30 steps: the nominal LQR keeps CartPole-v1's starts up while the noise
makes the window informative; from hanging down the sign-only pump adds energy. No instance
parameter is used (the same forces for any instance in the same state)."""

import numpy as np
import pytest

from vcnode.data.randomize import sample_params
from vcnode.mpc.cartpole.dynamics import pole_energy
from vcnode.mpc.cartpole.excitation import CartPoleExcitation
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.cartpole.success import BALANCE_ANGLE
from vcnode.mpc.cartpole.task import swingup_cost
from vcnode.systems.cartpole import CartPole

N, STEPS = 400, 30


class Hold:
    """A controller that pushes nothing, so an episode of ``STEPS + 1`` shows the excitation alone."""

    name, needs_history = "hold", True

    def reset(self, n=None):
        pass

    def act_batch(self, xh, uh, obs):
        return np.zeros((len(obs), 1)), {}


def excite(start: str, seed: int = 0):
    system = CartPole()
    params = sample_params(system, N, np.random.default_rng(seed))
    state0 = system.initial_state(np.random.default_rng(seed + 1), N, start)
    ep = run_batch(system, params, state0, Hold(), steps=STEPS, excitation=CartPoleExcitation(N, STEPS, seed=seed),
                   history=STEPS, cost=swingup_cost)
    return ep, params


def test_balance_starts_stay_up_and_inside_while_the_window_fills():
    ep, _ = excite("gym")
    theta = np.angle(np.exp(1j * ep.state[:, :, 2]))
    assert np.all(np.abs(theta) < BALANCE_ANGLE) and np.all(np.abs(ep.state[:, :, 0]) < 2.4)
    assert np.all(np.abs(ep.u) <= 10.0)
    assert np.median(ep.u.std(axis=1)) > 0.5  # the window moves: not a pole held still


def test_from_hanging_down_the_pump_adds_energy_to_every_instance():
    ep, params = excite("swingup")
    e0, e1 = pole_energy(ep.state[:, 0], params), pole_energy(ep.state[:, -1], params)
    assert np.all(e1 > e0 + 0.01) and np.median(e1 - e0) > 0.1, (np.min(e1 - e0), np.median(e1 - e0))
    assert np.all(np.abs(ep.state[:, :, 0]) < 2.4)


def test_the_forces_depend_on_the_state_and_the_seed_only():
    obs = CartPole().observe(CartPole().initial_state(np.random.default_rng(3), 5, "random"))
    a, b = CartPoleExcitation(5, STEPS, seed=4), CartPoleExcitation(5, STEPS, seed=4)
    np.testing.assert_array_equal(a(7, obs), b(7, obs))
    assert not np.allclose(a(7, obs), CartPoleExcitation(5, STEPS, seed=5)(7, obs))
    given = np.full((5, STEPS, 1), 0.25)
    quiet = CartPoleExcitation(5, STEPS, noise=0.0)
    np.testing.assert_allclose(CartPoleExcitation(5, STEPS, forces=given)(3, obs),
                               np.clip(quiet(3, obs) + 0.25, -10, 10))
    with pytest.raises(ValueError, match="forces must be"):
        CartPoleExcitation(5, STEPS, forces=np.zeros((5, 3, 1)))
