"""The explorer's two scenarios as plain calls: identify-and-predict, and MPC swing-up.

Used by the server (``app/``), ``vcnode-app record`` and notebooks alike; nothing here knows
about FastAPI or viser. Units: angles in rad, angular speed in rad/s, torque in N·m, time
in s; g in m/s², m in kg, l in m. Observations are ``(cos θ, sin θ, θ̇)``.

- :func:`run_identify` (:mod:`app.scenario.identify`): excite, identify, predict, eigenvalues
  and frequency, all draws seeded by ``seed`` only.
- :func:`run_mpc` (:mod:`app.scenario.swing_up`): the learned latent MPC swinging the
  pendulum up, every plan kept, each step streamed as it is computed.
- :func:`run_reference` (:mod:`app.scenario.reference`): the same task solved with the true
  dynamics (the iLQR reference of ``evaluate control`` on the true g, m, l, after the same
  excitation from the same start), what a perfect identification could achieve: the two
  returns side by side are the cost of identifying.

The cart-pole's counterparts (:func:`run_cartpole_identify`, :func:`run_cartpole_mpc`,
:func:`run_cartpole_reference`) live in the ``cartpole_*`` modules beside them: the same
experiments on Gymnasium's cart-pole (x in m, θ in rad, the force in N; 0.02 s steps).

What they share lives in :mod:`app.scenario.common` (constants, the simulator protocol, the
training range, angle and observation conversions) and :mod:`app.scenario.closed_loop` (the
episode's length and horizon, the simulator as the closed loop's system, the success rule).
"""

from app.scenario.cartpole_closed_loop import (
    CARTPOLE_EXCITATION_STEPS,
    CARTPOLE_MPC_HORIZON,
    CARTPOLE_MPC_STEPS,
    CARTPOLE_SUCCESS_RULE,
)
from app.scenario.cartpole_common import (
    CARTPOLE_NOMINAL,
    CARTPOLE_PARAMS,
    CARTPOLE_TRAINING_RANGE,
    CARTPOLE_UNITS,
    CartPoleSim,
    cartpole_in_training_range,
    pole_frequency,
)
from app.scenario.cartpole_identify import CartPoleIdentifyResult, cartpole_excitation, run_cartpole_identify
from app.scenario.cartpole_reference import REFERENCE_LABELS, REFERENCES, CartPoleReferenceResult, run_cartpole_reference
from app.scenario.cartpole_swing_up import (
    CartPoleMPCProgress,
    CartPoleMPCResult,
    cartpole_controller,
    run_cartpole_mpc,
)
from app.scenario.closed_loop import MPC_HORIZON, MPC_STEPS, SUCCESS_RULE, swing_up_success
from app.scenario.common import (
    HORIZON,
    NOMINAL,
    SOLVERS,
    TRAINING_RANGE,
    WINDOW,
    PendulumSim,
    in_training_range,
    observe,
    simulate,
)
from app.scenario.identify import IdentifyResult, excitation, run_identify
from app.scenario.reference import ReferenceResult, run_reference
from app.scenario.swing_up import (
    DEFAULT_EXCITATION_STEPS,
    MPCProgress,
    MPCResult,
    check_excitation_steps,
    run_mpc,
    swing_up_controller,
)

__all__ = [
    "CARTPOLE_EXCITATION_STEPS", "CARTPOLE_MPC_HORIZON", "CARTPOLE_MPC_STEPS", "CARTPOLE_NOMINAL", "CARTPOLE_PARAMS",
    "CARTPOLE_SUCCESS_RULE", "CARTPOLE_TRAINING_RANGE", "CARTPOLE_UNITS", "REFERENCES", "REFERENCE_LABELS",
    "CartPoleIdentifyResult", "CartPoleMPCProgress", "CartPoleMPCResult", "CartPoleReferenceResult", "CartPoleSim",
    "cartpole_controller", "cartpole_excitation", "cartpole_in_training_range", "pole_frequency",
    "run_cartpole_identify", "run_cartpole_mpc", "run_cartpole_reference",
    "DEFAULT_EXCITATION_STEPS", "HORIZON", "MPC_HORIZON", "MPC_STEPS", "NOMINAL", "SOLVERS", "SUCCESS_RULE",
    "TRAINING_RANGE", "WINDOW", "IdentifyResult", "MPCProgress", "MPCResult", "PendulumSim", "ReferenceResult",
    "check_excitation_steps", "excitation",
    "in_training_range", "observe", "run_identify", "run_mpc", "run_reference", "simulate", "swing_up_controller",
    "swing_up_success",
]
