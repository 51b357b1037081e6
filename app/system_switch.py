"""The system selector of one explorer tab: pendulum | cart-pole.

The pendulum is what a tab opens on, exactly as before. Picking the cart-pole builds its view
the first time (:class:`app.cartpole_tab.CartPoleView`: its folders, panels and scene, and its
own :class:`~app.cartpole_session.CartPoleSession`, the model loaded on the server's first use:
:class:`app.cartpole_backend.CartPoleBackend`), hides the pendulum's folders, lecture presets and
step-through, plots and scene, shows the cart-pole's in their places (its plots in the same
three panels, so nothing is docked anew) and identifies it. Picking
the pendulum again hides the cart-pole and brings the pendulum back as it was (its last results
are kept, and the cart-pole's too). A switch stops the other system's running swing-up. A value
that names no system (a tab may send anything) is refused with one line in the status field and
changes nothing; so is the cart-pole when the server has no usable cart-pole model.
"""

from __future__ import annotations

import threading
from typing import Any

from app.cartpole_scene import place_camera
from app.scene import camera_pose
from app.limits import SYSTEM_LABELS, system_name

SELECTOR_LABEL = "system"

CARTPOLE_INTRO = """**Few-shot system identification: the cart-pole.** A cart on a ±2.4 m track carries a pole;
random forces drive it for 30 steps (0.6 s). From those 30 observations alone the model infers a
*linear* system in a learned latent space, predicts what the cart-pole does next, and swings the
pole up with MPC."""


class SystemSwitch:
    """The selector and the cart-pole of ``tab`` (:class:`app.tab.ExplorerTab`); ``backend``: the
    server's :class:`app.cartpole_backend.CartPoleBackend`, or None (no cart-pole on this server)."""

    def __init__(self, tab: Any, backend: Any | None) -> None:
        self.tab = tab
        self.backend = backend
        self.shown = "pendulum"
        self.cartpole: Any | None = None  # app.cartpole_tab.CartPoleView, built on the first switch
        self._closed = False
        self._lock = threading.Lock()  # one switch at a time (viser runs callbacks on a thread pool)

    @property
    def pendulum(self) -> bool:
        return self.shown == "pendulum"

    def build(self, gui: Any) -> None:
        """The selector, where the tab's control panel is being built (after its introduction)."""
        self._pendulum_intro = self.tab.intro.content
        self.selector = gui.add_dropdown(SELECTOR_LABEL, tuple(SYSTEM_LABELS.values()), initial_value=SYSTEM_LABELS["pendulum"],
                                         hint="pendulum (Pendulum-v1) or cart-pole (CartPole-v1, continuous force)")

    def wire(self) -> None:
        self.selector.on_update(lambda e: self.set_system(self.selector.value)
                                if getattr(e, "client", None) is not None else None)

    def _refuse(self, message: str) -> None:
        tab = self.tab
        with tab.view_lock:
            self.selector.value = SYSTEM_LABELS[self.shown]
        tab.say(f"**⚠ refused:** {message}")
        tab.session.note_view(system_refused=message)

    def _cartpole_view(self) -> Any:
        """The cart-pole's view, built on first use (under the switch's lock)."""
        if self.cartpole is None:
            from app.cartpole_backend import CartPoleUnavailable
            from app.cartpole_tab import CartPoleView

            if self.backend is None:
                raise CartPoleUnavailable("this server has no cart-pole")
            tab = self.tab
            session = self.backend.session(tab.session.session_id)
            try:
                with tab.view_lock:
                    self.cartpole = CartPoleView(tab, session, order=float(tab.pendulum_folders[0].order))
            except BaseException:
                session.close()
                raise
            if self._closed:  # the tab closed while the view was built
                self.cartpole.close()
        return self.cartpole

    def set_system(self, value: Any) -> None:
        """Show the system ``value`` names (``pendulum`` or ``cart-pole``; see the module docstring)."""
        with self._lock:
            self._set_system(value)

    def _set_system(self, value: Any) -> None:
        from app.cartpole_backend import CartPoleUnavailable

        try:
            name = system_name(value)
        except ValueError as exc:
            self._refuse(str(exc))
            return
        if name == self.shown or self._closed:
            return
        tab = self.tab
        try:
            view = self._cartpole_view() if name == "cartpole" else self.cartpole
        except CartPoleUnavailable as exc:
            self._refuse(str(exc))
            return
        tab.playback.stop()
        pendulum = name == "pendulum"
        (tab.session if not pendulum else view.session).cancel()
        with tab.view_lock, tab.client.atomic():
            self.shown = name
            self.selector.value = SYSTEM_LABELS[name]
            for handle in (*tab.pendulum_controls, *tab.panel_items):
                handle.visible = pendulum
            tab.scene.set_visible(pendulum)
            if view is not None:
                view.set_visible(not pendulum)
            tab.intro.content = self._pendulum_intro if pendulum else CARTPOLE_INTRO
            if pendulum:
                length = tab.session.params.l
                place_camera(tab.client, *camera_pose(length))  # the pendulum's side view
                tab.scene.framed_length = length
            tab.status.content = f"showing the {SYSTEM_LABELS[name]}"
        tab.client.flush()
        tab.session.note_view(system=name)
        tab.toast("System", f"the {SYSTEM_LABELS[name]}" + ("" if pendulum else ": g, m_cart, m_pole, l; 0.02 s steps"))
        if not pendulum and view is not None:
            view.session.note_view(system=name)
            if view.session.identify_result is None:
                view.request_identify()
            else:
                with tab.view_lock:
                    view.show_current()

    # -- what the tab's other controls do while the cart-pole is shown ---------------------------
    def restyle(self) -> None:
        if self.cartpole is not None:
            self.cartpole.restyle()

    def reset(self) -> bool:
        """Reset the cart-pole if it is shown (True), else leave it to the pendulum (False)."""
        if self.pendulum or self.cartpole is None:
            return False
        self.cartpole.reset()
        return True

    def reset_camera(self) -> bool:
        if self.pendulum or self.cartpole is None:
            return False
        with self.tab.view_lock:
            self.cartpole.scene.frame()
        self.tab.toast("Camera", "back to the front view of the track")
        return True

    def snapshot(self) -> dict[str, Any]:
        """The shown system and, once built, what the cart-pole shows."""
        out: dict[str, Any] = {"system": self.shown}
        if self.cartpole is not None:
            out["cartpole"] = self.cartpole.session.snapshot()
        return out

    def recording_paths(self) -> list[Any]:
        """The cart-pole recording's path, if one is open."""
        path = None if self.cartpole is None else self.cartpole.session.recording_path
        return [] if path is None else [path]

    def close(self) -> None:
        with self._lock:
            self._closed = True
        if self.cartpole is not None:
            self.cartpole.close()

