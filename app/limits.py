"""The one definition of what the explorer accepts: the API's bodies and a tab's controls.

Each control is an ``Annotated`` type with its bounds (pydantic ``Field``); the API's request
bodies (:mod:`app.schemas`) and a browser tab's values (:class:`Controls`, checked by
:func:`check_controls` in :mod:`app.session`) are both built from these types, so a value a
tab sends over the websocket meets exactly the limits of ``POST /api/identify``.

Types are strict: a boolean or a string is never a number (``"seed": true``, ``"g": "1_0"``
are refused), an integer field takes whole numbers only (``4`` or, as JSON Schema says,
``4.0``; never ``4.5``), NaN and ±inf are refused. Parameters may go beyond the training range (0.4–1.6 × nominal) up to
:data:`PARAM_LIMITS` (0.2–2 × nominal); results say which are out of distribution. The
cart-pole's four parameters follow the same rules (:data:`CARTPOLE_LIMITS`, :class:`CartPoleControls`).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from app.scenario import (CARTPOLE_NOMINAL, CARTPOLE_UNITS, DEFAULT_EXCITATION_STEPS, NOMINAL, SOLVERS,
                          TRAINING_RANGE)
from vcnode.mpc.excitation import EXCITATION_STEPS

#: how far the explorer lets each parameter go: 0.2–2 × nominal (g m/s², m kg, l m)
EXPLORER_RANGE = (0.2, 2.0)
PARAM_LIMITS: dict[str, tuple[float, float]] = {
    k: (EXPLORER_RANGE[0] * v, EXPLORER_RANGE[1] * v) for k, v in NOMINAL.items()}
TRAINING_LIMITS: dict[str, tuple[float, float]] = {
    k: (TRAINING_RANGE[0] * v, TRAINING_RANGE[1] * v) for k, v in NOMINAL.items()}
#: posterior samples K of one identification (the band and the eigenvalue cloud)
MAX_SAMPLES = 64
#: largest seed (the seeds feed ``np.random.default_rng``; 31 bits keep every client's integer exact)
MAX_SEED = 2**31 - 1
#: how many of the window's last observed pairs an identification reads (steps)
WINDOW_LENGTH_RANGE = (1, 30)
#: steps of model-free excitation before the swing-up's MPC acts (below 30 it identifies from the
#: window it has, which grows; a model that reads only whole windows needs 30: app.scenario.run_mpc says so)
EXCITATION_STEPS_RANGE = (1, EXCITATION_STEPS)
#: closed-loop steps of one swing-up (0.05 s each; the first 30 at most excite)
MPC_STEPS_RANGE = (31, 400)  # more than the 30 excitation steps
#: how many characters of a refused value an error message quotes
QUOTE_CHARS = 40

Solver = Literal["exact", "rk4", "euler", "dopri5"]
Excitation = Literal["pump", "perlin"]
assert set(SOLVERS) == set(Solver.__args__)  # type: ignore[attr-defined]

_UNITS = {"g": "m/s²", "m": "kg", "l": "m"}


def _param(name: str) -> Any:
    lo, hi = PARAM_LIMITS[name]
    tlo, thi = TRAINING_LIMITS[name]
    return Field(ge=lo, le=hi, strict=True, allow_inf_nan=False,
                 description=f"{name} in {_UNITS[name]}, {lo:g}–{hi:g} (trained on {tlo:g}–{thi:g})")


def _whole(value: Any) -> Any:
    """``4.0`` -> ``4`` (JSON Schema's integers include it); everything else unchanged, so
    the strict integer check refuses booleans, strings and ``4.5``."""
    if isinstance(value, float) and not isinstance(value, bool) and value.is_integer():
        return int(value)
    return value


Whole = BeforeValidator(_whole)

Gravity = Annotated[float, _param("g")]
Mass = Annotated[float, _param("m")]
Length = Annotated[float, _param("l")]
Seed = Annotated[int, Field(ge=0, le=MAX_SEED, strict=True, description="seed of the start state and Perlin torques"),
                 Whole]
Samples = Annotated[int, Field(ge=0, le=MAX_SAMPLES, strict=True,
                               description="posterior samples K for the band and the cloud"), Whole]
WindowLength = Annotated[int, Field(ge=WINDOW_LENGTH_RANGE[0], le=WINDOW_LENGTH_RANGE[1], strict=True,
                                    description="identify from the last N of the window's 30 observed pairs"), Whole]
ExcitationSteps = Annotated[int, Field(ge=EXCITATION_STEPS_RANGE[0], le=EXCITATION_STEPS_RANGE[1], strict=True,
                                       description="steps of model-free excitation before the MPC acts; below 30 "
                                                   "it identifies from the window it has, which grows"), Whole]
MPCSteps = Annotated[int, Field(ge=MPC_STEPS_RANGE[0], le=MPC_STEPS_RANGE[1], strict=True,
                                description="closed-loop control steps (0.05 s each)"), Whole]


class Controls(BaseModel):
    """Everything a tab's controls can say; every field has the API's type and bounds."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    g: Gravity = NOMINAL["g"]
    m: Mass = NOMINAL["m"]
    l: Length = NOMINAL["l"]  # noqa: E741
    seed: Seed = 0
    solver: Solver = "exact"
    samples: Samples = 16
    excitation: Excitation = "pump"
    window_length: WindowLength = WINDOW_LENGTH_RANGE[1]
    excitation_steps: ExcitationSteps = DEFAULT_EXCITATION_STEPS


# -- the cart-pole (g, m_cart, m_pole, l; the same rules) ---------------------------------------
#: the systems a tab can show, by name, and how the page's selector names them
SYSTEMS = ("pendulum", "cartpole")
SYSTEM_LABELS = {"pendulum": "pendulum", "cartpole": "cart-pole"}
SystemName = Literal["pendulum", "cartpole"]
#: 0.2–2 × nominal and the training range 0.4–1.6 × nominal (rounded: 0.02, not 0.020000000000000004)
CARTPOLE_LIMITS: dict[str, tuple[float, float]] = {
    k: (round(EXPLORER_RANGE[0] * v, 9), round(EXPLORER_RANGE[1] * v, 9)) for k, v in CARTPOLE_NOMINAL.items()}
CARTPOLE_TRAINING_LIMITS: dict[str, tuple[float, float]] = {
    k: (round(TRAINING_RANGE[0] * v, 9), round(TRAINING_RANGE[1] * v, 9)) for k, v in CARTPOLE_NOMINAL.items()}
#: closed-loop steps of one cart-pole swing-up (0.02 s each; the success rule judges the last 100)
CARTPOLE_STEPS_RANGE = (130, 1000)


def _cartpole_param(name: str) -> Any:
    lo, hi = CARTPOLE_LIMITS[name]
    tlo, thi = CARTPOLE_TRAINING_LIMITS[name]
    return Field(ge=lo, le=hi, strict=True, allow_inf_nan=False,
                 description=f"{name} in {CARTPOLE_UNITS[name]}, {lo:g}–{hi:g} (trained on {tlo:g}–{thi:g})")


CartGravity = Annotated[float, _cartpole_param("g")]
CartMass = Annotated[float, _cartpole_param("m_cart")]
PoleMass = Annotated[float, _cartpole_param("m_pole")]
PoleHalfLength = Annotated[float, _cartpole_param("l")]
CartPoleSteps = Annotated[int, Field(ge=CARTPOLE_STEPS_RANGE[0], le=CARTPOLE_STEPS_RANGE[1], strict=True,
                                     description="closed-loop control steps (0.02 s each)"), Whole]


class CartPoleControls(BaseModel):
    """Everything a tab's cart-pole controls can say, with the API's types and bounds."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    g: CartGravity = CARTPOLE_NOMINAL["g"]
    m_cart: CartMass = CARTPOLE_NOMINAL["m_cart"]
    m_pole: PoleMass = CARTPOLE_NOMINAL["m_pole"]
    l: PoleHalfLength = CARTPOLE_NOMINAL["l"]  # noqa: E741
    seed: Seed = 0
    solver: Solver = "exact"
    samples: Samples = 16


def system_name(value: Any) -> str:
    """The system a selector's value names (``"pendulum"``, ``"cart-pole"`` or ``"cartpole"``),
    or ``ValueError`` naming the choices."""
    for name, label in SYSTEM_LABELS.items():
        if value in (name, label):
            return name
    raise ValueError(f"system: unknown system {quote(value)}; choose {' or '.join(SYSTEM_LABELS.values())}")


def quote(value: Any, limit: int = QUOTE_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters (``…`` and the full length when cut), so a
    refused 10 MB value never becomes a 10 MB message. Containers are not walked in full."""
    if isinstance(value, (list, tuple, dict, set)) and len(value) > limit:
        kind = type(value).__name__
        return f"<{kind} of {len(value)} items>"
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


def error_lines(errors: list[dict[str, Any]]) -> list[str]:
    """One readable line per pydantic error: ``g: Input should be less than or equal to 20 (got 29.9)``."""
    lines = []
    for err in errors:
        where = ".".join(str(p) for p in err.get("loc", ()) if p not in ("body", "query", "path")) or "body"
        got = ""
        if "input" in err and err.get("type") != "missing" and not isinstance(err["input"], dict):
            got = f" (got {quote(err['input'])})"
        lines.append(f"{where}: {err.get('msg', 'invalid')}{got}")
    return lines


def check_cartpole_controls(values: dict[str, Any]) -> CartPoleControls:
    """``values`` as :class:`CartPoleControls`, or ``ValueError`` naming the field (as :func:`check_controls`)."""
    try:
        return CartPoleControls.model_validate(values)
    except ValidationError as exc:
        raise ValueError("; ".join(error_lines(exc.errors(include_url=False)))) from None


def check_controls(values: dict[str, Any]) -> Controls:
    """``values`` as :class:`Controls`, or ``ValueError`` naming the field, the rule and a short
    quote of the value (the limits of the API, see the module docstring)."""
    try:
        return Controls.model_validate(values)
    except ValidationError as exc:
        raise ValueError("; ".join(error_lines(exc.errors(include_url=False)))) from None
