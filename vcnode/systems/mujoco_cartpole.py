"""A headless MuJoCo cart-pole (``assets/cartpole.xml``) whose g, m_cart, m_pole, l change at run time.

A point-mass cart on a frictionless slider along x carries a uniform pole of mass m_pole and
length 2 l (l is the *half*-length, as in Gymnasium) on a frictionless hinge, pushed by a
force motor on the slider. Changing a parameter moves everything that depends on it:

- g: ``opt.gravity = (0, 0, -g)``
- m_cart: ``body_mass`` of the cart
- m_pole: ``body_mass`` of the pole and its inertia ``(m l²/3, m l²/3, 1e-9)`` about the
  centre of mass
- l: the pole's ``body_ipos = (0, 0, l)``, its inertia above, and the visible capsule
  (``geom_size`` half-length ``l``, ``geom_pos`` ``(0, 0, l)``, ``geom_rbound``)

followed by ``mj_setConst``. About the pivot the pole's inertia is ``4/3 m l²``, so MuJoCo's
equations of motion are those of Gymnasium's ``CartPoleEnv`` and
:mod:`vcnode.systems.cartpole` (with M = m_cart, m = m_pole, F the force):

    (M + m) ẍ + m l cos θ · θ̈ − m l θ̇² sin θ = F
    4/3 l θ̈ + cos θ · ẍ = g sin θ

State, observation, action, parameters and start states are those of
:class:`~vcnode.systems.cartpole.CartPole`: state ``(x, ẋ, θ, θ̇)`` = ``(qpos[slider],
qvel[slider], qpos[hinge], qvel[hinge])``, observation ``(x, ẋ, cos θ, sin θ, θ̇)``, force in N
clipped to ±10, θ = 0 upright, a positive force pushes the cart to +x, a positive θ leans the
pole towards +x (to the right in the ``front`` camera's image). Parameters outside
:data:`PARAM_RANGES` (and non-finite ones) raise ``ValueError``.

Modes (the control period ``dt`` is 0.02 s in both):

- ``"compatible"``: Gymnasium's explicit Euler step (``kinematics_integrator="euler"``). One
  MuJoCo step of 0.02 s with the ``Euler`` integrator gives ``v' = v + τ a(q, v, F)``, the same
  velocity as Gymnasium; MuJoCo's Euler is semi-implicit (``q' = q + τ v'``), so the positions
  are then re-integrated with the velocities from *before* the step, ``q' = q + τ v``, as
  Gymnasium does. One step agrees with :mod:`vcnode.systems.cartpole` to about 1e-15 (only
  MuJoCo's own arithmetic differs); see ``tests/test_mujoco_cartpole.py``.
- ``"physical"``: the rigid bodies as they are. Four ``RK4`` steps of 0.005 s per control
  period (the force is held and clipped to ±10 N): the continuous-time equations above,
  without Gymnasium's first-order error.

Two ways in:

- :class:`MujocoCartPole`: the batched :class:`~vcnode.systems.base.System` (name
  ``"mujoco-cartpole"``), for data generation;
- :class:`MujocoCartPoleSim`: one live instance with ``set_params``, ``reset``, ``step``,
  ``render`` (offscreen RGB, needs ``MUJOCO_GL=egl`` on a headless machine) and ``pose`` (the
  cart's and the pole's world positions), for the explorer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from vcnode.systems.cartpole import MAX_FORCE, TAU, CartPole, check_cartpole_params

#: the MJCF file, beside the code in the repository's ``assets/`` folder
ASSET_PATH = Path(__file__).resolve().parents[2] / "assets" / "cartpole.xml"

PARAM_NAMES = CartPole.param_names
#: allowed closed range of each parameter: g in m/s², masses in kg, the half-length l in m
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "g": (0.1, 30.0), "m_cart": (0.01, 20.0), "m_pole": (0.001, 5.0), "l": (0.02, 3.0)
}
_UNITS = {"g": "m/s²", "m_cart": "kg", "m_pole": "kg", "l": "m"}


@dataclass(frozen=True)
class IntegratorSettings:
    """How one control period of ``TAU`` seconds is simulated."""

    #: MuJoCo step in seconds
    timestep: float
    #: MuJoCo integrator
    integrator: mujoco.mjtIntegrator
    #: MuJoCo steps per control period (``timestep * substeps == TAU``)
    substeps: int
    #: re-integrate the positions with the velocities before the step (Gymnasium's explicit Euler)
    explicit_positions: bool


MODES: dict[str, IntegratorSettings] = {
    "compatible": IntegratorSettings(TAU, mujoco.mjtIntegrator.mjINT_EULER, 1, True),
    "physical": IntegratorSettings(TAU / 4, mujoco.mjtIntegrator.mjINT_RK4, 4, False),
}


def check_params(params: np.ndarray | list[float]) -> np.ndarray:
    """Validate parameters (..., 4) as (g, m_cart, m_pole, l); return them as float64 or raise ValueError."""
    try:
        params = np.asarray(params, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"mujoco-cartpole parameters (g, m_cart, m_pole, l) must be numbers, got {params!r}") from None
    params = check_cartpole_params(params)
    for column, name in enumerate(PARAM_NAMES):
        low, high = PARAM_RANGES[name]
        values = params[..., column]
        bad = ~((values >= low) & (values <= high))
        if np.any(bad):
            raise ValueError(f"mujoco-cartpole parameter {name} = {values[bad].flat[0]!r} is outside "
                             f"[{low}, {high}] {_UNITS[name]}")
    return params


def _check_mode(mode: str) -> IntegratorSettings:
    if mode not in MODES:
        raise ValueError(f"unknown mujoco-cartpole mode {mode!r}; expected one of {', '.join(MODES)}")
    return MODES[mode]


@dataclass(frozen=True)
class CartPolePose:
    """The cart and the pole in world coordinates (metres), for drawing them elsewhere (e.g. viser)."""

    #: centre of the cart (3,)
    cart: np.ndarray
    #: the hinge (3,), the pole's free end (3,) and its centre of mass (3,)
    pivot: np.ndarray
    tip: np.ndarray
    com: np.ndarray
    #: orientation of the pole as a unit quaternion (w, x, y, z); its z axis runs pivot → tip
    quat: np.ndarray
    #: the pole's whole length 2 l and capsule radius, m
    length: float
    radius: float


class MujocoCartPoleSim:
    """One MuJoCo cart-pole instance: set parameters, reset, step, render.

    ``mode`` is ``"compatible"`` or ``"physical"`` (see the module docstring); ``width`` and
    ``height`` size the offscreen image of :meth:`render` in pixels.
    """

    def __init__(self, mode: str = "compatible", params: tuple[float, float, float, float] = (9.8, 1.0, 0.1, 0.5),
                 width: int = 320, height: int = 240) -> None:
        self.mode = mode
        self.settings = _check_mode(mode)
        self.model = mujoco.MjModel.from_xml_path(str(ASSET_PATH))
        self.model.opt.timestep = self.settings.timestep
        self.model.opt.integrator = self.settings.integrator
        self.data = mujoco.MjData(self.model)
        self._cart, self._pole = self.model.body("cart").id, self.model.body("pole").id
        self._geom = self.model.geom("pole").id
        slider, hinge = self.model.joint("slider"), self.model.joint("hinge")
        #: qpos / qvel addresses in the order of the state (x, θ) and (ẋ, θ̇)
        self._qpos = np.array([slider.qposadr[0], hinge.qposadr[0]])
        self._qvel = np.array([slider.dofadr[0], hinge.dofadr[0]])
        self._size = (width, height)
        self._renderer: mujoco.Renderer | None = None
        self._applied: tuple[float, ...] = (math.nan,) * 4
        self.set_params(*params)
        self.reset()

    # -- parameters -------------------------------------------------------------------------
    @property
    def params(self) -> np.ndarray:
        """Current (g, m_cart, m_pole, l), shape (4,), in m/s², kg, kg, m."""
        return np.array(self._applied)

    def set_params(self, g: float, m_cart: float, m_pole: float, l: float) -> None:  # noqa: E741 (the physics name)
        """Change gravity (m/s²), the masses (kg) and the pole's half-length (m) now; the state is kept."""
        params = check_params([g, m_cart, m_pole, l])
        state = self.state
        self._apply_params(params)
        self._set_state(state)
        mujoco.mj_forward(self.model, self.data)

    def _apply_params(self, params: np.ndarray | list[float]) -> None:
        """Write validated (g, m_cart, m_pole, l) into the model; ``data`` is scratch afterwards."""
        g, m_cart, m_pole, l = (float(v) for v in params)  # noqa: E741
        if (g, m_cart, m_pole, l) == self._applied:
            return
        model, pole, geom = self.model, self._pole, self._geom
        model.opt.gravity[:] = (0.0, 0.0, -g)
        model.body_mass[self._cart] = m_cart
        model.body_mass[pole] = m_pole
        model.body_ipos[pole] = (0.0, 0.0, l)
        inertia = m_pole * l * l / 3.0  # a uniform rod of length 2 l about its centre
        model.body_inertia[pole] = (inertia, inertia, 1e-9)
        model.geom_size[geom, 1] = l
        model.geom_pos[geom] = (0.0, 0.0, l)
        model.geom_rbound[geom] = l + model.geom_size[geom, 0]
        mujoco.mj_setConst(model, self.data)  # uses data as scratch space
        self._applied = (g, m_cart, m_pole, l)

    # -- state ------------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """Current (x, ẋ, θ, θ̇), shape (4,), in m, m/s, rad, rad/s."""
        q, v = self.data.qpos[self._qpos], self.data.qvel[self._qvel]
        return np.array([q[0], v[0], q[1], v[1]])

    @property
    def observation(self) -> np.ndarray:
        """Current (x, ẋ, cos θ, sin θ, θ̇), shape (5,)."""
        x, x_dot, theta, theta_dot = self.state
        return np.array([x, x_dot, math.cos(theta), math.sin(theta), theta_dot])

    def reset(self, state: tuple[float, float, float, float] | np.ndarray = (0.0, 0.0, math.pi, 0.0)) -> np.ndarray:
        """Set (x, ẋ, θ, θ̇) in m, m/s, rad, rad/s (default: at the centre, hanging down at rest);
        returns the state (4,)."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (4,) or not np.all(np.isfinite(state)):
            raise ValueError(f"a cart-pole state is (x, ẋ, θ, θ̇), four finite numbers; got {state.tolist()!r}")
        mujoco.mj_resetData(self.model, self.data)
        self._set_state(state)
        mujoco.mj_forward(self.model, self.data)
        return self.state

    def _set_state(self, state: np.ndarray) -> None:
        self.data.qpos[self._qpos] = state[0], state[2]
        self.data.qvel[self._qvel] = state[1], state[3]

    def step(self, force: float) -> np.ndarray:
        """Apply a force (N, clipped to ±10) for one period of 0.02 s; returns (x, ẋ, θ, θ̇)."""
        self._advance(float(np.clip(force, -MAX_FORCE, MAX_FORCE)))
        mujoco.mj_forward(self.model, self.data)  # positions for pose() and render()
        return self.state

    def _advance(self, force: float) -> None:
        """One control period from the current state with a clipped force (no forward pass)."""
        model, data, settings = self.model, self.data, self.settings
        q_before, v_before = data.qpos[self._qpos], data.qvel[self._qvel]  # copies (fancy indexing)
        data.ctrl[0] = force
        for _ in range(settings.substeps):
            mujoco.mj_step(model, data)
        if settings.explicit_positions:
            # Gymnasium's explicit Euler: the positions move with the velocities before the step.
            data.qpos[self._qpos] = q_before + settings.timestep * v_before

    # -- drawing ----------------------------------------------------------------------------
    def pose(self) -> CartPolePose:
        """The cart's and the pole's world transforms at the current state."""
        data, pole = self.data, self._pole
        half = self._applied[3]
        pivot = data.xpos[pole].copy()
        axis = data.xmat[pole].reshape(3, 3)[:, 2]
        return CartPolePose(cart=data.xpos[self._cart].copy(), pivot=pivot, tip=pivot + 2 * half * axis,
                            com=data.xipos[pole].copy(), quat=data.xquat[pole].copy(), length=2 * half,
                            radius=float(self.model.geom_size[self._geom, 0]))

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


class MujocoCartPole(CartPole):
    """Batched MuJoCo cart-pole with per-instance g, m_cart, m_pole, l (see the module docstring).

    State, observation, action limits, parameters and start states are those of
    :class:`~vcnode.systems.cartpole.CartPole`; only ``step`` runs MuJoCo (one instance after
    another on one model)."""

    name = "mujoco-cartpole"

    def __init__(self, mode: str = "compatible") -> None:
        _check_mode(mode)
        self.mode = mode
        self._sim = MujocoCartPoleSim(mode=mode)

    def step(self, state: np.ndarray, action: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Advance E instances by 0.02 s: state (E, 4), action (E, 1) in N, params (E, 4)."""
        state = np.asarray(state, dtype=np.float64)
        action = np.clip(np.asarray(action, dtype=np.float64), -MAX_FORCE, MAX_FORCE)
        params = check_params(params)
        n = len(state)
        if state.shape != (n, 4) or action.shape != (n, 1) or params.shape != (n, 4):
            raise ValueError(f"expected state (E, 4), action (E, 1), params (E, 4); "
                             f"got {state.shape}, {action.shape}, {params.shape}")
        sim, out = self._sim, np.empty_like(state)
        for i, (row, s, (force,)) in enumerate(zip(params.tolist(), state, action.tolist())):
            sim._apply_params(row)
            sim._set_state(s)
            sim._advance(force)
            out[i] = sim.state
        return out


__all__ = ["ASSET_PATH", "CartPolePose", "MODES", "MujocoCartPole", "MujocoCartPoleSim", "PARAM_RANGES",
           "check_params"]
