"""The pendulum tab's lecture folder (:class:`app.tab.ExplorerTab`): its controls (the presets,
the step-through with next/back, the layout and presentation-scale toggles, reset camera), a
preset (:mod:`app.presets`) and a stage of the step-through (:mod:`app.walkthrough`). Both are
the pendulum's: with the cart-pole shown they say so and do nothing."""

from __future__ import annotations

from typing import Any

import viser

from app import presets, views, walkthrough

#: the step-through's buttons
BACK, NEXT = "◀ back", "next ▶"


def build_folder(tab: Any, gui: Any) -> None:
    """The "Lecture" folder's controls, on ``tab`` (``preset_buttons``, ``notice``,
    ``stage_buttons``, ``stage_text``, ``lecture_toggle``, ``scale_toggle``, ``camera_button``)."""
    with gui.add_folder("Lecture"):
        tab.preset_buttons = gui.add_button_group("preset", presets.NAMES)
        tab.notice = gui.add_markdown("Pick a preset: each sets the sliders and says what to notice.")
        tab.stage_buttons = gui.add_button_group("step through (B / N)", (BACK, NEXT))
        tab.stage_text = gui.add_markdown("Step through a lecture with **next ▶**: excite → identify → "
                                          "predict → control.")
        tab.lecture_toggle = gui.add_checkbox("lecture layout (L)", initial_value=tab.lecture,
                                              hint="large plots side by side; off: one narrow column")
        tab.scale_toggle = gui.add_checkbox("presentation scale (P)", initial_value=tab.scale > 1.0,
                                            hint="fonts ≥ 16 px and thick lines, for a projector")
        tab.camera_button = gui.add_button("Reset camera (C)", icon=viser.Icon.CAMERA)


def apply_preset(tab: Any, name: str) -> None:
    """Set ``tab``'s sliders to the preset ``name``, say what to notice, identify."""
    if not tab.switch.pendulum:
        tab.say("the presets are the pendulum's: pick the pendulum first")
        return
    try:
        if name == "unknown planet":
            tab._planet_draws += 1
        chosen = presets.preset(name, draw=tab._planet_draws)
        p = tab.session.update(g=chosen.g, m=chosen.m, l=chosen.l, seed=chosen.seed)
    except ValueError as exc:
        tab.say(f"**⚠ refused:** {exc}")
        return
    tab._show_controls(p)
    with tab.view_lock:
        tab.notice.content = f"**{chosen.name}** ({views.ran_with(p.g, p.m, p.l, p.seed)}): {chosen.notice}"
    tab.toast(f"Preset: {chosen.name}", chosen.notice)
    tab.mpc.mark_stale()
    tab.request_identify()


def go_to_stage(tab: Any, index: int) -> None:
    """Enter stage ``index`` of the step-through (clamped) on ``tab``: say what to notice, do its action."""
    if not tab.switch.pendulum:
        tab.say("the step-through is the pendulum's: pick the pendulum first")
        return
    stage_index = walkthrough.clamp(index)
    stage = walkthrough.STAGES[stage_index]
    tab.stage = stage_index
    with tab.view_lock:
        tab.stage_text.content = walkthrough.stage_markdown(stage_index)
    tab.session.note_view(stage=stage.name)
    tab.toast(f"Stage {stage_index + 1} / {len(walkthrough.STAGES)}: {stage.name}", stage.notice)
    if stage.action == "play_window":
        tab.play_identify(window_only=True)
    elif stage.action == "identify":
        tab.request_identify(from_button=True)
    elif stage.action == "play_prediction":
        tab.play_identify()
    else:
        tab.mpc.request()
