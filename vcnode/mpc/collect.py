"""On-policy and expert data: run the learned latent MPC (or the true-dynamics iLQR
reference) in closed loop, with exploration noise, and save the episodes as a training
:class:`~vcnode.data.generate.Dataset`.

Random and Perlin torques (``vcnode-app generate``) rarely visit what the controller does:
pumping energy in a swing-up, balancing near upright, holding the torque saturated against
gravity. A model trained only on them is least accurate exactly where MPC relies on it. The
standard model-based-RL remedy (data aggregation, as in DAgger, PETS or MBPO) is to add
episodes driven by the current controller and fine-tune on the union. With the default
``policy="mpc"`` only the learned model and the true simulator take part.

``policy="ilqr"`` drives the episodes with the true-dynamics iLQR reference
(:mod:`vcnode.mpc.reference_ilqr`, the episode's own g, m, l, horizon 24) instead: expert
swing-ups and catches, the trajectories a good controller needs the model to predict (in
DAgger's terms, the expert's state distribution rather than the learner's). It is a way of
*generating training data*, like the random and Perlin torques: at control time the learned
MPC still uses only the learned model. No ``model`` is needed.

Per episode (``steps`` observations, as the generated files):

- g, m, l from :func:`vcnode.data.randomize.sample_params` (the training distribution, or with
  ``params="uniform"`` uniform over the same 0.4-1.6 x nominal), or,
  with ``min_gravity_torque`` > 0, from that distribution conditioned on the peak gravity
  torque ``m·g·l/2`` (N·m) being at least that (rejection sampling,
  :func:`sample_heavy_params`): the heavy pendulums, 2.5 to 10 times the torque limit, are where
  the learned MPC fails, and random torques never bring them near upright;
- start ``gym`` (θ ~ U(-π, π), θ̇ ~ U(-1, 1)), ``down`` (hanging at rest), or ``mixed``
  (each episode one of the two with probability 1/2);
- the first 30 actions are the closed loop's Perlin excitation
  (:func:`vcnode.mpc.closed_loop.excitation_actions`), then the latent MPC of the given
  model acts with torque ``clip(u_mpc + ε, ±2)``, where ``ε`` is Perlin noise in N·m
  (:func:`vcnode.data.excitation.perlin_noise`) scaled per episode by a gain drawn from
  ``U(noise[0], noise[1])``, so some episodes follow the controller closely and some are
  pushed off it.

Chunks of ``chunk`` episodes run in a pool of ``workers`` processes; chunk ``i`` draws from
``SeedSequence(seed).spawn(n)[i]``, so the same config and model give the same arrays.
The dataset's ``config`` records this :class:`CollectConfig`, the model's weights hash and
the command that reproduces the file (``command``).
"""

from __future__ import annotations

import functools
import multiprocessing as mp
import shlex
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from vcnode.data.generate import Dataset, DatasetError
from vcnode.data.excitation import perlin_noise
from vcnode.data.randomize import DISTRIBUTIONS, sample_params
from vcnode.mpc.closed_loop import excitation_actions, run_batch
from vcnode.mpc.core import LatentMPC
from vcnode.mpc.reference_ilqr import ILQRConfig, ILQRController
from vcnode.mpc.tasks import controller_settings
from vcnode.systems import get_system

STARTS = ("gym", "down", "mixed")
POLICIES = ("mpc", "ilqr")


