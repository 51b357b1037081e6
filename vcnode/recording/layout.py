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
  ² The closed-loop plots (``/plots/mpc/*``) are on ``step`` too, at the same values, so the
  MPC tab shows them while the time panel is on ``step`` (a Rerun view follows the active
  timeline); the poses, plans and summary are on ``mpc_step`` only.

Per-run data that does not change along a run (rod length, eigenvalues, parameters) is
logged at the run's first step (``t0`` or ``m0``), so it stays visible for the whole run and
a later run replaces it. Session-wide data is static.

==========================================  =====================  =========================  ==========
entity path                                 archetype              meaning                    timeline
==========================================  =====================  =========================  ==========
``/run/info``                               TextDocument (md)      run info + model card      static
``/run/params``                             AnyValues              g, m, l, seed, ... at open static
``/run/timelines``                          Scalars (0)            marker, first in the file  step, mpc_step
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
``/identify/summary``                       TextDocument (md)      the run, numbers rounded   step (t0)
``/eigenvalues/unit_circle``                LineStrips2D           |λ| = 1                    static
``/eigenvalues/identified``                 Points2D               λ of A_d (re, im)          step (t0)
``/eigenvalues/samples``                    Points2D               λ of posterior samples     step (t0)
``/eigenvalues/reference``                  Points2D               exp(±i ω_true dt)          step (t0)
``/plots/mpc/theta``                        Scalars                closed-loop θ (rad)        mpc_step ²
``/plots/mpc/theta_dot``                    Scalars                closed-loop θ̇ (rad/s)      mpc_step ²
``/plots/mpc/torque``                       Scalars                applied torque (N·m)       mpc_step ²
``/plots/mpc/cost``                         Scalars                stage cost                 mpc_step ²
``/plots/mpc/cost_total``                   Scalars                cumulative cost            mpc_step ²
``/plots/mpc/theta_up``                     Scalars                θ from up in [-π, π) ³     mpc_step ²
``/plots/mpc/reference/theta_up``           Scalars                the same, iLQR reference ⁴ mpc_step ²
``/plots/mpc/reference/torque``             Scalars                its torque (N·m) ⁴         mpc_step ²
``/plots/mpc/reference/cost_total``         Scalars                its cumulative cost ⁴      mpc_step ²
``/plots/mpc/posterior/width``              Scalars                posterior width σ(d) ⁵     mpc_step ²
``/plots/mpc/posterior/window``             Scalars                pairs it read ⁵            mpc_step ²
``/mpc/plan``                               ViewCoordinates        z up (plan plot frame)     static
``/mpc/plan/theta``                         LineStrips3D           plan θ vs steps ahead      mpc_step
``/mpc/plan/torque``                        LineStrips3D           plan τ vs steps ahead      mpc_step
``/mpc/summary``                            AnyValues              success, cost, steps       mpc_step (m0)
``/mpc/outcome``                            TextDocument (md)      outcome, returns, rounded  mpc_step (m0)
``/eval/control/info``                      TextDocument (md)      config + summary table     static
``/eval/control/config``                    AnyValues              scalar config fields       static
``/eval/control/<ctrl>/<start>/summary``    AnyValues              success rates, returns     static
``/eval/control/<ctrl>/<start>/<i>/theta``  Scalars                closed-loop θ (rad)        mpc_step
``/eval/control/<ctrl>/<start>/<i>/theta_dot``  Scalars            closed-loop θ̇ (rad/s)      mpc_step
``/eval/control/<ctrl>/<start>/<i>/torque`` Scalars                applied torque (N·m)       mpc_step
``/eval/control/<ctrl>/<start>/<i>/cost``   Scalars                stage cost                 mpc_step
``/eval/control/<ctrl>/<start>/<i>/outcome``  AnyValues            instance, g, m, l, return, cadm, strict  static
``/eval/identify/info``                     TextDocument (md)      config + RMSE table        static
``/eval/identify/config``                   AnyValues              scalar config fields       static
``/eval/identify/rmse``                     AnyValues              RMSE per model and hold    static
``/eval/identify/models/<model>``           AnyValues              RMSE overall/per feature   static
``/eval/identify/windows/<w>/<f>/truth``    Scalars                true feature, 61 steps     step
``/eval/identify/windows/<w>/<f>/prediction/<model>``  Scalars     predicted, steps 31..60    step
``/eval/identify/windows/<w>/params``       AnyValues              true parameters            static
==========================================  =====================  =========================  ==========

³ Wrapped so the goal (upright) is 0; NaN (a gap) where it wraps. ⁴ Only when the run carries
the true-dynamics reference (``MPCResult.reference``: iLQR on the true parameters after the
same excitation, logged at the same steps as the learned closed loop). ⁵ The mean posterior std
of the embedding d of the identification behind each step's torque and how many observed pairs
it read (``MPCResult.posterior_width``/``posterior_window``; during the excitation those of the
steps so far, the window growing from 1 to 30; with ``excitation_steps`` K < 30 the steps from K
on are the controller's own, its window still growing to 30; step 0 has none), at steps
``m0 .. m0+T-1``. The MPC's plans (``/mpc/plan/*``) start at step ``m0+K``; ``/mpc/summary``
holds K as ``excitation_steps``.

``/run/timelines`` holds one 0 at ``step`` 0 and ``mpc_step`` 0, sent before anything else,
so both timelines exist as soon as a viewer starts reading (the blueprint names one of them).

Eigenvalues are drawn as points (Re λ, Im λ) of the complex plane. A 2D view draws +y
downwards; the eigenvalues of a real matrix come in conjugate pairs, so the picture is the
same either way and the stored values are the true (re, im). Plans are curves against the
steps ahead and a 2D view would draw them upside down, so they live in a z-up 3D frame
(x = steps ahead, y = 0, z = θ in rad or τ in N·m) instead.

Cart-pole recordings (the explorer's cart-pole tab: :mod:`vcnode.recording.cartpole`) are
files of their own with the same timelines, layout and blueprint
(:mod:`vcnode.recording.cartpole_blueprint`); they reuse the paths above where the meaning is
the same (``/run/*``, ``/plots/theta/*`` for the pole's θ from upright in rad, ``/identify/*``,
``/eigenvalues/*``, ``/plots/mpc/theta_up``, ``/plots/mpc/cost*``, ``/mpc/*``, ``/world/mpc/plan``
for the pole tip's planned path) and add: ``/world/cartpole/track`` (Boxes3D, static: the ±2.4 m
rail), ``/world/cartpole/{true,predicted}`` and ``/world/mpc/cartpole`` (Transform3D: the cart at
x; child ``cart`` a Boxes3D, child ``pole`` a Transform3D at the hinge turning by θ about +y
with its ``rod`` capsule of length 2 l), ``/world/mpc/reference`` (the true-dynamics reference's
cart-pole), ``/plots/x/<role>`` (the cart's x in m, roles as ``/plots/theta``),
``/plots/force/{window,future}`` (N), ``/plots/mpc/x``, ``/plots/mpc/force``,
``/plots/mpc/reference/{x,force}``, ``/eigenvalues/reference_upright`` (exp(±ω₀ dt)) and
``/mpc/plan/x`` (the planned x against the stages ahead). ``/run/params`` holds g, m_cart,
m_pole, l.

Evaluation recordings (``vcnode-app evaluate control|identify --rrd FILE``) use only the
``/eval`` paths. Control: ``<ctrl>`` is a controller (``vcnode``, ``ilqr``, ``energy_lqr``),
``<start>`` a start set (``gym``, ``down``), ``<i>`` the instance index; each episode sits at
``mpc_step`` 0..T (θ, θ̇: the T+1 visited states, the system's continuous angle; torque and
cost: the T controls, ``k`` applied at state ``k``). Only the first ``--rrd-episodes``
instances (default 50) of each controller and start set are stored; ``summary`` always
covers all. Identify: ``<w>`` is the window index, ``<f>`` an observation feature
(``cos_theta`` ...) or, for pendulums, ``theta`` (rad, unwrapped from cos/sin); on ``step``
0..29 is the context, 30 the current state, 31..60 the predicted steps; ``<model>`` is the
checkpoint folder name (escaped with ``rr.escape_entity_path_part``). Only the first
``--rrd-windows`` windows (default 4) are stored; the RMSE tables cover all.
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
RUN_TIMELINES = "/run/timelines"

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
IDENTIFY_SUMMARY = "/identify/summary"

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
MPC_THETA_UP = "/plots/mpc/theta_up"
MPC_REFERENCE = "/plots/mpc/reference"
MPC_REFERENCE_THETA_UP = "/plots/mpc/reference/theta_up"
MPC_REFERENCE_TORQUE = "/plots/mpc/reference/torque"
MPC_REFERENCE_COST_TOTAL = "/plots/mpc/reference/cost_total"
MPC_POSTERIOR = "/plots/mpc/posterior"
MPC_POSTERIOR_WIDTH = "/plots/mpc/posterior/width"
MPC_POSTERIOR_WINDOW = "/plots/mpc/posterior/window"
MPC = "/mpc"
MPC_PLAN = "/mpc/plan"
MPC_PLAN_THETA = "/mpc/plan/theta"
MPC_PLAN_TORQUE = "/mpc/plan/torque"
MPC_SUMMARY = "/mpc/summary"
MPC_OUTCOME = "/mpc/outcome"


# -- cart-pole recordings (vcnode.recording.cartpole) -----------------------------------------
CARTPOLE_TRACK = "/world/cartpole/track"
CARTPOLE_TRUE = "/world/cartpole/true"
CARTPOLE_PREDICTED = "/world/cartpole/predicted"
MPC_CARTPOLE = "/world/mpc/cartpole"
MPC_REFERENCE_CARTPOLE = "/world/mpc/reference"
#: children of each cart-pole entity: the cart's box and the pole's frame (with ``ROD`` below it)
CART = "cart"
POLE = "pole"
X = "/plots/x"
FORCE = "/plots/force"
EIG_REFERENCE_UPRIGHT = "/eigenvalues/reference_upright"
MPC_X = "/plots/mpc/x"
MPC_FORCE = "/plots/mpc/force"
MPC_REFERENCE_X = "/plots/mpc/reference/x"
MPC_REFERENCE_FORCE = "/plots/mpc/reference/force"
MPC_PLAN_X = "/mpc/plan/x"
#: parameters every cart-pole recording's run info holds
CARTPOLE_PARAMS = ("g", "m_cart", "m_pole", "l")


def series(quantity: str, role: str) -> str:
    """Entity path of one time series, e.g. ``series(THETA, WINDOW_ROLE) == "/plots/theta/window"``."""
    return f"{quantity}/{role}"


def sample_series(quantity: str, k: int) -> str:
    """Entity path of posterior sample ``k`` of ``quantity`` (``/plots/theta/prediction/samples/3``)."""
    return f"{quantity}/{SAMPLES_ROLE}/{int(k)}"


def rod(pendulum: str) -> str:
    """The capsule entity below a pendulum entity (``/world/pendulum/true/rod``)."""
    return f"{pendulum}/{ROD}"


# -- evaluation recordings (vcnode-app evaluate ... --rrd) ------------------------------------
EVAL = "/eval"
EVAL_CONTROL = "/eval/control"
EVAL_CONTROL_INFO = "/eval/control/info"
EVAL_CONTROL_CONFIG = "/eval/control/config"
EVAL_IDENTIFY = "/eval/identify"
EVAL_IDENTIFY_INFO = "/eval/identify/info"
EVAL_IDENTIFY_CONFIG = "/eval/identify/config"
EVAL_IDENTIFY_RMSE = "/eval/identify/rmse"
EVAL_IDENTIFY_MODELS = "/eval/identify/models"
EVAL_IDENTIFY_WINDOWS = "/eval/identify/windows"
#: quantities of one recorded control episode
EPISODE_QUANTITIES = ("theta", "theta_dot", "torque", "cost")
#: default cap on recorded episodes per controller and start set / on recorded windows
EVAL_EPISODES = 50
EVAL_WINDOWS = 4


def _part(name: str) -> str:
    import rerun as rr

    return rr.escape_entity_path_part(str(name))


def eval_control_set(controller: str, start: str) -> str:
    """``/eval/control/<controller>/<start>``: one controller on one start set."""
    return f"{EVAL_CONTROL}/{_part(controller)}/{_part(start)}"


def eval_control_summary(controller: str, start: str) -> str:
    """``/eval/control/<controller>/<start>/summary``: that set's metrics (static)."""
    return f"{eval_control_set(controller, start)}/summary"


def eval_episode(controller: str, start: str, instance: int, quantity: str) -> str:
    """``/eval/control/<controller>/<start>/<instance>/<quantity>`` (quantity in
    :data:`EPISODE_QUANTITIES` or ``outcome``)."""
    return f"{eval_control_set(controller, start)}/{int(instance)}/{quantity}"


def eval_identify_model(model: str) -> str:
    """``/eval/identify/models/<model>``: one model's RMSE (static)."""
    return f"{EVAL_IDENTIFY_MODELS}/{_part(model)}"


def eval_window_feature(window: int, feature: str) -> str:
    """``/eval/identify/windows/<window>/<feature>``: truth and predictions of one feature."""
    return f"{EVAL_IDENTIFY_WINDOWS}/{int(window)}/{_part(feature)}"


def eval_window_truth(window: int, feature: str) -> str:
    """``/eval/identify/windows/<window>/<feature>/truth``."""
    return f"{eval_window_feature(window, feature)}/truth"


def eval_window_prediction(window: int, feature: str, model: str) -> str:
    """``/eval/identify/windows/<window>/<feature>/prediction/<model>``."""
    return f"{eval_window_feature(window, feature)}/prediction/{_part(model)}"


def eval_window_params(window: int) -> str:
    """``/eval/identify/windows/<window>/params``: the window's true parameters (static)."""
    return f"{EVAL_IDENTIFY_WINDOWS}/{int(window)}/params"
