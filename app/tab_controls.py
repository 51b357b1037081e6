"""A tab's identification controls and how they reach its session, the same for every system's view (the pendulum's
:class:`app.tab.ExplorerTab`, the cart-pole's :class:`app.cartpole_tab.CartPoleView`): a value
the browser sent is checked against the API's limits by the session; a refused one leaves the
session unchanged, puts the controls back and says why; an accepted one makes the swing-up
stale and asks for a new identification.

``view`` is either: it has ``session`` (``update``, ``reset``, ``params``), ``seed`` (the seed
control), ``mpc`` (``mark_stale``), ``say``, ``toast`` and ``request_identify``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from app.limits import MAX_SAMPLES, MAX_SEED
from app.scenario import SOLVERS

REFUSED = "**⚠ refused:** {}"
#: controls that only the swing-up reads: a change marks it stale and identifies nothing anew
SWING_UP_CONTROLS = ("excitation", "excitation_steps")


def control_callback(changed: Callable[..., None], name: str, handle: Any,
                     identify: bool = True) -> Callable[[Any], None]:
    """The ``on_update`` callback of the control ``handle`` named ``name``: hands a value the
    browser sent to ``changed(identify, name=value)``; a value the server wrote (reset, next
    seed) is left alone."""
    def callback(event: Any) -> None:
        if getattr(event, "client", None) is None:  # the server wrote the value (reset, next seed)
            return
        changed(identify, **{name: handle.value})
    return callback


def change(view: Any, show_controls: Callable[[Any], None], identify: bool, changes: dict[str, Any],
           refused: tuple[type[Exception], ...] = (ValueError,)) -> None:
    """Apply ``changes`` to ``view.session``; on one of ``refused`` (outside the API's limits)
    keep the session, put the controls back with ``show_controls(params)`` and say why."""
    try:
        view.session.update(**changes)
    except refused as exc:  # outside the API's limits: keep the session, put the control back
        show_controls(view.session.params)
        view.say(REFUSED.format(exc))
        return
    _identify_again(view, identify)


def next_seed(view: Any, inputs: str) -> None:
    """The next seed (a new start state and new ``inputs``, e.g. "torques"), then identify."""
    seed = int(view.session.params.seed) + 1
    try:
        view.session.update(seed=seed)
    except ValueError as exc:  # past the largest seed
        view.say(REFUSED.format(exc))
        return
    view.seed.value = seed
    view.toast("New excitation", f"seed {seed}: new start state and {inputs}")
    _identify_again(view)


def reset(view: Any, show_controls: Callable[[Any], None], nominal: str) -> None:
    """Back to the session's nominal parameters and seed 0 (``nominal`` says which), then identify."""
    show_controls(view.session.reset())
    view.toast("Reset", nominal)
    _identify_again(view)


def _identify_again(view: Any, identify: bool = True) -> None:
    view.mpc.mark_stale()
    if identify:
        view.request_identify()


def add_sliders(gui: Any, p: Any, sliders: dict[str, tuple[str, str, float]], limits: dict[str, tuple[float, float]],
                training: dict[str, tuple[float, float]]) -> dict[str, Any]:
    """One slider per parameter in ``sliders`` (name -> (label, unit, step)), at ``p``'s value,
    within the API's ``limits`` and with the ``training`` range marked; by name."""
    handles: dict[str, Any] = {}
    for name, (label, unit, step) in sliders.items():
        lo, hi = limits[name]
        tlo, thi = training[name]
        handles[name] = gui.add_slider(
            label, min=lo, max=hi, step=step, initial_value=float(getattr(p, name)),
            marks=((tlo, f"{tlo:g}"), (thi, f"{thi:g}")),
            hint=f"trained on {tlo:g}–{thi:g} {unit}; beyond is out of distribution")
    return handles


def add_identify_controls(view: Any, gui: Any, p: Any, labels: dict[str, str], inputs: str) -> None:
    """The identification's controls on ``view`` (``seed``, ``new_excitation``, ``solver``,
    ``samples``, ``identify_button``, ``play_button``, ``timing``), at ``p``'s values; ``labels``
    by those names (not ``timing``); ``inputs`` names what a new excitation draws anew."""
    view.seed = gui.add_number(labels["seed"], initial_value=p.seed, min=0, max=MAX_SEED, step=1)
    view.new_excitation = gui.add_button(labels["new_excitation"], icon=viser.Icon.WAVE_SINE,
                                         hint=f"next seed: new start state and {inputs}")
    view.solver = gui.add_dropdown(labels["solver"], SOLVERS, initial_value=p.solver)
    view.samples = gui.add_slider(labels["samples"], min=0, max=MAX_SAMPLES, step=1, initial_value=p.samples)
    view.identify_button = gui.add_button(labels["identify_button"], icon=viser.Icon.SEARCH)
    view.play_button = gui.add_button(labels["play_button"], icon=viser.Icon.PLAYER_PLAY,
                                      hint="replay window and prediction in real time")
    view.timing = gui.add_markdown("")
