"""One Rerun recording per browser tab: ``<folder>/<UTC time>-<session id>.rrd``.

A tab that shows the cart-pole records it into a second file, ``…-cartpole.rrd``
(:func:`open_cartpole_recording`), with the cart-pole's layout and blueprint.

Only glue: the recording itself is :class:`vcnode.recording.session.SessionRecording` (its
runs sit side by side on the ``step`` and ``mpc_step`` timelines). The file is complete
(flushed, footer written) after ``close()``, which the server calls when a tab disconnects
and when it stops; a file left unfinished by a killed server is repaired when the next one
starts (:func:`repair_unfinished`). Also lists the recordings folder for the page: regular
``.rrd`` files only, never a symbolic link (which could point anywhere).
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

from vcnode.recording.session import RecordingError, SessionRecording, repair_recording, unfinished_recordings

APP_ID = "vcnode-explorer"
_SAFE = re.compile(r"[^A-Za-z0-9_.-]")


def recording_path(folder: Path, session_id: str, now: float | None = None) -> Path:
    """``folder/<YYYYmmdd-HHMMSS>-<id>.rrd`` (UTC; the id reduced to safe characters)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(time.time() if now is None else now))
    return folder / f"{stamp}-{_SAFE.sub('_', session_id)}.rrd"


def open_session_recording(folder: Path, session_id: str, run_info: dict[str, Any]) -> SessionRecording:
    """A new recording for one tab in ``folder`` (``run_info``: model path, card, ...)."""
    path = recording_path(folder, session_id)
    info = {"g": 10.0, "m": 1.0, "l": 1.0, "name": path.stem, "session": session_id, **run_info}
    return SessionRecording(path, APP_ID, info)


def open_cartpole_recording(folder: Path, session_id: str, run_info: dict[str, Any]) -> SessionRecording:
    """A new cart-pole recording for one tab (``<time>-<id>-cartpole.rrd``, the cart-pole's
    family: :data:`vcnode.recording.cartpole.CARTPOLE`), opened when the tab first shows the cart-pole."""
    from vcnode.recording.cartpole import CARTPOLE

    path = recording_path(folder, f"{session_id}-cartpole")
    info = {"g": 9.8, "m_cart": 1.0, "m_pole": 0.1, "l": 0.5, "name": path.stem, "session": session_id,
            "system": "cartpole", **run_info}
    return SessionRecording(path, APP_ID, info, family=CARTPOLE)


def recording_file(folder: Path, name: str) -> Path | None:
    """``folder/name`` if ``name`` is a plain ``.rrd`` file name and that file is a regular
    file directly in ``folder`` (not a symbolic link, not a folder); else None."""
    if not name.endswith(".rrd") or Path(name).name != name or name.startswith(".") or "\x00" in name:
        return None
    path = folder / name
    try:
        if path.is_symlink() or not path.is_file() or path.resolve().parent != folder.resolve():
            return None
    except OSError:
        return None
    return path


def list_recordings(folder: Path | None, active: set[Path] | None = None) -> list[dict[str, Any]]:
    """The ``.rrd`` files in ``folder``, newest first: name, size in bytes, modification time
    (UTC ISO), whether a tab is still recording into it. Symbolic links are left out."""
    if folder is None or not folder.is_dir():
        return []
    active = active or set()
    rows = []
    paths = [p for p in folder.glob("*.rrd") if recording_file(folder, p.name) is not None]
    for path in sorted(paths, key=lambda p: p.stat().st_mtime, reverse=True):
        stat = path.stat()
        rows.append({
            "name": path.name,
            "size_bytes": int(stat.st_size),
            "modified": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(stat.st_mtime)),
            "active": path.resolve() in active,
            "url": f"/recordings/{path.name}",
        })
    return rows


def repair_unfinished(folder: Path) -> list[str]:
    """Repair the recordings in ``folder`` that a killed server left without their footer
    (:func:`vcnode.recording.session.repair_recording`); one line per file for the log."""
    lines = []
    for path in unfinished_recordings(folder):
        try:
            repair_recording(path)
            lines.append(f"recordings: repaired {path.name} (left unfinished by a server that was killed)")
        except RecordingError as exc:
            lines.append(f"recordings: could not repair {path.name}: {exc}")
    return lines
