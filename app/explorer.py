"""The viser explorer: attaches one :class:`~app.tab.ExplorerTab` per browser tab to a viser server.

Each viser client gets its own tab (GUI, scene, callbacks: :mod:`app.tab`; the swing-up
panel: :mod:`app.mpc_stream`) driven by its own :class:`~app.session.Session` (parameters,
simulators, results, recording: :mod:`app.session`). This module only opens a tab when a
client connects and closes it, with everything it holds, when the client goes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import viser

from app import layout
from app.memory import Reaper
from app.recorder import open_session_recording
from app.session import Session
from app.tab import ExplorerTab
from vcnode.recording.session import SessionRecording

__all__ = ["Explorer", "ExplorerTab"]


class Explorer:
    """Attaches the explorer to a viser server: a tab per client, closed on disconnect.

    viser runs the connect and disconnect callbacks of a client on its thread pool, so a tab
    can go away while its GUI is still being built: the disconnect then marks it, and the
    connect closes the new tab itself. A tab that fails to build is closed too, so every
    session (its recording stream, threads and simulators) ends with its tab. Each session
    gets two simulators from ``make_sim``: the learned MPC's and the true-dynamics reference's.
``cartpole``: the server's :class:`app.cartpole_backend.CartPoleBackend` (a tab's system
selector builds its cart-pole from it), or None (no cart-pole). ``pool``: the
    server's :class:`app.compute.ComputePool` (tabs compute on its workers), or None (each
    tab computes in viser's callback threads). A tab whose canvas is at least
    :data:`app.layout.LECTURE_MIN_WIDTH` px wide starts in the lecture layout."""

    def __init__(
        self,
        server: viser.ViserServer,
        predictor: Any,
        make_sim: Callable[[], Any],
        recordings: Path | None = None,
        model_path: str = "",
        pool: Any | None = None,
        cartpole: Any | None = None,
    ) -> None:
        self.server = server
        self._predictor = predictor
        self._make_sim = make_sim
        self._recordings = recordings
        self._model_path = model_path
        self._pool = pool
        self._cartpole = cartpole
        self._tabs: dict[int, ExplorerTab] = {}
        self._building: set[int] = set()
        self._gone: set[int] = set()
        self._lock = threading.Lock()
        self._closed = False
        self._reaper = Reaper()
        # every new tab starts looking at the pendulum's swing plane (x-z) from +y, z up
        server.initial_camera.position = (0.0, 3.9, 0.27)
        server.initial_camera.look_at = (0.0, 0.0, 0.0)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def _recorder(self, session_id: str) -> SessionRecording | None:
        if self._recordings is None:
            return None
        card = getattr(getattr(self._predictor, "loaded", None), "card", None)
        return open_session_recording(self._recordings, session_id,
                                      {"model": self._model_path, **({"card": card} if card else {})})

    def _connect(self, client: viser.ClientHandle) -> None:
        cid = client.client_id
        with self._lock:
            if self._closed:
                return
            self._building.add(cid)
        session_id = f"tab{cid}-{int(time.time() * 1000) % 100000:05d}"
        session: Session | None = None
        recorder = None
        try:
            try:
                recorder = self._recorder(session_id)
            except Exception as exc:  # a bad recordings folder must not break the explorer
                print(f"explorer: recording off for {session_id}: {exc}")
            submit = None if self._pool is None else self._pool.submit_tab
            session = Session(session_id, self._predictor, self._make_sim(), recorder, submit=submit,
                              reference_sim=self._make_sim())
            try:
                width = int(client.camera.image_width)
            except Exception:  # no camera message yet
                width = 0
            tab = ExplorerTab(client, session, lecture=layout.starts_in_lecture(width), cartpole=self._cartpole)
        except Exception as exc:  # the tab went away while its GUI was built, or a bug: release it all
            if session is not None:
                session.close()
            elif recorder is not None:
                recorder.close()
            with self._lock:
                self._building.discard(cid)
                self._gone.discard(cid)
            print(f"explorer: tab {session_id} not opened: {type(exc).__name__}: {exc}")
            return
        with self._lock:
            self._building.discard(cid)
            gone = cid in self._gone or self._closed
            self._gone.discard(cid)
            if not gone:
                self._tabs[cid] = tab
        if gone:
            tab.close()
            return
        tab.request_identify()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        cid = client.client_id
        with self._lock:
            tab = self._tabs.pop(cid, None)
            if tab is None and cid in self._building:
                self._gone.add(cid)  # the connect, still building, closes it
        if tab is not None:
            tab.close()
            del tab
            self._reaper.request()

    def tabs(self) -> list[ExplorerTab]:
        with self._lock:
            return list(self._tabs.values())

    def sessions(self) -> list[Session]:
        """Sessions of the open tabs."""
        return [tab.session for tab in self.tabs()]

    def snapshots(self) -> list[dict[str, Any]]:
        """What every open tab shows (:meth:`app.tab.ExplorerTab.snapshot`), for ``GET /api/sessions``."""
        return [tab.snapshot() for tab in self.tabs()]

    def active_recordings(self) -> set[Path]:
        """Files still being written by open tabs (resolved paths; the cart-pole's too)."""
        out = set()
        for tab in self.tabs():
            recorder = getattr(tab.session, "_recorder", None)
            if recorder is not None:
                out.add(recorder.path.resolve())
            out.update(Path(p).resolve() for p in tab.switch.recording_paths())
        return out

    def close(self) -> None:
        """Close every tab's session (flushing its recording); new tabs are refused."""
        with self._lock:
            self._closed = True
            tabs, self._tabs = list(self._tabs.values()), {}
        for tab in tabs:
            tab.close()
        self._reaper.stop()
