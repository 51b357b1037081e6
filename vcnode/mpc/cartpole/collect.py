"""Expert data for the cart-pole: swing-ups and catches of the true-dynamics energy + LQR
reference, with exploration noise, saved as a training :class:`~vcnode.data.generate.Dataset`.

Random and Perlin forces with the track feedback (``vcnode-app generate --feedback track``)
rarely bring the pole up slowly enough to be caught, which is exactly where a swing-up
controller needs the model. As the pendulum's ``collect --policy ilqr``, this is a way of
*generating training data*: at control time the learned MPC still uses only its model.

Per episode (``steps`` observations): g, m_cart, m_pole, l from
:func:`vcnode.data.randomize.sample_params`; start hanging down (``swingup``), at
``CartPole-v1``'s reset states (``gym``), or ``mixed`` (each with probability 1/2); the first 30
forces are the evaluation's excitation (:class:`~vcnode.mpc.cartpole.excitation.CartPoleExcitation`),
then :class:`~vcnode.mpc.cartpole.energy_lqr.CartPoleEnergyLQR` with the episode's *true*
parameters acts with force ``clip(F + ε, ±10)``, ``ε`` Perlin noise in N scaled per episode by a
gain from ``U(noise_low, noise_high)``. Everything is drawn from ``SeedSequence(seed)``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from vcnode.data.excitation import perlin_noise
from vcnode.data.generate import Dataset, DatasetError
from vcnode.data.randomize import sample_params
from vcnode.mpc.cartpole.energy_lqr import CartPoleEnergyLQR
from vcnode.mpc.cartpole.excitation import CartPoleExcitation
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.cartpole.task import swingup_cost
from vcnode.systems import get_system
from vcnode.systems.cartpole import MAX_FORCE

STARTS = ("swingup", "gym", "mixed")


@dataclass(frozen=True)
class CartPoleCollectConfig:
    """Everything that determines a collected cart-pole dataset."""

    system: str = "mujoco-cartpole"
    episodes: int = 2000
    steps: int = 300
    seed: int = 0
    start: str = "mixed"
    #: range of the per-episode exploration-noise gain, N
    noise_low: float = 0.0
    noise_high: float = 4.0
    excitation_steps: int = 30

    def validate(self) -> None:
        """Raise :class:`DatasetError` for settings that cannot be collected."""
        if self.system not in ("cartpole", "mujoco-cartpole"):
            raise DatasetError(f"system must be cartpole or mujoco-cartpole, got {self.system!r}")
        if self.episodes < 1 or self.seed < 0:
            raise DatasetError(f"episodes must be positive and seed non-negative, got {self.episodes}, {self.seed}")
        if self.steps <= self.excitation_steps + 1:
            raise DatasetError(f"steps must exceed the {self.excitation_steps} excitation steps, got {self.steps}")
        if self.start not in STARTS:
            raise DatasetError(f"unknown start {self.start!r}; choose one of {', '.join(STARTS)}")
        if not 0.0 <= self.noise_low <= self.noise_high:
            raise DatasetError(f"need 0 <= noise_low <= noise_high, got {self.noise_low}, {self.noise_high}")

    def command(self, out: str) -> str:
        """The ``vcnode-app collect`` command that reproduces this file."""
        return (f"vcnode-app collect --system {self.system} --policy energy_lqr --episodes {self.episodes} "
                f"--steps {self.steps} --seed {self.seed} --start {self.start} "
                f"--noise {self.noise_low:g},{self.noise_high:g} --out {out}")


class _Noisy:
    """The reference with per-episode Perlin noise added: ``clip(F + gain · ε_t, ±10)``."""

    name, needs_history = "energy_lqr_noisy", False

    def __init__(self, params: np.ndarray, noise: np.ndarray) -> None:
        self.reference, self.noise, self.t = CartPoleEnergyLQR(params), noise, 0

    def reset(self, n: int | None = None) -> None:
        self.t = 0

    def act_batch(self, obs_history, u_history, obs):
        force, _ = self.reference.act_batch(obs_history, u_history, obs)
        self.t += 1
        return np.clip(force + self.noise[:, min(self.t, self.noise.shape[1] - 1), None], -MAX_FORCE, MAX_FORCE), {}


def collect_cartpole(cfg: CartPoleCollectConfig, out: str = "FILE.npz") -> Dataset:
    """The episodes of ``cfg`` (see the module docstring); ``out`` only names the file in the
    recorded command."""
    cfg.validate()
    system = get_system(cfg.system)
    E, T = int(cfg.episodes), int(cfg.steps)
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(int(cfg.seed)).spawn(5)]
    params = sample_params(system, E, rngs[0])
    modes = {"swingup": np.zeros(E, bool), "gym": np.ones(E, bool), "mixed": rngs[1].random(E) < 0.5}[cfg.start]
    state0 = np.where(modes[:, None], system.initial_state(rngs[2], E, "gym"), system.initial_state(rngs[2], E, "swingup"))
    gain = rngs[3].uniform(cfg.noise_low, cfg.noise_high, size=(E, 1))
    noise = gain * perlin_noise(rngs[4], E, T)
    excitation = CartPoleExcitation(E, cfg.excitation_steps, seed=int(rngs[4].integers(2**31)))
    ep = run_batch(system, params, state0, _Noisy(params, noise), steps=T - 1, excitation=excitation,
                   history=cfg.excitation_steps, cost=swingup_cost)
    u = np.concatenate([ep.u, np.zeros((E, 1, 1))], axis=1)  # the last action is never applied
    config = {**asdict(cfg), "kind": "expert-collect", "policy": "energy_lqr", "command": cfg.command(out)}
    return Dataset(ep.obs, u, ep.state, params, tuple(system.param_names), float(system.dt), cfg.system,
                   int(cfg.seed), config)


__all__ = ["CartPoleCollectConfig", "STARTS", "collect_cartpole"]
