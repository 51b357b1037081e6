"""The learned latent MPC controller (VCNODE + condensed QP), batched over instances.

At every control step, for each instance:

1. **identify**: ``Predictor.identify`` on the last 30 observed ``(x, u)`` pairs gives the
   discrete latent system ``z' = A_d z + B_d u + o_d`` (raw torque); one batched call for
   all instances. **Persistent-excitation gate:** a window in which nothing moves (the
   pendulum held still, at the target or anywhere else) carries no information about the
   dynamics, and a model identified from it lets the loop lock into a self-consistent wrong
   fixed point. So when :func:`context_excitation` of an instance's window is below
   ``min_excitation`` the instance keeps the model from its last informative window (the
   first window is always used). **Offset-free correction** near upright (``offset_steps``,
   ``offset_model``, ``offset_min_cos``): a constant input disturbance ``d̂`` (one torque
   bias per instance) is fitted by least squares to the model's latent one-step residuals
   over the last 5 observed transitions and ``B_d d̂`` is added to ``o_d``, as in
   offset-free MPC with an input-disturbance model. Without it a model whose upright
   equilibrium is slightly off holds the pendulum still at an offset (~0.2 rad, torque
   ~1 N·m) that it believes optimal. It is applied once the pendulum has been within
   ``offset_min_cos`` and ``offset_max_speed`` of upright for ``offset_steps`` steps; on 500
   random instances (gym starts, seed 7) it took the strict success from 4.4 % to 76.0 %, the
   CaDM-rule success from 79.6 % to 76.6 %. The full latent residual
   (``offset_model="latent"``, nz numbers) is too free and broke the swing-up.
   **Integral action while held** (``held_integral_gain`` 0.2 N·m per rad, at most
   ``held_integral_limit`` 1 N·m): one fitted torque cannot absorb a latent model error
   that is not along ``B``, and the fifth-stage model still held 2-3 % of its pendulums
   still but 0.10-0.15 rad off upright (the strict rule's ``held_off``). In the same region
   a second torque bias, the gain times the sum of the angles observed since the instance
   entered it, is added through ``B`` to the offset, so an offset that stays keeps growing
   the bias until the pendulum is upright (the integral of a PI controller). On 1000
   development instances (seed 505) the strict success went from 0.954 to 0.969 (gym
   starts) and 0.945 to 0.957 (hanging down), CaDM 0.964 to 0.960 and 0.927 to 0.929,
   the return unchanged (-303, -378); held-off episodes of 4+ N·m pendulums went to zero.
   Moving the cost's angle zero by the same sum instead (0.1 rad per rad, at most
   0.15 rad) took the strict success *down* to 0.902: pendulums were then held off the
   moved zero with a chattering torque, the controller could not hold a state its model
   does not see as an equilibrium. The period-two chatter of short, light pendulums
   (below) is untouched by either;
2. **lift**: ``z_0 = encode(x_now)``. Default (``cost_mode="gauss_newton"``): the model
   rolls the warm plan (previous plan shifted) out from ``z_0``; along that latent
   trajectory the task cost ``θ² + 0.1 θ̇²`` of the *decoded* state is linearised
   (Gauss–Newton), giving per-step weights ``Q_k`` and targets ``z_t,k``
   (:func:`vcnode.mpc.cost.gauss_newton_factors`, condensed from the factors by
   :func:`vcnode.mpc.qp.condense_factored`) — a fixed quadratic in z cannot
   follow θ² far from upright because the encoder is nonlinear (a fixed lift can even
   make hanging down a local minimum). **Speed weight:** the planned stage cost is
   ``θ² + w θ̇²`` with ``w = speed_weight = 0.035`` rather than the task's 0.1 (the torque
   weight stays 0.001; the evaluation scores the task's own cost). The identified model is
   least accurate where a heavy pendulum must arrive near upright with little speed to
   spare, and an error there is not symmetric: a swing that arrives short falls back and
   costs a whole swing, one that arrives fast can still be braked where gravity's torque is
   small. A lower weight on speed plans faster, fuller swings. On 600 development instances
   (seeds 7 and 17, 300 each, gym starts, energy-pumping excitation) the CaDM-rule success
   went from 0.867 (w = 0.1) to 0.880 and the strict one from 0.833 to 0.877; hanging-down
   starts (seed 17) 0.840 to 0.880 and 0.833 to 0.867. 0.05 (both seeds) gave 0.872 / 0.858;
   on seed 7 alone 0.02 gave 0.883 / 0.870 and 0.07 0.903 / 0.877, against 0.893 / 0.897.
   **Round-trip target** (``round_trip="held"``): the residual's zero is where the decoder
   puts the target, by default its reading of upright at rest (θ 0.011 rad, θ̇ 0.006 rad/s
   for the shipped model, :func:`vcnode.mpc.cost.decoded_target`). But near upright the
   decoder's error changes with the state: it reads θ = -0.07 rad at rest as -0.03 rad and
   +0.095 rad/s, so a pendulum held at -0.07 rad looked nearly on target and was held there
   (light pendulums at -0.06 to -0.08 rad). For instances held near upright (the offset
   correction's region) the zero is the round-trip error at the observed state itself
   (:func:`vcnode.mpc.cost.round_trip_target`), so the lifted cost of ``encode(x_now)`` is
   exactly the task cost of ``x_now``; 8 randomised instances were then held 0.006 rad from
   upright instead of 0.064. On development instances (seeds 7 and 17, 300 each, and seed
   27, 600; 1200 per start) CaDM went from 0.873 to 0.892 and strict from 0.869 to 0.893
   from gym starts, 0.873 to 0.872 and 0.867 to 0.871 hanging down, the return better or
   equal on every seed. The error at each planned stage's own decoded state
   (tried for every instance) was worse: on 60 instances CaDM 0.78 against 0.83.
   ``cost_mode="fixed"`` uses one lifted quadratic of the task cost
   (:func:`vcnode.mpc.cost.lift_cost`). The terminal ``Qf`` is the identified system's
   LQR cost-to-go past the horizon (:func:`vcnode.mpc.cost.riccati_terminal`) over 16
   further steps (``terminal_doublings=4``), batched; only the learned model is used.
   Lift and solve run several times per step (``sqp_iterations``, 3): each linearisation
   after the first is along the previous solve's plan, not the shifted old one. Both matter for the heavy
   pendulums (m·g·l/2 ≥ 6 N·m, 3 to 10 times the torque limit) that must be caught with
   little speed to spare: on 150 such instances (gym starts) the CaDM-rule success went
   from 0.21 (one iteration, 4 terminal steps) to 0.39 (two iterations) and 0.45 (both); on
   500 random instances (seed 7) from 76.6 to 83.6 % (gym) and the QP time per step
   from 0.4 to 0.8 ms. With the energy-pumping excitation and speed weight 0.035 a third
   iteration (the default, ``sqp_iterations=3``) helped too: on 600 development instances
   (seeds 7, 17) CaDM 0.880 to 0.897 and strict 0.877 to 0.888 from gym starts, 0.883 to
   0.897 and 0.885 to 0.898 hanging down, for about 1.5x the planning time; 4 iterations
   were no better (0.892 / 0.872), nor a terminal of 8 or 32 steps;
3. **solve**: the condensed QP (:mod:`vcnode.mpc.qp`) with torque bounds ±2 N·m,
   warm-started from the instance's previous plan shifted by one step. Steps 2 and 3 are
   :class:`vcnode.mpc.sqp.SQPPlanner`; with ``sqp_starts="shifted,high,low"`` (multi-start)
   they also run from the constant torques ±2 and the plan of least planned cost is applied.
   **Multi-start away from upright** (the default since 2026-12-17: ``sqp_starts="shifted,high,low"``,
   ``sqp_starts_max_cos=0.98``). On 120 heavy pendulums (m·g·l/2 ≥ 5 N·m) from hanging down
   a further start won at 2.6 % of the steps within 0.2 rad of upright, where 87 % of the
   steps are, and at 12-47 % of the others (86 % of all wins). So the further starts run
   only for instances more than 0.2 rad from upright: per whole episode 1.05 times the
   single start's planning from Gymnasium's starts and 1.7 times from hanging down
   (``benchmarks/bench_multi_start.py``, 16 episodes each), where the further starts
   everywhere cost 3.7 times per step after the excitation. On 1000 development instances per
   start (seed 505) the CaDM / strict success and the return went from 0.960 / 0.969 / -303
   to 0.968 / 0.972 / -289 (gym starts) and 0.929 / 0.957 / -378 to 0.934 / 0.959 / -365
   (hanging down); the further starts everywhere gave 0.970 / 0.976 / -288 and 0.930 /
   0.957 / -366, only below horizontal 0.963 / 0.970 / -297 and 0.922 / 0.961 / -374.
   **Planned torque authority on the approach** (the default since 2026-12-21:
   ``swing_torque_scale=0.7`` for instances with ``0 < cos θ ≤ 0.98``). On swings of heavy
   pendulums the identified model lags the true pendulum on its way up
   and credits the torque with more effect than it has (both in
   ``benchmarks/bench_approach_bias.py``): on 280 heavy pendulums (m·g·l/2 ≥ 6 N·m,
   hanging down, seed 505) the spread of θ̇
   between constant +2 and -2 N·m over 1, 4 and 10 steps was, in the median over states more
   than 0.5 rad from upright, 1.7, 1.4 and 1.1 times the truth's. Counting on braking it does
   not have, the planner brought a second swing in too fast: after a first swing that fell
   short, 30 of 73 passed over the top, where energy shaping with the true parameters caught
   82 of 89. So those instances are planned with ``0.7 B`` (the offset corrections near
   upright keep ``B``). On 1000 development instances per start (seed 606, which chose the
   gate, seed 505 the scale; CaDM / strict / return, against the previous default): 0.963 / 0.967 /
   -293 to 0.973 / 0.975 / -290 from Gymnasium's starts (13 instances pass CaDM's rule only
   with it, 3 only without), 0.933 / 0.961 / -367 to 0.943 / 0.961 / -370 hanging down (17
   and 7); the light pendulums' return from hanging down lost 10 (they approach more
   slowly). Scaled everywhere away from upright (``swing_torque_min_cos=-1``): 0.977 /
   0.974 / -283 and 0.929 / 0.958 / -372, and on seed 505 0.975 / 0.977 / -283 (gym) and
   0.938 / 0.965 / -368 (down) against 0.968 / 0.972 / -289 and 0.934 / 0.959 / -365;
   0.5 instead of 0.7 (everywhere, seed 505, down) 0.935 / 0.965 / -381. A planned speed
   weight rising to 0.1 near upright instead did worse on the heavy pendulums (CaDM 0.789
   to 0.761 on the 280 above). Opt-in, ``swing_torque_min_gravity=3.2`` keeps ``B`` for the
   pendulums the model identifies as light (:mod:`vcnode.mpc.heaviness`, from the episode's
   first window): seed 606 0.972 / 0.977 / -289 (gym) and 0.941 / 0.959 / -366 (down), the
   light pendulums' return from hanging down back to the unscaled controller's.
   **Embedding shift on the swing** (since 2026-12-21; ``embedding_shift=0.2`` with
   ``embedding_shift_rest_speed=0.5`` the default since 2026-12-22, 0.1 before,
   :mod:`vcnode.mpc.embedding_shift`). Step 1 identifies the instances whose window ends more
   than 0.2 rad from upright from their embedding moved by a fifth (first a tenth) of the way from where the
   model's swing windows sit on average to where its held windows do (the model's
   ``embedding_calibration.json``, ``vcnode-app calibrate``). On the windows of
   energy-shaping episodes it lowered the swings' 16-step angle error from hanging down from
   0.261 to 0.155 rad. On 1000 development instances, paired against the previous default
   (CaDM / strict / return): seed 707 gym 0.976 / 0.978 / -288.9 to 0.973 / 0.977 / -283.1,
   down 0.929 / 0.966 / -377.0 to 0.938 / 0.969 / -370.8; seed 808 down 0.924 / 0.951 /
   -377.6 to 0.928 / 0.951 / -371.1. The paired return gain was +5.8, +6.2 and +6.5 (standard
   errors 1.3-1.4); the success changes are within the runs' churn. Shrinking the embedding
   towards the mean of all windows instead (``d = c + 0.9 (d - c)``) was a tie or worse (seed
   707 gym 0.974 / 0.968 / -289.3, down 0.934 / 0.958 / -375.6), also when applied on the
   swing only (0.970 / 0.969 / -289.3 and 0.935 / 0.960 / -375.6). A fifth of the way (0.2)
   then helped the 4-8 N·m pendulums from hanging down (seed 707, CaDM 0.858 to 0.918) but
   stopped some from Gymnasium's starts at rest 0.21-0.24 rad from upright, just outside
   the shift's region (strict 0.977 to 0.961). Leaving the windows that end at rest near
   upright (cos θ ≥ 0.9, |θ̇| ≤ 0.5 rad/s) unshifted removed most of that; against 0.1:
   seed 707 down 0.938 / 0.969 / -370.8 to 0.951 / 0.971 / -368.9, gym 0.973 / 0.977 /
   -283.1 to 0.971 / 0.971 / -282.9; fresh seed 808 down 0.928 / 0.951 / -371.1 to 0.943 /
   0.956 / -366.1 (paired return +1.9, +0.1, +5.0; standard errors 1.2-1.5). The 8+ N·m
   pendulums still do worse with the larger shift (seed 707 CaDM down 0.782 to 0.750, gym
   0.903 to 0.863); the weight gate ``embedding_shift_heavy_gravity=4.8`` (the default since
   2026-12-22, with the terminal energy term below) gives them 0.1 (seed 707 down
   0.955 / 0.974 / -367.6, gym 0.976 / 0.976 / -280.7; seed 808 down 0.946 / 0.958 / -365.5).
   At N = 10,000 (seed 0) against 0.1: down 93.6 / 95.8 % / -370.5 to 94.8 / 95.9 % / -367.9,
   gym 97.5 / 97.0 % / -282.3 to 97.4 / 96.7 % / -281.3 (README, Measured).
   **Terminal energy term** (``terminal_energy_weight=50``, the default since 2026-12-22 with
   the weight gate; 0: off): the planned
   cost adds ``w · h(z_H)²``, the squared energy deficit of the plan's last decoded state
   (``h = θ̇²/(2a) + cos θ - 1``, :func:`vcnode.mpc.cost.energy_deficit`, linearised and merged
   into the Riccati terminal, :func:`vcnode.mpc.cost.add_energy_terminal`), for instances more
   than 0.2 rad from upright (``terminal_energy_max_cos``). ``a`` is the gravity acceleration
   the model identified from the episode's first window
   (:func:`vcnode.mpc.heaviness.identified_gravity_acceleration`; from hanging down, 300
   instances of seed 777, its ratio to the true ``3g/(2l)`` had median 0.98, 10th-90th
   percentiles 0.86-1.03): a value past the horizon from the learned model alone. Why: a
   swing of a 6-7 N·m pendulum that arrives a little short was given up by the planner (it
   turned the torque round at θ ≈ -0.7 rad, θ̇ ≈ 0.5 rad/s, to start another swing) where
   energy shaping with the true parameters, arriving with more energy (median deficit at
   π/3 of -0.16 against -0.29), caught it. On 1000 development instances (CaDM / strict /
   return) it was a tie: with weight 20 seed 707 down 0.951 / 0.971 / -368.9 to 0.952 / 0.968
   / -369.0, gym 0.971 / 0.971 / -282.9 to 0.972 / 0.972 / -282.8; 50 down 0.955 / 0.971 /
   -369.4. On top of the weight gate (50): seed 707 down 0.955 / 0.974 / -367.6 to 0.957 /
   0.972 / -367.3, gym 0.976 / 0.976 / -280.7 to 0.974 / 0.976 / -281.9, seed 808 down 0.946
   / 0.958 / -365.5 to 0.950 / 0.961 / -365.3: the 8+ N·m pendulums gained (CaDM 0.766 to
   0.790 and 0.654 to 0.710 from hanging down), the 6-8 N·m ones lost a little (0.929 to 0.918,
   0.920 to 0.909); 100 instead of 50 (with the gate) tied (0.960 / 0.974 / -368.7, 0.976 /
   0.977 / -282.3, 0.948 / 0.961 / -365.3). At N = 10,000 (seed 0) the gate and the term together, against the shift
   alone (the default before): down 94.8 / 95.9 % / -367.9 to 95.2 / 96.4 % / -366.3 (the gate
   alone 95.1 / 96.3 % / -366.6), gym 97.4 / 96.7 % / -281.3 to 97.7 / 97.0 % / -281.6; so both
   are the default (README, Measured).
   **Pump cap** (``pump_cap=0.1``, the default since 2026-12-22; inf: off): after the plan, a first control that would add
   energy (``u · θ̇ > 0``) is set to 0 when the observed ``h = θ̇²/(2a) + cos θ - 1`` (``a``
   as for the terminal energy term) is above the cap and cos θ ≤ ``pump_cap_max_cos`` (0.98):
   energy shaping's saturation, applied to the applied torque only
   (:mod:`vcnode.mpc.pump_cap`). Why: in the 6.5-7 N·m pendulums from hanging down that
   energy shaping caught and this controller did not (N = 10,000, seed 0), the planner pumped
   the second swing to ``h`` ≈ 0.87 (median; energy shaping stayed below 0.14) and the
   pendulum went over the top. On the 860 pendulums of m·g·l/2 ≥ 6 N·m among 3000 instances
   of seed 909, hanging down (CaDM / strict / return): off 0.864 / 0.945 / -538.2, cap 0.3
   0.879 / 0.950 / -535.6, 0.1 0.886 / 0.957 / -533.6, 0.0 0.884 / 0.957 / -533.9; with 0.1
   20 instances passed CaDM's rule only with the cap, 1 only without (6.5-7 N·m 0.919 to
   0.959, 7-7.5 N·m 0.894 to 0.965, 9+ N·m 0.614 to 0.641). On the 1000 development
   instances of seed 707, hanging down: 0.957 / 0.972 / -367.3 to 0.964 / 0.976 / -366.0.
   At N = 10,000 (seed 0) against the defaults before: down 95.2 / 96.4 % / -366.3 to 96.0 /
   97.1 % / -364.4 (90 instances pass CaDM's rule only with the cap, 7 only without; paired
   return +1.9 ± 0.2), gym 97.7 / 97.0 % / -281.6 to 97.9 / 96.9 % / -281.6 (README, Measured).
   **Move suppression while held** (optional since the fifth-stage model, off by default:
   ``held_move_weight`` 0.01, ``held_move_chatter`` 2 N·m; measured with ``ft1``):
   short, light pendulums (l ≈ 0.45 m: fast dynamics, high torque gain) were held near
   upright by a torque flipping between about ±2 N·m every step, a period-two limit cycle
   that fails the strict rule (|θ̇| up to 0.8 rad/s). Once an instance in the offset
   correction's region shows it (mean |Δu| of its last torques ≥ 2 N·m), a weight 0.01 on
   ``(u_k - u_{k-1})²`` is added to its QP (:func:`vcnode.mpc.cost.move_terms`) and kept
   while it stays there. On the 2000 fresh instances of seed 2026 the strict success went
   from 87.2 to 89.4 % (gym) and 84.9 to 86.8 % (down), the light pendulums' from 91 to 96 %,
   CaDM unchanged (87.5 to 87.3 %, 84.7 to 84.7 %). Suppressed wherever held (no chatter
   gate) the heavy pendulums fell instead (development set, gym starts: 0.77 CaDM against
   0.91). The fifth-stage model barely chatters, and with it the suppression, switched on
   during the catch and latched, held pendulums still but off upright (|θ| ≈ 0.15 rad): on
   1000 development instances (seed 404) turning it off took the strict success from 0.931
   to 0.954 (gym) and 0.926 to 0.949 (down), CaDM 0.963 to 0.960 and 0.930 to 0.927; a lower
   gate (1 or 0.5 N·m) made it worse (strict 0.925, 0.890 from gym);
4. apply the first control. A failed step (identification error, non-finite model, solver
   status other than solved) applies the QP's safe action (previous plan shifted, else 0)
   and is reported in ``info``; it never raises.

Interface shared by all controllers (see :mod:`vcnode.mpc.closed_loop`):
``act_batch(obs_history (E,N,dx), u_history (E,N,du), obs (E,dx)) -> (u (E,du), info)``
and the single-instance ``act(obs_history (N,dx), u_history (N,du), obs (dx,)) -> (u (du,), info)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields
from typing import Protocol

import numpy as np

from vcnode.mpc.embedding_shift import embedding_shift_for
from vcnode.mpc.cost import LatentCost, decoded_target, latent_box, lift_cost, round_trip_target
from vcnode.mpc.heaviness import identified_gravity_acceleration, identified_gravity_torque
from vcnode.mpc.pump_cap import cap_pumping
from vcnode.mpc.qp import LatentQP, QPSettings
from vcnode.mpc.sqp import SQP_STARTS, SQPPlanner, no_plan, rollout


class IdentifyingModel(Protocol):
    """What the controller needs from :class:`vcnode.models.predictor.Predictor`."""

    latent_dim: int

    def identify(self, x_hist: np.ndarray, u_hist: np.ndarray, d_shift: np.ndarray | None = None): ...

    def encode(self, x: np.ndarray) -> np.ndarray: ...

    def decode(self, z: np.ndarray) -> np.ndarray: ...

    def decoder_jacobian(self, z: np.ndarray) -> np.ndarray: ...

    def decode_with_jacobian(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class LatentMPCConfig:
    """Settings of :class:`LatentMPCController`."""

    #: MPC horizon in control steps (the paper: 24)
    horizon: int = 24
    #: history length used for identification (the model's context: 30)
    history: int = 30
    #: "gauss_newton": the task cost re-linearised every step along the model's predicted
    #: trajectory (:func:`vcnode.mpc.cost.gauss_newton_factors`); "fixed": one lifted
    #: quadratic (``cost_method``) for the whole episode
    cost_mode: str = "gauss_newton"
    #: weight of θ̇² in the planned stage cost of "gauss_newton" mode (the task's is 0.1; see
    #: the module docstring: 0.035 plans faster swings and was measured better on both
    #: success rules)
    speed_weight: float = 0.035
    #: re-linearise-and-solve rounds per step in "gauss_newton" mode (1: real-time iteration;
    #: 2 and then 3 measured better on heavy pendulums, see the module docstring)
    sqp_iterations: int = 3
    #: fixed lifting, see :func:`vcnode.mpc.cost.lift_cost`: "jacobian" or "fit"
    cost_method: str = "jacobian"
    #: relative ridge added to the lifted Q
    ridge: float = 1e-3
    #: terminal cost: LQR cost-to-go over 2^doublings steps of the identified system past the
    #: horizon (0: Qf = Q; 4: 16 steps)
    terminal_doublings: int = 4
    #: persistent-excitation gate: when the context's excitation (see
    #: :func:`context_excitation`) is below this, the instance keeps the model identified
    #: from its last informative context (a still pendulum's window identifies nothing);
    #: 0 disables the gate
    min_excitation: float = 0.1
    #: offset-free correction: fitted to the model's one-step latent residuals over the last
    #: this-many observed transitions (0 disables)
    offset_steps: int = 5
    #: ... applied only where every one of those observations and the current one has cos θ
    #: at least this (|θ| < 0.2 rad: near upright, where a model error shows as a held
    #: offset; while swinging the residual is state-dependent and its mean misleads)
    offset_min_cos: float = 0.98
    #: ... and |θ̇| at most this (rad/s): a swing passing through upright is not a held offset
    offset_max_speed: float = 1.0
    #: what the correction estimates: "input" (one torque bias d̂ per instance, the
    #: least-squares fit of ``z_{j+1} ≈ A z_j + B (u_j + d̂) + o``; ``B d̂`` is added to the
    #: offset) or "latent" (the mean latent residual itself, nz numbers)
    offset_model: str = "input"
    #: zero of the Gauss–Newton residual: "target" (the autoencoder's round-trip error at the
    #: target, :func:`vcnode.mpc.cost.decoded_target`) or "held" (for instances held near
    #: upright, the offset correction's region, the error at the current state,
    #: :func:`vcnode.mpc.cost.round_trip_target`). See the module docstring
    round_trip: str = "held"
    #: move suppression for instances held near upright (the offset correction's gate): a
    #: weight on ``(u_k - u_{k-1})²`` (N·m)² over the plan, ``u_{-1}`` the torque applied
    #: last (:func:`vcnode.mpc.cost.move_terms`); 0 disables (the default since the
    #: fifth-stage model). Under ``ft1`` short, light pendulums (fast dynamics, high gain)
    #: settle into a ±2 N·m period-two chatter there, which 0.01 removes; the fifth-stage
    #: model does not chatter so, and 0.01 held such pendulums off upright instead
    held_move_weight: float = 0.0
    #: ... only where the torque chatters: the mean |u_j - u_{j-1}| over the last
    #: ``offset_steps`` steps of applied torque is at least this (N·m; 0: wherever held), and from
    #: then on while held. Heavy pendulums held near upright need their torque to move fast
    #: (suppressed wherever held, the development set's CaDM success fell from 0.91 to 0.77),
    #: light ones chatter
    held_move_chatter: float = 2.0
    #: integral action while held: for instances in the offset correction's region the model
    #: gets a further torque bias ``held_integral_gain · Σ θ`` (N·m; ``Σ θ`` the sum of the
    #: angles observed since the instance entered the region, rad, reset when it leaves):
    #: ``B`` times it is added to the offset. A pendulum held still off upright, by a model
    #: error that the correction's one fitted torque does not remove, is walked back to it.
    #: 0 disables (see the module docstring for what it measured)
    held_integral_gain: float = 0.2
    #: ... the largest bias it adds (N·m; the sum is clipped there: no wind-up)
    held_integral_limit: float = 1.0
    #: the plans each step's SQP starts from, comma-separated: "shifted" (the previous plan
    #: shifted by one step, always first), "high" / "low" (the constant torque u_high /
    #: u_low), "zero". With more than one, each start runs all ``sqp_iterations`` and the
    #: plan of least planned cost (:meth:`vcnode.mpc.sqp.SQPPlanner.plan_cost`) is applied.
    #: The default since 2026-12-17 (with ``sqp_starts_max_cos=0.98``): multi-start while
    #: the pendulum is more than 0.2 rad from upright; "shifted" alone is the earlier default
    sqp_starts: str = "shifted,high,low"
    #: ... the further starts only for instances whose current cos θ is at most this
    #: (0.98: away from upright, |θ| > 0.2 rad, the steps where other starts win; 0: below
    #: horizontal; 1: always)
    sqp_starts_max_cos: float = 0.98
    #: planned torque authority on the approach: the identified ``B`` is scaled by this for
    #: the instances with ``swing_torque_min_cos < cos θ ≤ swing_torque_max_cos`` (above
    #: horizontal, more than 0.2 rad from upright; 1: off). The model credits the torque there
    #: with more effect than it has and lags the true pendulum on its way up, so the unscaled
    #: planner arrives too fast; see the module docstring. The default since 2026-12-21
    swing_torque_scale: float = 0.7
    #: ... (cos θ)
    swing_torque_max_cos: float = 0.98
    #: ... and above this (cos θ; -1: everywhere below ``swing_torque_max_cos``)
    swing_torque_min_cos: float = 0.0
    #: ... and only for the instances whose identified gravity torque (N·m; the model's own
    #: one-step response at horizontal, :func:`vcnode.mpc.heaviness.identified_gravity_torque`,
    #: from the episode's first window, as the planner identifies it: with ``embedding_shift``
    #: on, shifted; 3.2 was chosen without the shift) is at least this (0: whatever the weight)
    swing_torque_min_gravity: float = 0.0
    #: embedding shift on the swing: for instances whose window's last observation has cos θ
    #: at most the calibration's ``max_cos`` (away from upright), the identified embedding is
    #: moved by this fraction of ``held - away``, the way it moves from a swing to a hold
    #: (:mod:`vcnode.mpc.embedding_shift`; needs the model's ``embedding_calibration.json``).
    #: 0: off. On by default since 2026-12-21 (0.1; 0.2 since 2026-12-22), see the module docstring
    embedding_shift: float = 0.2
    #: ... not for windows that end at rest near upright: cos θ at least
    #: ``embedding_shift_rest_cos`` and |θ̇| at most this (rad/s; 0: off). With 0.2 and no
    #: exemption, pendulums stopped at 0.21-0.24 rad, just outside the shift's boundary
    embedding_shift_rest_speed: float = 0.5
    #: ... (cos θ)
    embedding_shift_rest_cos: float = 0.9
    #: ... but by ``embedding_shift_heavy`` instead for the instances whose identified gravity
    #: torque (N·m, :func:`vcnode.mpc.heaviness.identified_gravity_torque`, from the episode's
    #: first window identified with the ``embedding_shift_heavy`` shift) is at least this
    #: (0: off, every instance gets ``embedding_shift``). With it on, ``swing_torque_min_gravity``
    #: reads the same weight. 4.8 the default since 2026-12-22 (with ``terminal_energy_weight``)
    embedding_shift_heavy_gravity: float = 4.8
    #: ... (fraction of ``held - away``)
    embedding_shift_heavy: float = 0.1
    #: terminal energy term: the planned cost adds this times the squared energy deficit of the
    #: plan's last state, ``h = θ̇²/(2a) + cos θ - 1`` of the decoded z_H
    #: (:func:`vcnode.mpc.cost.energy_deficit`), with ``a`` the gravity acceleration the model
    #: identified from the episode's first window
    #: (:func:`vcnode.mpc.heaviness.identified_gravity_acceleration`): a value past the horizon
    #: that rewards pumping energy, from the learned model alone. 0: off; 50 the default since
    #: 2026-12-22 (with the weight gate ``embedding_shift_heavy_gravity=4.8``), see the module docstring
    terminal_energy_weight: float = 50.0
    #: ... only for instances whose current cos θ is at most this (away from upright, where the
    #: Riccati terminal alone catches the pendulum); "gauss_newton" cost mode only
    terminal_energy_max_cos: float = 0.98
    #: energy cap on the applied torque (:mod:`vcnode.mpc.pump_cap`): a first control that
    #: would add energy (``u · θ̇ > 0``) is set to 0 where the observed ``θ̇²/(2a) + cos θ - 1``
    #: (``a`` identified as for ``terminal_energy_weight``) is above this; inf: off (the
    #: default since 2026-12-22: 0.1)
    pump_cap: float = 0.1
    #: ... only for instances whose current cos θ is at most this
    pump_cap_max_cos: float = 0.98
    #: bound the latent states by the encoder's range over admissible states
    state_bounds: bool = False
    u_low: float = -2.0
    u_high: float = 2.0
    #: instances condensed together (memory: chunk · (H·nz)·(H·nu) floats)
    chunk: int = 512
    qp: QPSettings = field(default_factory=QPSettings)

    def __post_init__(self) -> None:
        if self.cost_mode not in ("gauss_newton", "fixed"):
            raise ValueError(f"cost_mode must be 'gauss_newton' or 'fixed', got {self.cost_mode!r}")
        if self.round_trip not in ("target", "held"):
            raise ValueError(f"round_trip must be 'target' or 'held', got {self.round_trip!r}")
        if self.offset_model not in ("input", "latent"):
            raise ValueError(f"offset_model must be 'input' or 'latent', got {self.offset_model!r}")
        if self.sqp_iterations < 1 or self.horizon < 1 or self.history < 1:
            raise ValueError("horizon, history and sqp_iterations must be at least 1")
        starts = self.sqp_starts.split(",")
        if starts[0] != "shifted" or len(set(starts)) != len(starts) or not set(starts) <= set(SQP_STARTS):
            raise ValueError(f"sqp_starts must be 'shifted' followed by distinct names from {', '.join(SQP_STARTS[1:])}, "
                             f"comma-separated; got {self.sqp_starts!r}")
        if not (self.held_move_weight >= 0 and self.held_move_chatter >= 0):
            raise ValueError(f"held_move_weight and held_move_chatter must be at least 0, got "
                             f"{self.held_move_weight}, {self.held_move_chatter}")
        if not (self.held_integral_gain >= 0 and self.held_integral_limit >= 0):
            raise ValueError(f"held_integral_gain and held_integral_limit must be at least 0, got "
                             f"{self.held_integral_gain}, {self.held_integral_limit}")
        if not self.speed_weight > 0:
            raise ValueError(f"speed_weight must be positive, got {self.speed_weight}")
        if not self.swing_torque_scale > 0:
            raise ValueError(f"swing_torque_scale must be positive, got {self.swing_torque_scale}")
        if not np.isfinite(self.embedding_shift):
            raise ValueError(f"embedding_shift must be finite, got {self.embedding_shift}")
        if not (self.embedding_shift_rest_speed >= 0 and -1 <= self.embedding_shift_rest_cos <= 1):
            raise ValueError(f"embedding_shift_rest_speed must be at least 0 and embedding_shift_rest_cos in [-1, 1], "
                             f"got {self.embedding_shift_rest_speed}, {self.embedding_shift_rest_cos}")
        if not (np.isfinite(self.embedding_shift_heavy) and self.embedding_shift_heavy_gravity >= 0):
            raise ValueError(f"embedding_shift_heavy must be finite and embedding_shift_heavy_gravity at least 0, got "
                             f"{self.embedding_shift_heavy}, {self.embedding_shift_heavy_gravity}")
        if not (self.terminal_energy_weight >= 0 and np.isfinite(self.terminal_energy_weight)):
            raise ValueError(f"terminal_energy_weight must be finite and at least 0, got {self.terminal_energy_weight}")
        if np.isnan(self.pump_cap) or not -1 <= self.pump_cap_max_cos <= 1:
            raise ValueError(f"pump_cap must not be NaN and pump_cap_max_cos must be in [-1, 1], got "
                             f"{self.pump_cap}, {self.pump_cap_max_cos}")
        if not self.swing_torque_min_gravity >= 0:
            raise ValueError(f"swing_torque_min_gravity must be at least 0, got {self.swing_torque_min_gravity}")


def mpc_config(settings: dict, **fixed) -> LatentMPCConfig:
    """:class:`LatentMPCConfig` with ``settings`` (name -> int, float, bool or str, e.g. from
    ``--mpc NAME=VALUE``) and the caller's ``fixed`` fields (e.g. ``horizon``, ``history``)
    over the defaults; raises ``ValueError`` naming an unknown, badly typed or fixed setting."""
    clash = sorted(set(settings) & set(fixed))
    if clash:
        raise ValueError(f"MPC setting {clash[0]} is set by the command itself ({fixed[clash[0]]}), not by --mpc")
    kinds = {f.name: f.type for f in fields(LatentMPCConfig) if f.type in ("int", "float", "str", "bool")}
    for key, value in settings.items():
        if key not in kinds:
            raise ValueError(f"unknown MPC setting {key!r}; choose from {', '.join(sorted(kinds))}")
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = {"int": number and float(value).is_integer(), "float": number, "bool": isinstance(value, bool),
              "str": isinstance(value, str)}[kinds[key]]
        if not ok:
            raise ValueError(f"MPC setting {key} must be {kinds[key]}, got {value!r}")
    typed = {k: int(v) if kinds[k] == "int" else float(v) if kinds[k] == "float" else v for k, v in settings.items()}
    try:
        return LatentMPCConfig(**typed, **fixed)
    except ValueError as exc:
        raise ValueError(f"bad MPC settings: {exc}") from None


@dataclass
class StepInfo:
    """Per-step diagnostics of a batch of E instances.

    ``identify_s``: wall time of the one batched identification call (s);
    ``qp_s (E,)``: per-instance QP time (its share of batched condensing + OSQP), s;
    ``solve_s (E,)``: mean time of one OSQP solve of the step (NaN where none ran), s;
    ``solved``, ``used_safe_action (E,)`` bool; ``status`` list of E strings;
    ``plan (E, H, nu)`` planned torques; ``z_pred (E, H, nz)`` predicted latents z_1..z_H;
    ``reused_model (E,)`` instances whose context was not informative (kept model used)."""

    identify_s: float
    qp_s: np.ndarray
    solve_s: np.ndarray
    solved: np.ndarray
    used_safe_action: np.ndarray
    status: list[str]
    plan: np.ndarray
    z_pred: np.ndarray
    reused_model: np.ndarray


def context_excitation(obs_history: np.ndarray, u_history: np.ndarray) -> np.ndarray:
    """How much a context window moves, per instance: ``sqrt(Σ_d var_t x_d) + sqrt(Σ_d var_t u_d)``
    over the window (raw units), shape (E,). Zero for a constant window."""
    x = np.asarray(obs_history, dtype=np.float64)
    u = np.asarray(u_history, dtype=np.float64)
    return np.sqrt(x.var(axis=1).sum(axis=-1)) + np.sqrt(u.var(axis=1).sum(axis=-1))


class LatentMPCController:
    """Receding-horizon MPC in the latent space of a loaded VCNODE ``Predictor``."""

    name = "vcnode"
    needs_history = True

    def __init__(self, model: IdentifyingModel, config: LatentMPCConfig | None = None) -> None:
        self.model = model
        self.config = cfg = config or LatentMPCConfig()
        self.cost: LatentCost = lift_cost(model, method=cfg.cost_method, ridge=cfg.ridge)
        self.nz = self.cost.nz
        self.nu = 1
        self.qp = LatentQP(self.nz, self.nu, cfg.horizon, cfg.u_low, cfg.u_high, settings=cfg.qp)
        self.z_bounds = latent_box(model) if cfg.state_bounds else (None, None)
        self.planner = SQPPlanner(model, self.cost, self.qp, cfg, self.z_bounds)
        #: windows ``x_hist (E, N, 3)`` -> ``d_shift (E, emb)`` for identify; None when ``embedding_shift`` is 0
        self.shift = embedding_shift_for(model, cfg.embedding_shift, cfg.embedding_shift_rest_speed,
                                         cfg.embedding_shift_rest_cos)
        #: zero of the Gauss–Newton residual, see :func:`vcnode.mpc.cost.decoded_target`
        self.gn_target = decoded_target(model)
        self.plans: np.ndarray | None = None  # (E, H, nu), NaN rows = no previous plan
        self.models: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # kept (A, B, o)
        #: (E,) instances whose move suppression is on (``held_move_chatter``; stays on while held)
        self.suppressing: np.ndarray | None = None
        #: (E,) sum of the angles observed while held (rad), see ``held_integral_gain``
        self.held_theta_sum: np.ndarray | None = None
        #: (E,) identified gravity torque (N·m) from each episode's first window, see ``swing_torque_min_gravity``
        self.weight: np.ndarray | None = None
        #: (E,) identified gravity acceleration (rad/s²) from each episode's first window, see ``terminal_energy_weight``
        self.accel: np.ndarray | None = None

    def reset(self, n: int | None = None) -> None:
        """Forget previous plans and kept models (start of new episodes)."""
        self.plans = None if n is None else np.full((n, self.config.horizon, self.nu), np.nan)
        self.models = None
        self.suppressing = None
        self.held_theta_sum = None
        self.weight = None
        self.accel = None

    # ------------------------------------------------------------------ batched
    def act_batch(
        self, obs_history: np.ndarray, u_history: np.ndarray, obs: np.ndarray
    ) -> tuple[np.ndarray, StepInfo]:
        """First controls ``(E, 1)`` for ``obs_history (E,N,3)``, ``u_history (E,N,1)`` (the
        last N = 30 observed pairs, ``u_history[:, k]`` applied at ``obs_history[:, k]``) and
        the current ``obs (E,3)``, all raw. Never raises for numerical failures."""
        cfg = self.config
        H, nz, nu = cfg.horizon, self.nz, self.nu
        obs = np.asarray(obs, dtype=np.float64)
        E = len(obs)
        if self.plans is None or len(self.plans) != E:
            self.plans = np.full((E, H, nu), np.nan)
        plans = np.empty((E, H, nu))
        z_pred = np.full((E, H, nz), np.nan)
        qp_s = np.zeros(E)
        osqp_s, n_solves = np.zeros(E), np.zeros(E)
        solved = np.zeros(E, dtype=bool)
        status = ["not_run"] * E

        t0 = time.perf_counter()
        try:
            xh = np.asarray(obs_history, dtype=np.float64)
            uh = np.asarray(u_history, dtype=np.float64)
            if xh.ndim != 3 or uh.ndim != 3 or len(xh) != E or len(uh) != E:
                raise ValueError(f"expected obs_history (E,N,dx), u_history (E,N,du) with E={E}; "
                                 f"got {xh.shape}, {uh.shape}")
            # instances with non-finite inputs never reach the model (its eigenvalue routine
            # crashes the process on NaN): their model stays NaN and they take the safe action
            ok = np.all(np.isfinite(xh), axis=(1, 2)) & np.all(np.isfinite(uh), axis=(1, 2)) & np.all(np.isfinite(obs), axis=1)
            A = np.full((E, nz, nz), np.nan)
            B = np.full((E, nz, nu), np.nan)
            o = np.full((E, nz), np.nan)
            z0 = np.full((E, nz), np.nan)
            if ok.any():
                if self.shift is None:
                    ident = self.model.identify(xh[ok], uh[ok])
                else:
                    fractions = self._shift_fractions(xh, uh, ok)
                    ident = self.model.identify(xh[ok], uh[ok], d_shift=self.shift(
                        xh[ok], None if fractions is None else fractions[ok]))
                A[ok] = np.asarray(ident.A_d, dtype=np.float64)
                B[ok] = np.asarray(ident.B_d, dtype=np.float64)
                o[ok] = np.asarray(ident.o_d, dtype=np.float64)
                z0[ok] = np.asarray(self.model.encode(obs[ok]), dtype=np.float64)
            A, B, o, reused = self._gate(obs_history, u_history, A, B, o)
            if cfg.swing_torque_scale != 1.0 and cfg.swing_torque_min_gravity > 0:
                self._identified_weight(A, B, o)  # before the offset corrections move o
            if cfg.terminal_energy_weight > 0 or cfg.pump_cap < np.inf:
                self._identified_accel(A, o)
            # held near upright: the current and the last offset_steps observations
            recent = np.concatenate([xh[:, xh.shape[1] - min(cfg.offset_steps, xh.shape[1]):], obs[:, None]], axis=1)
            near = np.all((recent[..., 0] >= cfg.offset_min_cos) & (np.abs(recent[..., -1]) <= cfg.offset_max_speed), axis=1)
            if cfg.offset_steps > 0 and near.any():  # only the instances held near upright pay for it
                o = o.copy()
                o[near] += self._offset_correction(xh[near], uh[near], obs[near], A[near], B[near], o[near])
            if cfg.held_integral_gain > 0:
                o = o + np.einsum("eij,ej->ei", B, self._integral_torque(obs, near))
            error = None
        except Exception as exc:  # noqa: BLE001 - the control loop must keep running
            error = f"identify_error: {type(exc).__name__}: {exc}"
        identify_s = time.perf_counter() - t0

        if error is not None:
            reused = np.zeros(E, dtype=bool)
            for i in range(E):
                plans[i] = self.qp.safe_plan(no_plan(self._previous(i), H, nu))
                status[i] = error
        else:
            target = np.broadcast_to(self.gn_target, (E, 2)).copy()
            suppress = near.copy()
            if cfg.held_move_chatter > 0:
                # switched on by chatter while held, and kept on until the instance leaves the
                # held region (else the suppression stops the chatter, lets go, and it returns)
                k = max(2, min(cfg.offset_steps, uh.shape[1]) + 1)
                swing = np.abs(np.diff(uh[:, -k:], axis=1)).sum(axis=-1).mean(axis=1)
                was = self.suppressing if self.suppressing is not None and len(self.suppressing) == E else np.zeros(E, bool)
                suppress &= was | (swing >= cfg.held_move_chatter)
                self.suppressing = suppress
            if cfg.round_trip == "held" and near.any():
                target[near] = round_trip_target(self.model, obs[near])
            if cfg.swing_torque_scale != 1.0:  # planned authority on the approach
                swinging = (obs[:, 0] <= cfg.swing_torque_max_cos) & (obs[:, 0] > cfg.swing_torque_min_cos)
                if cfg.swing_torque_min_gravity > 0:
                    swinging &= self.weight >= cfg.swing_torque_min_gravity
                B = B * np.where(swinging, cfg.swing_torque_scale, 1.0)[:, None, None]
            for lo in range(0, E, cfg.chunk):
                sl = slice(lo, min(E, lo + cfg.chunk))
                tc = time.perf_counter()
                finite = (
                    np.all(np.isfinite(A[sl]), axis=(1, 2))
                    & np.all(np.isfinite(B[sl]), axis=(1, 2))
                    & np.all(np.isfinite(o[sl]), axis=1)
                    & np.all(np.isfinite(z0[sl]), axis=1)
                )
                Ac = np.where(finite[:, None, None], A[sl], 0.0)
                Bc = np.where(finite[:, None, None], B[sl], 0.0)
                oc = np.where(finite[:, None], o[sl], 0.0)
                zc = np.where(finite[:, None], z0[sl], 0.0)
                prev = [self._previous(i) for i in range(sl.start, sl.stop)]
                shifted = np.stack([self.qp.safe_plan(no_plan(p_, H, nu)) for p_ in prev])
                qp_s[sl] += (time.perf_counter() - tc) / (sl.stop - sl.start)
                move = None
                if cfg.held_move_weight > 0 and suppress[sl].any():
                    move = (cfg.held_move_weight * suppress[sl], np.nan_to_num(uh[sl, -1]))
                energy = None
                if cfg.terminal_energy_weight > 0:
                    away = (obs[sl, 0] <= cfg.terminal_energy_max_cos) & np.isfinite(self.accel[sl])
                    energy = (cfg.terminal_energy_weight * away, np.where(away, self.accel[sl], 1.0))
                best = self.planner.plan(Ac, Bc, oc, zc, target[sl], shifted, prev, finite,
                                         explore=obs[sl, 0] <= cfg.sqp_starts_max_cos, move=move, energy=energy)
                plans[sl], solved[sl], status[sl] = best.u, best.solved, best.status
                qp_s[sl] += best.qp_s
                osqp_s[sl] += best.osqp_s
                n_solves[sl] += best.n_solves
            if cfg.pump_cap < np.inf:
                plans[:, 0], _ = cap_pumping(plans[:, 0], obs, self.accel, cfg.pump_cap, cfg.pump_cap_max_cos)
            # predicted latents of the plans under each instance's model (batched rollout)
            z_pred = rollout(A, B, o, z0, plans)
        # failed instances hold their safe plan (the previous one shifted), so repeated
        # failures keep shifting it
        self.plans = plans
        u = plans[:, 0, :].copy()
        info = StepInfo(
            identify_s=identify_s, qp_s=qp_s, solve_s=np.where(n_solves > 0, osqp_s / np.maximum(n_solves, 1), np.nan),
            solved=solved, used_safe_action=~solved,
            status=status, plan=plans, z_pred=z_pred, reused_model=reused,
        )
        return u, info

    def _integral_torque(self, obs: np.ndarray, near: np.ndarray) -> np.ndarray:
        """The integral action's torque bias (E, nu), N·m: ``held_integral_gain`` times the sum
        of the angles of ``obs (E, 3)`` over the consecutive steps that ``near (E,)`` has held
        (clipped to ``held_integral_limit``); zero elsewhere."""
        cfg = self.config
        E = len(obs)
        was = self.held_theta_sum if self.held_theta_sum is not None and len(self.held_theta_sum) == E else np.zeros(E)
        theta = np.arctan2(obs[:, 1], obs[:, 0])
        cap = cfg.held_integral_limit / cfg.held_integral_gain
        total = np.where(near & np.isfinite(theta), np.clip(was + theta, -cap, cap), 0.0)
        self.held_theta_sum = total
        return np.repeat((cfg.held_integral_gain * total)[:, None], self.nu, axis=1)

    def _offset_correction(self, xh, uh, obs, A, B, o) -> np.ndarray:
        """The offset correction (E,nz) from the model's mean latent one-step residual
        ``z_{j+1} - (A z_j + B u_j + o)`` over the last ``offset_steps`` observed transitions
        (the last one ends at ``obs``): ``B d̂`` with ``d̂`` its least-squares torque bias
        (``offset_model="input"``) or the residual itself (``"latent"``); zero where
        unavailable."""
        k = min(self.config.offset_steps, xh.shape[1])
        E, nz = o.shape
        if k <= 0:
            return np.zeros((E, nz))
        x_seq = np.concatenate([xh[:, -k:], obs[:, None]], axis=1)  # (E, k+1, dx)
        ok = np.all(np.isfinite(x_seq), axis=(1, 2)) & np.all(np.isfinite(A), axis=(1, 2))
        d = np.zeros((E, nz))
        if not ok.any():
            return d
        z = np.asarray(self.model.encode(x_seq[ok]), dtype=np.float64)  # (e, k+1, nz)
        u = uh[ok, -k:]
        pred = np.einsum("eij,ekj->eki", A[ok], z[:, :-1]) + np.einsum("eij,ekj->eki", B[ok], u) + o[ok, None]
        residual = (z[:, 1:] - pred).mean(axis=1)  # (e, nz)
        if self.config.offset_model == "input":
            b = B[ok]  # (e, nz, nu): least squares of B d ≈ mean residual
            btb = np.einsum("eij,eik->ejk", b, b) + 1e-9 * np.eye(b.shape[-1])
            dhat = np.linalg.solve(btb, np.einsum("eij,ei->ej", b, residual)[..., None])[..., 0]  # (e, nu)
            d[ok] = np.einsum("eij,ej->ei", b, dhat)
        else:
            d[ok] = residual
        return d

    def _gate(self, obs_history, u_history, A, B, o):
        """Apply the persistent-excitation gate; returns the models to use and which
        instances reused their kept model (E,)."""
        E = len(A)
        finite = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(B), axis=(1, 2)) & np.all(np.isfinite(o), axis=1)
        if self.models is None or len(self.models[0]) != E:
            self.models = (A.copy(), B.copy(), o.copy())
            return A, B, o, np.zeros(E, dtype=bool)
        if self.config.min_excitation > 0:
            reuse = context_excitation(obs_history, u_history) < self.config.min_excitation
        else:
            reuse = np.zeros(E, dtype=bool)
        reuse &= np.all(np.isfinite(self.models[0]), axis=(1, 2))
        keep = ~reuse & finite
        kA, kB, ko = self.models
        kA[keep], kB[keep], ko[keep] = A[keep], B[keep], o[keep]
        A = np.where(reuse[:, None, None], kA, A)
        B = np.where(reuse[:, None, None], kB, B)
        o = np.where(reuse[:, None], ko, o)
        return A, B, o, reuse

    def _shift_fractions(self, xh: np.ndarray, uh: np.ndarray, ok: np.ndarray) -> np.ndarray | None:
        """``(E,)`` embedding-shift fraction of each instance (``embedding_shift``, or
        ``embedding_shift_heavy`` for those identified as heavy; see
        ``embedding_shift_heavy_gravity``); None without the weight gate (every instance gets
        ``embedding_shift``). An instance without a weight yet (its first window, ``ok``:
        finite) is identified once more, with the heavy shift, to read it."""
        cfg = self.config
        if cfg.embedding_shift_heavy_gravity <= 0:
            return None

        def weigh(todo):
            heavy = np.full(int(todo.sum()), cfg.embedding_shift_heavy)
            first = self.model.identify(xh[todo], uh[todo], d_shift=self.shift(xh[todo], heavy))
            return identified_gravity_torque(self.model, first.A_d, first.B_d, first.o_d, cfg.u_high)

        self.weight = _kept_first(self.weight, ok, weigh)
        return np.where(self.weight >= cfg.embedding_shift_heavy_gravity, cfg.embedding_shift_heavy, cfg.embedding_shift)

    def _identified_weight(self, A: np.ndarray, B: np.ndarray, o: np.ndarray) -> np.ndarray:
        """``(E,)`` identified gravity torque (N·m) of each instance, from its first finite
        identification in the episode (the excitation's window) and kept until :meth:`reset`;
        NaN until then. Later windows cover other parts of the swing and the local model's
        estimate wanders: in a probe (not shipped) of 12 pendulums of 5–6 N·m from hanging down
        (seed 606, the default controller, every 3rd step of 30–120) its 10th–90th percentiles
        over an episode were about 2.3–4.0, against 3.7–4.3 from the excitation's windows of
        that bin in ``benchmarks/bench_identified_weight.py``."""
        ready = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(B), axis=(1, 2)) & np.all(np.isfinite(o), axis=1)
        self.weight = _kept_first(self.weight, ready, lambda t: identified_gravity_torque(
            self.model, A[t], B[t], o[t], self.config.u_high))
        return self.weight

    def _identified_accel(self, A: np.ndarray, o: np.ndarray) -> np.ndarray:
        """``(E,)`` identified gravity acceleration (rad/s²) of each instance, from its first
        finite identification in the episode and kept until :meth:`reset`; NaN until then."""
        ready = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(o), axis=1)
        self.accel = _kept_first(self.accel, ready, lambda t: identified_gravity_acceleration(self.model, A[t], o[t]))
        return self.accel

    def _previous(self, i: int) -> np.ndarray | None:
        p = self.plans[i] if self.plans is not None and i < len(self.plans) else None
        return None if p is None or not np.all(np.isfinite(p)) else p

    # ------------------------------------------------------------------ single
    def act(self, obs_history: np.ndarray, u_history: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, dict]:
        """Single instance: ``obs_history (N,3)``, ``u_history (N,1)``, ``obs (3,)`` ->
        ``(u (1,), info)`` with info keys ``identify_s, qp_s, solved, used_safe_action,
        status, plan (H,1)``."""
        if self.plans is not None and len(self.plans) != 1:
            self.plans = None
        u, info = self.act_batch(np.asarray(obs_history)[None], np.asarray(u_history)[None], np.asarray(obs)[None])
        return u[0], {
            "identify_s": info.identify_s,
            "qp_s": float(info.qp_s[0]),
            "solved": bool(info.solved[0]),
            "used_safe_action": bool(info.used_safe_action[0]),
            "status": info.status[0],
            "plan": info.plan[0],
            "reused_model": bool(info.reused_model[0]),
        }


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


__all__ = ["LatentMPCConfig", "LatentMPCController", "StepInfo", "context_excitation", "mpc_config"]