@dataclass(frozen=True)
class CollectConfig:
    """Everything that determines a collected dataset (besides the model's weights)."""

    #: checkpoint directory of the learned model that controls (``policy="mpc"``)
    model: str = ""
    #: who controls: "mpc" (the learned latent MPC of ``model``) or "ilqr" (the
    #: true-dynamics reference with each episode's parameters; ``mpc`` settings do not apply);
    #: the file's ``config["controller"]`` records the full settings of either
    policy: str = "mpc"
    #: simulated system and the dataset's label: ``mujoco-pendulum`` or ``pendulum``
    system: str = "mujoco-pendulum"
    episodes: int = 2000
    #: observations per episode (steps - 1 applied actions; the last action is 0, never applied)
    steps: int = 300
    seed: int = 0
    start: str = "mixed"
    #: range of the per-episode exploration-noise gain, N·m
    noise_low: float = 0.0
    noise_high: float = 1.0
    excitation_steps: int = 30
    #: condition the parameters on m·g·l/2 >= this (N·m); 0: the training distribution
    min_gravity_torque: float = 0.0
    #: spread of g, m, l over 0.4-1.6 x nominal: "normal" (training's) or "uniform"
    params: str = "normal"
    #: settings of the controlling MPC that differ from the defaults (``--mpc`` names, core and
    #: task, :mod:`vcnode.mpc.tasks`; name -> number or string);
    #: the defaults change as the controller improves, so a file records its full controller
    #: config too (``config["controller"]``)
    mpc: dict = field(default_factory=dict)
    horizon: int = 24
    chunk: int = 250
    workers: int = 2

    def validate(self) -> None:
        """Raise :class:`DatasetError` for settings that cannot be collected."""
        for name in ("episodes", "chunk", "workers"):
            if int(getattr(self, name)) <= 0:
                raise DatasetError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        if self.steps <= self.excitation_steps + 1:
            raise DatasetError(f"steps must exceed the {self.excitation_steps} excitation steps, got {self.steps}")
        if self.seed < 0:
            raise DatasetError(f"seed must be a non-negative integer, got {self.seed}")
        if self.start not in STARTS:
            raise DatasetError(f"unknown start {self.start!r}; choose one of {', '.join(STARTS)}")
        if not 0.0 <= self.noise_low <= self.noise_high:
            raise DatasetError(f"need 0 <= noise_low <= noise_high, got {self.noise_low}, {self.noise_high}")
        if self.policy not in POLICIES:
            raise DatasetError(f"unknown policy {self.policy!r}; choose one of {', '.join(POLICIES)}")
        if self.policy == "mpc" and not self.model:
            raise DatasetError("the learned MPC needs a model (--model DIR)")
        if self.policy == "ilqr" and self.mpc:
            raise DatasetError("--mpc settings apply to the learned MPC, not to the iLQR reference")
        self.controller_config()  # unknown or badly typed MPC settings
        if not 0.0 <= self.min_gravity_torque <= 10.0:
            raise DatasetError(f"min_gravity_torque must be in [0, 10] N·m (the heaviest instances reach "
                               f"about 20), got {self.min_gravity_torque}")
        if self.params not in DISTRIBUTIONS:
            raise DatasetError(f"unknown parameter distribution {self.params!r}; choose one of {', '.join(DISTRIBUTIONS)}")
        if self.system not in ("pendulum", "mujoco-pendulum"):
            raise DatasetError(f"collection runs the pendulum MPC; system must be pendulum or mujoco-pendulum, "
                               f"got {self.system!r}")

    def command(self, out: str) -> str:
        """The ``vcnode-app collect`` command that reproduces this file."""
        parts = ["vcnode-app", "collect"]
        parts += ["--model", self.model] if self.policy == "mpc" else ["--policy", self.policy]
        parts += ["--system", self.system,
                 "--episodes", str(self.episodes), "--steps", str(self.steps), "--seed", str(self.seed),
                 "--start", self.start, "--noise", f"{self.noise_low},{self.noise_high}"]
        if self.min_gravity_torque > 0:
            parts += ["--min-gravity-torque", f"{self.min_gravity_torque:g}"]
        if self.params != "normal":
            parts += ["--params", self.params]
        for key, value in sorted(self.mpc.items()):
            parts += ["--mpc", f"{key}={value}"]
        parts += ["--out", out]
        return " ".join(shlex.quote(p) for p in parts)

    def controller_config(self):
        """``(LatentMPCConfig, task)`` of the controlling MPC; raises :class:`DatasetError`
        for an unknown or badly typed setting in ``mpc``."""
        try:
            return controller_settings(self.mpc, self.system, horizon=self.horizon, history=self.excitation_steps)
        except ValueError as exc:
            raise DatasetError(str(exc)) from None


class NoisyController:
    """Wraps a batch controller: its control plus ``noise[:, t]`` at the t-th call after
    ``first`` (``noise (E, T, du)``, N·m); the closed loop clips to the torque limits."""

    needs_history = True

    def __init__(self, base: Any, noise: np.ndarray, first: int) -> None:
        self.base, self.noise, self.first = base, noise, first
        self.name = f"{base.name}+noise"
        self.t = first

    def reset(self, n: int | None = None) -> None:
        self.base.reset(n)
        self.t = self.first

    def act_batch(self, obs_history: np.ndarray, u_history: np.ndarray, obs: np.ndarray):
        u, info = self.base.act_batch(obs_history, u_history, obs)
        u = np.asarray(u, dtype=np.float64) + self.noise[:, self.t]
        self.t += 1
        return u, info


def sample_heavy_params(system: Any, n: int, rng: np.random.Generator, min_gravity_torque: float,
                        distribution: str = "normal") -> np.ndarray:
    """``(n, 3)`` parameters (g, m, l) from :func:`vcnode.data.randomize.sample_params`
    (spread by ``distribution``) conditioned on ``m·g·l/2 >= min_gravity_torque`` (N·m), by
    rejection in batches of n."""
    kept: list[np.ndarray] = []
    have = 0
    for _ in range(1000):
        p = sample_params(system, n, rng, distribution)
        p = p[np.prod(p, axis=1) / 2 >= min_gravity_torque]
        kept.append(p)
        have += len(p)
        if have >= n:
            return np.concatenate(kept)[:n]
    raise DatasetError(f"could not draw {n} instances with m·g·l/2 >= {min_gravity_torque} N·m")


