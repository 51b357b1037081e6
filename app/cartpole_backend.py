"""The explorer's cart-pole side, shared by every tab and the API: its model, loaded lazily once
(on the first tab that switches to the cart-pole or the first ``/api/cartpole/*`` request), its
simulators and the recordings of the tabs that show it.

Decision: **the cart-pole's model loads lazily.** The pendulum's stays the default and is loaded
(and checked) at start; a server whose users never switch pays nothing for the cart-pole, and a
missing or wrong cart-pole checkpoint is one clear message where the cart-pole is asked for
(the tab's status line, a 503 from the API), never a server that does not start.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.cartpole_session import CartPoleSession

#: systems whose checkpoints the explorer's cart-pole can drive (it simulates the MuJoCo cart-pole)
CARTPOLE_SYSTEMS = ("cartpole", "mujoco-cartpole")


class CartPoleUnavailable(RuntimeError):
    """The cart-pole's model cannot be used (missing, broken, or not a cart-pole model); the message says why."""


def check_cartpole_model(predictor: Any) -> None:
    """``ValueError`` unless ``predictor``'s checkpoint models a cart-pole with 5 observations
    (x, ẋ, cos θ, sin θ, θ̇) and one force."""
    system = getattr(getattr(predictor, "loaded", None), "system", None)
    if system not in CARTPOLE_SYSTEMS:
        raise ValueError(f"the explorer's cart-pole needs a cart-pole model; this checkpoint models {system!r}")
    if (predictor.obs_dim, predictor.action_dim) != (5, 1):
        raise ValueError(f"a cart-pole model has 5 observations and 1 action, this one "
                         f"{predictor.obs_dim} and {predictor.action_dim}")


def make_cartpole_sim() -> Any:
    """A fresh single-instance MuJoCo cart-pole (Gymnasium's equations: ``compatible`` mode)."""
    from vcnode.systems.mujoco_cartpole import MujocoCartPoleSim

    return MujocoCartPoleSim(mode="compatible")


class CartPoleBackend:
    """The cart-pole's model (``model``: a checkpoint folder, or None for no cart-pole), its
    simulators (``make_sim``) and where tabs record it (``recordings``: a folder or None).
    ``predictor`` (optional): an already loaded model, used as is (tests)."""

    def __init__(self, model: Path | None, recordings: Path | None = None,
                 make_sim: Callable[[], Any] = make_cartpole_sim, predictor: Any | None = None,
                 submit: Callable[[Callable[[], None]], Any] | None = None) -> None:
        self.model = model
        self.recordings = recordings
        self.make_sim = make_sim
        self.submit = submit
        self._predictor = predictor
        self._error: str | None = None
        self._lock = threading.Lock()
        from app.compute import SimPool

        #: simulators lent to the API's requests
        self.sims = SimPool(make_sim)

    @property
    def loaded(self) -> bool:
        return self._predictor is not None

    def predictor(self) -> Any:
        """The cart-pole's model, loaded and checked on first use (once; a failure is kept and
        raised again as :class:`CartPoleUnavailable`)."""
        with self._lock:
            if self._predictor is not None:
                return self._predictor
            if self._error is not None:
                raise CartPoleUnavailable(self._error)
            if self.model is None:
                self._error = "this server has no cart-pole model (serve --cartpole-model DIR)"
                raise CartPoleUnavailable(self._error)
            from vcnode.models.checkpoint import CheckpointError, load_checkpoint
            from vcnode.models.predictor import Predictor

            try:
                predictor = Predictor(load_checkpoint(self.model))
                check_cartpole_model(predictor)
            except (CheckpointError, ValueError, OSError) as exc:
                self._error = f"cannot load the cart-pole model {str(self.model)!r}: {exc}"
                raise CartPoleUnavailable(self._error) from None
            self._predictor = predictor
            return predictor

    def card(self) -> dict[str, Any] | None:
        """The loaded model's card (None before it is loaded)."""
        loaded = getattr(self._predictor, "loaded", None)
        return None if loaded is None else loaded.card

    def session(self, session_id: str) -> CartPoleSession:
        """A new tab's cart-pole session (its own simulators; its recording opened with its first
        result). Raises :class:`CartPoleUnavailable` when the model cannot be loaded."""
        predictor = self.predictor()
        folder, model = self.recordings, self.model

        def open_recorder() -> Any:
            if folder is None:
                return None
            from app.recorder import open_cartpole_recording

            card = self.card()
            return open_cartpole_recording(folder, session_id, {"model": str(model), **({"card": card} if card else {})})

        return CartPoleSession(session_id, predictor, self.make_sim(), open_recorder=open_recorder, submit=self.submit,
                               reference_sim=self.make_sim())

    def warm_up(self) -> float:
        """Load the model and run one identification (the first call's overheads); seconds taken."""
        from app.scenario import CARTPOLE_NOMINAL, run_cartpole_identify

        t0 = time.perf_counter()
        with self.sims.borrow() as sim:
            run_cartpole_identify(self.predictor(), sim, CARTPOLE_NOMINAL, seed=0, samples=2)
        return time.perf_counter() - t0
