"""A headless MuJoCo pendulum (``assets/pendulum.xml``) whose g, m, l change at run time.

The model is a uniform rod of mass m and length l on a frictionless hinge at the origin,
driven by a torque motor. Changing a parameter moves everything that depends on it, so the
simulated body stays physically consistent:

- g: ``opt.gravity = (0, 0, -g)``
- m: ``body_mass = m``, ``body_inertia = (m l²/12, m l²/12, 1e-9)`` about the centre of mass
- l: ``body_ipos = (0, 0, l/2)`` (centre of mass), the inertia above, and the visible capsule
  (``geom_size`` half-length ``l/2``, ``geom_pos`` ``(0, 0, l/2)``, ``geom_rbound``)

followed by ``mj_setConst``. About the pivot the inertia is ``m l²/3``, so the equation of
motion is the one of Gymnasium Pendulum-v1 and :mod:`vcnode.systems.pendulum`:

    θ̈ = 3 g / (2 l) · sin θ + 3 / (m l²) · τ

State, observation and action (θ = 0 is upright, θ grows counter-clockwise as the
``front`` camera sees it; the hinge axis is +y and a positive θ tips the rod towards +x):

=====  ===========  ========  ==========  =======================================
index  state        obs       action      unit
=====  ===========  ========  ==========  =======================================
0      θ = qpos     cos θ     τ           rad / 1 / N·m, τ clipped to [-2, 2]
1      θ̇ = qvel     sin θ     –           rad/s / 1
2      –            θ̇         –           rad/s
=====  ===========  ========  ==========  =======================================

Parameters (columns of ``params``): g in m/s² (nominal 10), m in kg (nominal 1), l in m
(nominal 1). Allowed ranges are :data:`PARAM_RANGES`; anything else (including
non-finite values) raises ``ValueError``.

Modes (the control period ``dt`` is 0.05 s in both):

- ``"compatible"``: Pendulum-v1 exactly. One MuJoCo step of 0.05 s with the (semi-implicit)
  ``Euler`` integrator, then Pendulum-v1's speed clip: θ̇ is clipped to [-8, 8] and the angle
  re-integrated with the clipped speed, ``θ' = θ + clip(θ̇') dt``. Matches ``pendulum`` to
  rounding error.
- ``"physical"``: the rigid body as it is. Five ``RK4`` steps of 0.01 s per control period,
  no speed clip (the torque is still clipped to ±2 N·m). Free swings keep their energy and
  have the period of a physical rod, ``T = 2π sqrt(2 l / (3 g))`` at small amplitude.

Start states (``mode`` of :meth:`MujocoPendulum.initial_state`): ``"gym"`` θ ~ U(-π, π),
θ̇ ~ U(-1, 1) as ``Pendulum-v1.reset``; ``"down"`` hanging straight down at rest (θ = π).

Three ways in:

- :class:`MujocoPendulum`: the batched :class:`~vcnode.systems.base.System` (name
  ``"mujoco-pendulum"``), for data generation;
- :class:`MujocoPendulumSim`: one live instance with ``set_params``, ``reset``, ``step``,
  ``render`` (offscreen RGB, needs ``MUJOCO_GL=egl`` on a headless machine) and ``pose``
  (the rod's world transform), for the explorer;
- the Gymnasium environment :data:`ENV_ID` (``"vcnode/MujocoPendulum-v0"``), registered when
  this module is imported (see :mod:`vcnode.systems.gym_env`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import mujoco
import numpy as np

from vcnode.systems.pendulum import DT, MAX_SPEED, MAX_TORQUE, Pendulum

#: the MJCF file, beside the code in the repository's ``assets/`` folder
ASSET_PATH = Path(__file__).resolve().parents[2] / "assets" / "pendulum.xml"

#: Gymnasium id of the environment (see :mod:`vcnode.systems.gym_env`)
ENV_ID = "vcnode/MujocoPendulum-v0"

PARAM_NAMES = ("g", "m", "l")
#: allowed closed range of each parameter: g in m/s², m in kg, l in m
PARAM_RANGES: dict[str, tuple[float, float]] = {"g": (0.1, 30.0), "m": (0.01, 10.0), "l": (0.05, 2.0)}
_UNITS = {"g": "m/s²", "m": "kg", "l": "m"}


@dataclass(frozen=True)
class IntegratorSettings:
    """How one control period of ``DT`` seconds is simulated."""

    #: MuJoCo step in seconds
    timestep: float
    #: MuJoCo integrator
    integrator: mujoco.mjtIntegrator
    #: MuJoCo steps per control period (``timestep * substeps == DT``)
    substeps: int
    #: Pendulum-v1's speed clip in rad/s, or None for no clip
    max_speed: float | None


MODES: dict[str, IntegratorSettings] = {
    "compatible": IntegratorSettings(DT, mujoco.mjtIntegrator.mjINT_EULER, 1, MAX_SPEED),
    "physical": IntegratorSettings(DT / 5, mujoco.mjtIntegrator.mjINT_RK4, 5, None),
}


def check_params(params: np.ndarray | list[float]) -> np.ndarray:
    """Validate parameters (..., 3) as (g, m, l); return them as float64 or raise ValueError."""
    try:
        params = np.asarray(params, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"mujoco-pendulum parameters (g, m, l) must be numbers, got {params!r}") from None
    if params.shape[-1:] != (3,):
        raise ValueError(f"mujoco-pendulum parameters must have a last axis of 3 (g, m, l), got shape {params.shape}")
    for column, name in enumerate(PARAM_NAMES):
        low, high = PARAM_RANGES[name]
        values = params[..., column]
        bad = ~(np.isfinite(values) & (values >= low) & (values <= high))
        if np.any(bad):
            value = values[bad].flat[0]
            raise ValueError(
                f"mujoco-pendulum parameter {name} = {value!r} is outside [{low}, {high}] {_UNITS[name]}"
                " (g, m and l must be positive and finite)"
            )
    return params


def _check_mode(mode: str) -> IntegratorSettings:
    if mode not in MODES:
        raise ValueError(f"unknown mujoco-pendulum mode {mode!r}; expected one of {', '.join(MODES)}")
    return MODES[mode]


@dataclass(frozen=True)
class RodPose:
    """The rod in world coordinates (metres), for drawing it elsewhere (e.g. viser)."""

    #: hinge position (3,)
    pivot: np.ndarray
    #: free end of the rod (3,)
    tip: np.ndarray
    #: centre of mass (3,)
    com: np.ndarray
    #: orientation of the rod body as a unit quaternion (w, x, y, z); its z axis runs pivot → tip
    quat: np.ndarray
    #: rod length l and capsule radius, m
    length: float
    radius: float


class MujocoPendulumSim:
    """One MuJoCo pendulum instance: set parameters, reset, step, render.

    ``mode`` is ``"compatible"`` or ``"physical"`` (see the module docstring); ``width`` and
    ``height`` size the offscreen image of :meth:`render` in pixels.
    """

    def __init__(
        self,
        mode: str = "compatible",
        params: tuple[float, float, float] = (10.0, 1.0, 1.0),
        width: int = 320,
        height: int = 240,
    ) -> None:
        self.mode = mode
        self.settings = _check_mode(mode)
        self.model = mujoco.MjModel.from_xml_path(str(ASSET_PATH))
        self.model.opt.timestep = self.settings.timestep
        self.model.opt.integrator = self.settings.integrator
        self.data = mujoco.MjData(self.model)
        self._body = self.model.body("pole").id
        self._geom = self.model.geom("rod").id
        self._joint_qpos = self.model.joint("hinge").qposadr[0]
        self._joint_dof = self.model.joint("hinge").dofadr[0]
        self._size = (width, height)
        self._renderer: mujoco.Renderer | None = None
        self._applied: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        self.set_params(*params)
        self.reset()

    # -- parameters -------------------------------------------------------------------------
    @property
    def params(self) -> np.ndarray:
        """Current (g, m, l), shape (3,), in m/s², kg, m."""
        return np.array(self._applied)

    def set_params(self, g: float, m: float, l: float) -> None:  # noqa: E741 (the physics name)
        """Change gravity (m/s²), mass (kg) and length (m) now; the state is kept."""
        params = check_params([g, m, l])
        state = self.state
        self._apply_params(params)
        self._set_state(state[0], state[1])
        mujoco.mj_forward(self.model, self.data)

    def _apply_params(self, params: np.ndarray | list[float]) -> None:
        """Write validated (g, m, l) into the model; the state in ``data`` is scratch afterwards."""
        g, m, l = (float(v) for v in params)  # noqa: E741
        if (g, m, l) == self._applied:
            return
        model, body, geom = self.model, self._body, self._geom
        model.opt.gravity[:] = (0.0, 0.0, -g)
        model.body_mass[body] = m
        model.body_ipos[body] = (0.0, 0.0, l / 2)
        inertia = m * l * l / 12.0
        model.body_inertia[body] = (inertia, inertia, 1e-9)
        model.geom_size[geom, 1] = l / 2
        model.geom_pos[geom] = (0.0, 0.0, l / 2)
        model.geom_rbound[geom] = l / 2 + model.geom_size[geom, 0]
        mujoco.mj_setConst(model, self.data)  # uses data as scratch space
        self._applied = (g, m, l)

    # -- state ------------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """Current (θ, θ̇), shape (2,), rad and rad/s."""
        return np.array([self.data.qpos[self._joint_qpos], self.data.qvel[self._joint_dof]])

    @property
    def observation(self) -> np.ndarray:
        """Current (cos θ, sin θ, θ̇), shape (3,)."""
        theta, theta_dot = self.state
        return np.array([math.cos(theta), math.sin(theta), theta_dot])

    def reset(self, state: tuple[float, float] | np.ndarray = (math.pi, 0.0)) -> np.ndarray:
        """Set (θ, θ̇) in rad, rad/s (default: hanging down at rest); returns the state (2,)."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (2,) or not np.all(np.isfinite(state)):
            raise ValueError(f"a pendulum state is (θ, θ̇), two finite numbers; got {state.tolist()!r}")
        mujoco.mj_resetData(self.model, self.data)
        self._set_state(state[0], state[1])
        mujoco.mj_forward(self.model, self.data)
        return self.state

    def _set_state(self, theta: float, theta_dot: float) -> None:
        self.data.qpos[self._joint_qpos] = theta
        self.data.qvel[self._joint_dof] = theta_dot

    def step(self, torque: float) -> np.ndarray:
        """Apply torque (N·m, clipped to ±2) for one period of 0.05 s; returns (θ, θ̇)."""
        self._advance(float(np.clip(torque, -MAX_TORQUE, MAX_TORQUE)))
        mujoco.mj_forward(self.model, self.data)  # positions for pose() and render()
        return self.state

    def _advance(self, torque: float) -> None:
        """One control period from the current state with a clipped torque (no forward pass)."""
        model, data, settings = self.model, self.data, self.settings
        theta_before = data.qpos[self._joint_qpos]
        data.ctrl[0] = torque
        for _ in range(settings.substeps):
            mujoco.mj_step(model, data)
        if settings.max_speed is not None:
            # Pendulum-v1: clip the new speed, then integrate the angle with the clipped speed.
            speed = min(max(data.qvel[self._joint_dof], -settings.max_speed), settings.max_speed)
            data.qvel[self._joint_dof] = speed
            data.qpos[self._joint_qpos] = theta_before + speed * DT

    # -- drawing ----------------------------------------------------------------------------
    def pose(self) -> RodPose:
        """The rod's world transform at the current state."""
        body, data = self._body, self.data
        length = self._applied[2]
        pivot = data.xpos[body].copy()
        axis = data.xmat[body].reshape(3, 3)[:, 2]
        return RodPose(
            pivot=pivot,
            tip=pivot + length * axis,
            com=data.xipos[body].copy(),
            quat=data.xquat[body].copy(),
            length=length,
            radius=float(self.model.geom_size[self._geom, 0]),
        )

    def render(self) -> np.ndarray:
        """Offscreen image from the ``front`` camera, (height, width, 3) uint8 RGB."""
        if self._renderer is None:
            width, height = self._size
            self._renderer = mujoco.Renderer(self.model, height=height, width=width)
        self._renderer.update_scene(self.data, camera="front")
        return self._renderer.render()

    def close(self) -> None:
        """Release the offscreen renderer (the simulator stays usable)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class MujocoPendulum(Pendulum):
    """Batched MuJoCo pendulum with per-instance g, m, l (see the module docstring).

    State, observation, action limits, parameters and start states are those of
    :class:`~vcnode.systems.pendulum.Pendulum`; only ``step`` runs MuJoCo."""

    name = "mujoco-pendulum"

    def __init__(self, mode: str = "compatible") -> None:
        _check_mode(mode)
        self.mode = mode
        self._sim = MujocoPendulumSim(mode=mode)

    def step(self, state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Advance E instances by 0.05 s: state (E, 2), action (E, 1) in N·m, params (E, 3)."""
        state = np.asarray(state, dtype=np.float64)
        action = np.clip(np.asarray(action, dtype=np.float64), -MAX_TORQUE, MAX_TORQUE)
        params = check_params(params)
        n = len(state)
        if state.shape != (n, 2) or action.shape != (n, 1) or params.shape != (n, 3):
            raise ValueError(
                f"expected state (E, 2), action (E, 1), params (E, 3); "
                f"got {state.shape}, {action.shape}, {params.shape}"
            )
        sim, out = self._sim, np.empty_like(state)
        qpos, qvel = sim.data.qpos, sim.data.qvel
        for i, (row, (theta, theta_dot), (torque,)) in enumerate(zip(params.tolist(), state.tolist(), action.tolist())):
            sim._apply_params(row)
            qpos[0], qvel[0] = theta, theta_dot
            sim._advance(torque)
            out[i] = qpos[0], qvel[0]
        return out


def register_env() -> str:
    """Register :data:`ENV_ID` with Gymnasium (idempotent); returns the id."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="vcnode.systems.gym_env:MujocoPendulumEnv", max_episode_steps=200)
    return ENV_ID


register_env()
