"""The MuJoCo pendulum as a Gymnasium environment, ``"vcnode/MujocoPendulum-v0"``.

Importing this module (or :mod:`vcnode.systems.mujoco_pendulum`) registers the id::

    import gymnasium as gym
    import vcnode.systems.gym_env  # noqa: F401  (registers the id)

    env = gym.make("vcnode/MujocoPendulum-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=0, options={"g": 9.81, "m": 1.2, "l": 0.8, "state": (3.1, 0.0)})
    obs, reward, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
    frame = env.render()  # (240, 320, 3) uint8, offscreen (MUJOCO_GL=egl)

==================  ==========================================================================
observation         (cos θ, sin θ, θ̇), float32, θ = 0 upright, θ̇ in rad/s
action              Box(-2, 2, (1,)): torque in N·m (values beyond are clipped)
reward              -(normalize(θ)² + 0.1 θ̇² + 0.001 τ²) of the state before the step and the
                    clipped torque, as Pendulum-v1 (normalize wraps θ to [-π, π))
episode             never terminates; truncated after 200 steps (TimeLimit from ``gym.make``)
reset options       ``g`` (m/s²), ``m`` (kg), ``l`` (m): any subset, the others keep their
                    value (initially 10, 1, 1); ``state``: (θ, θ̇), else θ ~ U(-π, π),
                    θ̇ ~ U(-1, 1) from the env's seeded generator. Parameters outside
                    :data:`~vcnode.systems.mujoco_pendulum.PARAM_RANGES` and unknown option
                    keys raise ``ValueError``.
constructor         ``render_mode`` (None or "rgb_array"), ``mode`` ("compatible" or
                    "physical", see :mod:`vcnode.systems.mujoco_pendulum`), ``width``,
                    ``height`` of the rendered image in pixels
==================  ==========================================================================
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vcnode.systems.mujoco_pendulum import ENV_ID, MODES, MujocoPendulumSim, register_env
from vcnode.systems.pendulum import MAX_TORQUE, pendulum_cost

_OPTION_KEYS = ("g", "m", "l", "state")


class MujocoPendulumEnv(gym.Env[np.ndarray, np.ndarray]):
    """Pendulum-v1's interface on the MuJoCo pendulum, with g, m, l set through ``reset``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self, render_mode: str | None = None, mode: str = "compatible", width: int = 320, height: int = 240
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.sim = MujocoPendulumSim(mode=mode, width=width, height=height)
        max_speed = MODES[mode].max_speed or np.inf
        high = np.array([1.0, 1.0, max_speed], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-MAX_TORQUE, MAX_TORQUE, shape=(1,), dtype=np.float32)

    def _obs(self) -> np.ndarray:
        return self.sim.observation.astype(np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - set(_OPTION_KEYS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; expected any of {list(_OPTION_KEYS)}")
        g, m, l = self.sim.params  # noqa: E741
        self.sim.set_params(options.get("g", g), options.get("m", m), options.get("l", l))
        state = options.get("state")
        if state is None:
            state = self.np_random.uniform(low=[-np.pi, -1.0], high=[np.pi, 1.0])
        self.sim.reset(state)
        return self._obs(), {"params": self.sim.params}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        torque = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -MAX_TORQUE, MAX_TORQUE))
        cost = float(pendulum_cost(self.sim.state[None], np.array([torque]))[0])
        self.sim.step(torque)
        return self._obs(), -cost, False, False, {}

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            gym.logger.warn('call gym.make("vcnode/MujocoPendulum-v0", render_mode="rgb_array") to render')
            return None
        return self.sim.render()

    def close(self) -> None:
        self.sim.close()


register_env()

__all__ = ["ENV_ID", "MujocoPendulumEnv", "register_env"]
