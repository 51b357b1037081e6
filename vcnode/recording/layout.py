"""Where everything lives in a vcnode Rerun recording: entity paths and timelines, in one place.

Every ``log_*`` function of :mod:`vcnode.recording.log` writes only to the paths below and
the blueprint (:mod:`vcnode.recording.blueprint`) points its views at them, so a reader of a
``.rrd`` file (or a test) finds a quantity here by name.

Timelines (both Rerun *sequence* timelines, one tick = one control period ``dt``, 0.05 s for
the pendulum):

- ``step`` (:data:`STEP`): one identification run. Steps ``t0 .. t0+29`` are the 30 observed
  (x, u) pairs of the inference window, ``t0+30`` is the current state ``x0`` at which the
  prediction starts, ``t0+31 .. t0+60`` are the 30 predicted/true states after each future
  control (``u`` at step ``t`` produces the state at ``t+1``). ``t0`` is 0 for
  ``vcnode-app record``; a server recording several runs in one file gives each its own
  ``t0`` so the runs sit side by side on the axis.
- ``mpc_step`` (:data:`MPC_STEP`): the closed loop. Step ``k`` holds the state at which
  the controller acts, its plan and the torque it applies; step ``k+1`` holds the result.

Per-run data that does not change along a run (rod length, eigenvalues, parameters) is
logged at the run's first step (``t0`` or ``m0``), so it stays visible for the whole run and
a later run replaces it. Session-wide data is static.

==========================================  =====================  =========================  ==========
entity path                                 archetype              meaning                    timeline
==========================================  =====================  =========================  ==========
``/run/info``                               TextDocument (md)      run info + model card      static
``/run/params``                             AnyValues              g, m, l, seed, ... at open static
``/world``                                  ViewCoordinates        z up, right handed         static
``/world/pendulum/true``                    Transform3D            true rod pose (θ about +y) step
``/world/pendulum/true/rod``                Capsules3D             rod, length l (m)          step (t0)
``/world/pendulum/predicted``               Transform3D            prediction-mean pose       step
``/world/pendulum/predicted/rod``           Capsules3D             translucent twin           step (t0)
``/world/mpc/pendulum``                     Transform3D            closed-loop rod pose       mpc_step
``/world/mpc/pendulum/rod``                 Capsules3D             rod, length l (m)          mpc_step (m0)
``/world/mpc/plan``                         LineStrips3D           planned path of the tip    mpc_step
``/camera/image``                           EncodedImage (JPEG)    MuJoCo ``front`` camera    step
``/plots/theta/window``                     Scalars                θ (rad), inference window  step
``/plots/theta/truth``                      Scalars                true θ from x0 on          step
``/plots/theta/prediction/mean``            Scalars                predicted θ, mean          step
``/plots/theta/prediction/samples/k``       Scalars                predicted θ, sample k      step
``/plots/theta_dot/...``                    Scalars                the same for θ̇ (rad/s)     step
``/plots/torque/window``                    Scalars                applied torque (N·m)       step
``/plots/torque/future``                    Scalars                future controls (N·m)      step
``/identify/params``                        AnyValues              g, m, l, ω true/identified step (t0)
``/identify/timings``                       AnyValues              ms per stage               step (t0)
``/eigenvalues/unit_circle``                LineStrips2D           |λ| = 1                    static
``/eigenvalues/identified``                 Points2D               λ of A_d (re, im)          step (t0)
``/eigenvalues/samples``                    Points2D               λ of posterior samples     step (t0)
``/eigenvalues/reference``                  Points2D               exp(±i ω_true dt)          step (t0)
``/plots/mpc/theta``                        Scalars                closed-loop θ (rad)        mpc_step
``/plots/mpc/theta_dot``                    Scalars                closed-loop θ̇ (rad/s)      mpc_step
``/plots/mpc/torque``                       Scalars                applied torque (N·m)       mpc_step
``/plots/mpc/cost``                         Scalars                stage cost                 mpc_step
``/plots/mpc/cost_total``                   Scalars                cumulative cost            mpc_step
``/mpc/plan``                               ViewCoordinates        z up (plan plot frame)     static
``/mpc/plan/theta``                         LineStrips3D           plan θ vs steps ahead      mpc_step
``/mpc/plan/torque``                        LineStrips3D           plan τ vs steps ahead      mpc_step
``/mpc/summary``                            AnyValues              success, cost, steps       mpc_step (m0)
==========================================  =====================  =========================  ==========

Eigenvalues are drawn as points (Re λ, Im λ) of the complex plane. A 2D view draws +y
downwards; the eigenvalues of a real matrix come in conjugate pairs, so the picture is the
same either way and the stored values are the true (re, im). Plans are curves against the
steps ahead and a 2D view would draw them upside down, so they live in a z-up 3D frame
(x = steps ahead, y = 0, z = θ in rad or τ in N·m) instead.
"""

