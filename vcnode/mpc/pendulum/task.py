"""The pendulum swing-up (Gymnasium's ``Pendulum-v1`` and its randomised family) as a task.

Observation ``x = (cos θ, sin θ, θ̇)``, torque ±2 N·m, θ = 0 upright. Stage cost on the
coordinates ``(θ, θ̇)``: ``wrap(θ)² + w θ̇² + 0.001 u²`` with the planned speed weight
``w = speed_weight`` (the task's own cost has 0.1; the evaluation always scores that).

Regions, one definition each: *away from upright* is ``cos θ ≤ upright_cos`` (0.98: |θ| ≥
0.2 rad); the *near-target region* is ``cos θ ≥ upright_cos`` and ``|θ̇| ≤ held_speed``.

Shaping (:class:`PendulumShaping`), each hook with its own settings (0 or 1 turns it off):

- **embedding shift** (``embedding_shift``, :mod:`vcnode.mpc.pendulum.embedding_shift`): away
  from upright, identify from the embedding moved that fraction of the way from the model's
  mean swing embedding to its mean held one; instances the model identifies as heavy (gravity
  torque at least ``embedding_shift_heavy_gravity`` N·m from the first window) move
  ``embedding_shift_heavy`` instead; windows ending at rest (``cos θ ≥ embedding_shift_rest_cos``,
  ``|θ̇| ≤ embedding_shift_rest_speed``) are not moved;
- **swing torque scale** (``swing_torque_scale``): above horizontal and away from upright the
  planner sees ``B`` scaled by this (the model credits torque there with too much effect);
- **integral action while held** (``held_integral_gain`` N·m/rad, at most
  ``held_integral_limit`` N·m): in the near-target region a torque bias ``gain · Σθ`` over the
  angles observed since entering it is added through ``B``;
- **multi-start gate** (``multi_start_away``): the further SQP starts only away from upright;
- **terminal energy** (``terminal_energy_weight``): away from upright the plan's last decoded
  state pays ``weight · h²`` for its energy deficit ``h`` (:mod:`vcnode.mpc.pendulum.energy`);
- **pump cap** (``pump_cap``): away from upright, a first torque that would add energy above
  ``h = pump_cap`` is set to 0 (inf: off).

The gravity acceleration and torque these use are identified from each episode's first whole
window (:mod:`vcnode.mpc.pendulum.heaviness`; while the window still grows, from every step's),
never the true parameters. Their measurements:
``docs/experiments/``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vcnode.mpc.pendulum.embedding_shift import embedding_shift_for
from vcnode.mpc.pendulum.energy import cap_pumping, energy_deficit
from vcnode.mpc.pendulum.heaviness import identified_gravity_acceleration, identified_gravity_torque
from vcnode.mpc.task import Shaping, Task, TerminalTerm
from vcnode.systems.pendulum import MAX_TORQUE


@dataclass(frozen=True)
class PendulumSwingUp(Task):
    """The pendulum swing-up task and its shaping settings (see the module docstring)."""

    #: weight of θ̇² in the planned stage cost (the task's own: 0.1)
    speed_weight: float = 0.035
    #: away from upright: cos θ at most this; near the target: at least this
    upright_cos: float = 0.98
    #: near the target also |θ̇| at most this (rad/s)
    held_speed: float = 1.0
    #: embedding shift away from upright (fraction of held - away; 0: off)
    embedding_shift: float = 0.2
    #: ... for instances identified as heavy
    embedding_shift_heavy: float = 0.1
    #: ... heavy: identified gravity torque at least this (N·m; 0: nobody)
    embedding_shift_heavy_gravity: float = 4.8
    #: ... windows ending at rest, |θ̇| at most this (rad/s; 0: none exempt) ...
    embedding_shift_rest_speed: float = 0.5
    #: ... and cos θ at least this, are not shifted
    embedding_shift_rest_cos: float = 0.9
    #: planned torque authority above horizontal and away from upright (1: off)
    swing_torque_scale: float = 0.7
    #: integral action while held, N·m per rad of summed angle (0: off)
    held_integral_gain: float = 0.2
    #: ... at most this bias (N·m)
    held_integral_limit: float = 1.0
    #: the further SQP starts only away from upright (False: everywhere)
    multi_start_away: bool = True
    #: terminal energy term's weight (0: off)
    terminal_energy_weight: float = 50.0
    #: pump cap on the applied torque's energy (inf: off)
    pump_cap: float = 0.1

    obs_dim = 3
    act_dim = 1
    u_low = np.array([-MAX_TORQUE])
    u_high = np.array([MAX_TORQUE])
    target = np.array([1.0, 0.0, 0.0])
    angular = np.array([True, False])
    control_weight = np.array([[0.001]])

    def __post_init__(self) -> None:
        for name in ("speed_weight", "swing_torque_scale"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be finite and positive, got {getattr(self, name)}")
        for name in ("held_speed", "embedding_shift_heavy_gravity", "embedding_shift_rest_speed",
                     "held_integral_gain", "held_integral_limit", "terminal_energy_weight"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be finite and at least 0, got {getattr(self, name)}")
        for name in ("upright_cos", "embedding_shift_rest_cos"):
            if not -1 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [-1, 1], got {getattr(self, name)}")
        for name in ("embedding_shift", "embedding_shift_heavy"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if np.isnan(self.pump_cap):
            raise ValueError("pump_cap must not be NaN (inf: off)")

    @property
    def weights(self) -> np.ndarray:
        return np.array([1.0, self.speed_weight])

    def coordinates(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(θ, θ̇)`` of ``x (M, 3)`` and their Jacobian ``(M, 2, 3)`` (θ = atan2(sin, cos))."""
        x = np.asarray(x, dtype=np.float64)
        c, sn, w = x[:, 0], x[:, 1], x[:, 2]
        rho = np.maximum(c**2 + sn**2, 1e-6)
        dc = np.zeros((len(x), 2, 3))
        dc[:, 0, 0], dc[:, 0, 1], dc[:, 1, 2] = -sn / rho, c / rho, 1.0
        return np.stack([np.arctan2(sn, c), w], axis=1), dc

    def away(self, x: np.ndarray) -> np.ndarray:
        """``x (..., 3)`` is away from upright (cos θ at most ``upright_cos``)."""
        return np.asarray(x)[..., 0] <= self.upright_cos

    def near_target(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        return (x[..., 0] >= self.upright_cos) & (np.abs(x[..., -1]) <= self.held_speed)

    def shaping(self, model) -> "PendulumShaping":
        return PendulumShaping(self, model)


class PendulumShaping(Shaping):
    """The swing-up's hooks for one controller; per-episode state is kept per instance and
    cleared by :meth:`reset`."""

    def __init__(self, task: PendulumSwingUp, model) -> None:
        self.task, self.model = task, model
        #: windows ``(E, N, 3)`` -> ``d_shift (E, emb)``; None without the embedding shift
        self.shift = embedding_shift_for(model, task.embedding_shift, task.embedding_shift_rest_speed,
                                         task.embedding_shift_rest_cos, max_cos=task.upright_cos)
        self.reset(None)

    def reset(self, n: int | None) -> None:
        #: (E,) identified gravity torque (N·m) and acceleration (rad/s²) from each episode's first
        #: whole window (recomputed every step while the window grows: a short one says little)
        self.weight: np.ndarray | None = None
        self.accel: np.ndarray | None = None
        self.growing = False
        #: (E,) sum of the angles observed while held (rad)
        self.held_theta_sum: np.ndarray | None = None

    def window(self, steps: int, full: int) -> None:
        if steps < full or self.growing:  # a growing window's estimates, and the first whole one's, are new
            self.weight = self.accel = None
        self.growing = steps < full

    def identify(self, model, x_hist, u_hist, ok):
        if self.shift is None:
            return model.identify(x_hist[ok], u_hist[ok])
        t = self.task
        fractions = None
        if t.embedding_shift_heavy_gravity > 0:
            def weigh(todo):
                heavy = np.full(int(todo.sum()), t.embedding_shift_heavy)
                first = model.identify(x_hist[todo], u_hist[todo], d_shift=self.shift(x_hist[todo], heavy))
                return identified_gravity_torque(model, first.A_d, first.B_d, first.o_d, float(t.u_high[0]))

            self.weight = _kept_first(self.weight, ok, weigh)
            fractions = np.where(self.weight >= t.embedding_shift_heavy_gravity, t.embedding_shift_heavy,
                                 t.embedding_shift)[ok]
        return model.identify(x_hist[ok], u_hist[ok], d_shift=self.shift(x_hist[ok], fractions))

    def identified(self, A, B, o) -> None:
        if self.task.terminal_energy_weight > 0 or self.task.pump_cap < np.inf:
            ready = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(o), axis=1)
            self.accel = _kept_first(self.accel, ready, lambda t: identified_gravity_acceleration(self.model, A[t], o[t]))

    def adjust(self, obs, A, B, o, near):
        t = self.task
        if t.held_integral_gain > 0:
            E = len(obs)
            was = self.held_theta_sum if self.held_theta_sum is not None and len(self.held_theta_sum) == E else np.zeros(E)
            theta = np.arctan2(obs[:, 1], obs[:, 0])
            cap = t.held_integral_limit / t.held_integral_gain
            self.held_theta_sum = np.where(near & np.isfinite(theta), np.clip(was + theta, -cap, cap), 0.0)
            bias = np.repeat((t.held_integral_gain * self.held_theta_sum)[:, None], B.shape[-1], axis=1)
            o = o + np.einsum("eij,ej->ei", B, bias)
        if t.swing_torque_scale != 1.0:
            swinging = t.away(obs) & (obs[:, 0] > 0.0)
            B = B * np.where(swinging, t.swing_torque_scale, 1.0)[:, None, None]
        return B, o

    def explore(self, obs):
        return self.task.away(obs) if self.task.multi_start_away else np.ones(len(obs), dtype=bool)

    def terminal(self, obs):
        if self.task.terminal_energy_weight <= 0:
            return None
        away = self.task.away(obs) & np.isfinite(self.accel)
        return TerminalTerm(self.task.terminal_energy_weight * away, np.where(away, self.accel, 1.0),
                            lambda z, a: energy_deficit(self.model, z, a))

    def filter_action(self, u, obs):
        if self.task.pump_cap < np.inf:
            u, _ = cap_pumping(u, obs, self.accel, self.task.pump_cap, self.task.upright_cos)
        return u


def _kept_first(kept: np.ndarray | None, ready: np.ndarray, compute) -> np.ndarray:
    """A per-instance value kept from each episode's first window: ``kept (E,)`` (None or
    another size: a new episode, all NaN) with its NaN entries where ``ready (E,)`` filled by
    ``compute(todo) -> (n,)`` for the mask ``todo`` of those instances."""
    E = len(ready)
    kept = np.full(E, np.nan) if kept is None or len(kept) != E else kept
    todo = np.isnan(kept) & ready
    if todo.any():
        kept[todo] = compute(todo)
    return kept


__all__ = ["PendulumShaping", "PendulumSwingUp"]
