"""The real-time replay of an identification, the same for every system's view in a tab: the
window, then the true motion and the predicted ghost side by side, with a step/time counter,
then back to the still picture."""

from __future__ import annotations

from typing import Any


def replay_identification(view: Any, r: Any, steps: int) -> None:
    """Pace ``steps`` frames of the identification ``r`` (its ``window_state (T, ns)`` and
    ``dt`` s) on ``view``'s playback thread: each shows ``view.scene``'s replay pose k and the
    counter in ``view.playback_text``, under ``view.view_lock`` in one atomic update of
    ``view.client``; afterwards the scene shows ``r`` still and the counter clears."""
    window = len(r.window_state)

    def frame(k: int) -> None:
        with view.view_lock, view.client.atomic():
            view.scene.show_replay_pose(r, k)
            phase = "window (observed)" if k < window else "prediction vs truth"
            view.playback_text.content = f"▶ **step {k + 1} / {steps}** · t = {(k - window) * r.dt:+.2f} s · {phase}"

    view.playback.paced(steps, r.dt, frame)
    with view.view_lock:  # back to the still picture
        view.scene.show_identify(r)
        view.playback_text.content = ""