from __future__ import annotations

#: sequence timeline of an identification run (window, x0, prediction)
STEP = "step"
#: sequence timeline of the MPC closed loop
MPC_STEP = "mpc_step"

#: observed (x, u) pairs in the inference window; the prediction horizon has the same length
WINDOW = 30
HORIZON = 30

# -- run -------------------------------------------------------------------------------------
RUN = "/run"
RUN_INFO = "/run/info"
RUN_PARAMS = "/run/params"

# -- 3D scene --------------------------------------------------------------------------------
WORLD = "/world"
PENDULUM_TRUE = "/world/pendulum/true"
PENDULUM_PREDICTED = "/world/pendulum/predicted"
MPC_PENDULUM = "/world/mpc/pendulum"
MPC_PLAN_3D = "/world/mpc/plan"
#: child entity holding the capsule of each pendulum entity
ROD = "rod"

CAMERA = "/camera"
CAMERA_IMAGE = "/camera/image"

# -- identification time series ------------------------------------------------------------
PLOTS = "/plots"
THETA = "/plots/theta"
THETA_DOT = "/plots/theta_dot"
TORQUE = "/plots/torque"
#: roles below ``THETA`` and ``THETA_DOT``
WINDOW_ROLE = "window"
TRUTH_ROLE = "truth"
MEAN_ROLE = "prediction/mean"
SAMPLES_ROLE = "prediction/samples"
#: roles below ``TORQUE``
FUTURE_ROLE = "future"

IDENTIFY = "/identify"
IDENTIFY_PARAMS = "/identify/params"
IDENTIFY_TIMINGS = "/identify/timings"

# -- eigenvalues -----------------------------------------------------------------------------
EIGENVALUES = "/eigenvalues"
UNIT_CIRCLE = "/eigenvalues/unit_circle"
EIG_IDENTIFIED = "/eigenvalues/identified"
EIG_SAMPLES = "/eigenvalues/samples"
EIG_REFERENCE = "/eigenvalues/reference"

# -- MPC -------------------------------------------------------------------------------------
MPC_PLOTS = "/plots/mpc"
MPC_THETA = "/plots/mpc/theta"
MPC_THETA_DOT = "/plots/mpc/theta_dot"
MPC_TORQUE = "/plots/mpc/torque"
MPC_COST = "/plots/mpc/cost"
MPC_COST_TOTAL = "/plots/mpc/cost_total"
MPC = "/mpc"
MPC_PLAN = "/mpc/plan"
MPC_PLAN_THETA = "/mpc/plan/theta"
MPC_PLAN_TORQUE = "/mpc/plan/torque"
MPC_SUMMARY = "/mpc/summary"


def series(quantity: str, role: str) -> str:
    """Entity path of one time series, e.g. ``series(THETA, WINDOW_ROLE) == "/plots/theta/window"``."""
    return f"{quantity}/{role}"


def sample_series(quantity: str, k: int) -> str:
    """Entity path of posterior sample ``k`` of ``quantity`` (``/plots/theta/prediction/samples/3``)."""
    return f"{quantity}/{SAMPLES_ROLE}/{int(k)}"


def rod(pendulum: str) -> str:
    """The capsule entity below a pendulum entity (``/world/pendulum/true/rod``)."""
    return f"{pendulum}/{ROD}"
