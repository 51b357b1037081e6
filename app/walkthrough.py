"""The step-through mode of a lecture: excite → identify → predict → control, with next/back.

Each stage names the plot to look at, does one thing in the explorer when it is entered
(:attr:`Stage.action`, carried out by :meth:`app.tab.ExplorerTab.go_to_stage`) and says in
one line what to notice. Nothing here touches viser: the stages are data, and
:func:`stage_markdown` is the text the tab shows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Action = Literal["play_window", "identify", "play_prediction", "mpc"]


@dataclass(frozen=True)
class Stage:
    """One stage: its name, the plot to look at, what entering it does, what to notice."""

    name: str
    look_at: str
    action: Action
    notice: str


STAGES: tuple[Stage, ...] = (
    Stage("Excite", "the 3-D view and the blue part of “Window → prediction”", "play_window",
          "30 steps (1.5 s) of random torques drive the pendulum: this window is all the model will see."),
    Stage("Identify", "“Eigenvalues”", "identify",
          "From the window alone the model writes a linear system; its ringed λ* should sit on the green true pair."),
    Stage("Predict", "“Window → prediction” after t = 0", "play_prediction",
          "Fresh torques from now on: the orange prediction (and its band) should follow the green truth."),
    Stage("Control", "“Swing-up (MPC)”", "mpc",
          "The learned MPC swings the rod up; dashed black is iLQR on the true equations: the gap is the cost of "
          "identifying."),
)


def clamp(index: int) -> int:
    """A stage index kept inside 0 … len(STAGES) - 1."""
    return max(0, min(len(STAGES) - 1, int(index)))


def stage_markdown(index: int) -> str:
    """``**2 / 4 · Identify** (look at …): what to notice``, for stage ``index`` (0-based)."""
    i = clamp(index)
    s = STAGES[i]
    return f"**{i + 1} / {len(STAGES)} · {s.name}** (look at {s.look_at}): {s.notice}"