@functools.lru_cache(maxsize=2)
def _predictor(model_dir: str):
    """The checkpoint's :class:`~vcnode.models.predictor.Predictor`, loaded once per process."""
    from vcnode.models.predictor import Predictor

    return Predictor.load(model_dir)


def _chunk_task(task: dict) -> dict[str, np.ndarray]:
    """Simulate one chunk; returns its arrays (state, obs, u, params)."""
    import torch

    torch.set_num_threads(1)
    cfg: CollectConfig = task["cfg"]
    n = task["n"]
    rng = np.random.default_rng(task["seed_seq"])
    system = get_system(cfg.system)
    if cfg.min_gravity_torque > 0:
        params = sample_heavy_params(system, n, rng, cfg.min_gravity_torque, cfg.params)
    else:
        params = sample_params(system, n, rng, cfg.params)
    if cfg.start == "mixed":
        down = rng.random(n) < 0.5
        state0 = np.where(down[:, None], system.initial_state(rng, n, "down"), system.initial_state(rng, n, "gym"))
    else:
        state0 = system.initial_state(rng, n, cfg.start)
    excitation = excitation_actions(int(rng.integers(2**31)), n, cfg.excitation_steps)
    control_steps = cfg.steps - 1
    gain = rng.uniform(cfg.noise_low, cfg.noise_high, size=(n, 1))
    noise = (gain * perlin_noise(rng, n, control_steps))[:, :, None]  # (n, T, 1) N·m
    if cfg.policy == "ilqr":
        base = ILQRController(params, ILQRConfig(horizon=cfg.horizon))
    else:
        config, mpc_task = cfg.controller_config()
        base = LatentMPC(_predictor(cfg.model), mpc_task, config)
    ep = run_batch(system, params, state0, NoisyController(base, noise, cfg.excitation_steps),
                   steps=control_steps, excitation=excitation, history=cfg.excitation_steps)
    u = np.concatenate([ep.u, np.zeros((n, 1, ep.u.shape[-1]))], axis=1)  # last action never applied
    return dict(state=ep.state, x=ep.obs, u=u, params=params)


def collect_dataset(cfg: CollectConfig, out: str | None = None, progress: bool = True) -> Dataset:
    """Run the collection (see the module docstring); ``out`` is only recorded in the
    reproducing command. Raises :class:`DatasetError` for bad settings or a bad model."""
    from tqdm import tqdm

    from vcnode.models.checkpoint import CheckpointError, load_checkpoint

    cfg.validate()
    system = get_system(cfg.system)
    weights_sha256 = None
    if cfg.policy == "mpc":
        try:
            loaded = load_checkpoint(cfg.model)
        except CheckpointError as exc:
            raise DatasetError(str(exc)) from None
        if loaded.model.config.obs_dim != system.obs_dim or loaded.model.config.action_dim != system.action_dim:
            raise DatasetError(f"{cfg.model} is not a pendulum model (obs {loaded.model.config.obs_dim}, "
                               f"actions {loaded.model.config.action_dim})")
        weights_sha256 = loaded.config.get("weights_sha256")
    sizes = [min(cfg.chunk, cfg.episodes - lo) for lo in range(0, cfg.episodes, cfg.chunk)]
    seeds = np.random.SeedSequence(cfg.seed).spawn(len(sizes))
    tasks = [dict(cfg=cfg, n=n, seed_seq=s) for n, s in zip(sizes, seeds)]
    results: list[dict[str, np.ndarray]] = []
    with tqdm(total=cfg.episodes, desc="collect", unit="episode", disable=not progress) as bar:
        if cfg.workers == 1 or len(tasks) == 1:
            for t in tasks:
                results.append(_chunk_task(t))
                bar.update(t["n"])
        else:
            with mp.get_context("spawn").Pool(min(cfg.workers, len(tasks))) as pool:
                for t, r in zip(tasks, pool.imap(_chunk_task, tasks)):
                    results.append(r)
                    bar.update(t["n"])
    cat = {k: np.concatenate([r[k] for r in results]) for k in results[0]}
    controller = {k: v for part in cfg.controller_config() for k, v in asdict(part).items()} if cfg.policy == "mpc" else dict(
        kind="ilqr", **asdict(ILQRConfig(horizon=cfg.horizon)))
    config = dict(asdict(cfg), kind="mpc-collect", model_weights_sha256=weights_sha256, controller=controller,
                  command=cfg.command(out or "OUT.npz"))
    return Dataset(x=cat["x"], u=cat["u"], state=cat["state"], params=cat["params"],
                   param_names=tuple(system.param_names), dt=float(system.dt), system=cfg.system,
                   seed=cfg.seed, config=config)


__all__ = ["POLICIES", "CollectConfig", "NoisyController", "STARTS", "collect_dataset", "sample_heavy_params"]
