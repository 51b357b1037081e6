"""One Rerun recording per browser tab: ``<folder>/<UTC time>-<session id>.rrd``.

Only glue: the recording itself is :class:`vcnode.recording.session.SessionRecording` (its
runs sit side by side on the ``step`` and ``mpc_step`` timelines). The file is complete
(flushed, footer written) after ``close()``, which the server calls when a tab disconnects
and when it stops. Also lists the recordings folder for the page.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

from vcnode.recording.session import SessionRecording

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


def list_recordings(folder: Path | None, active: set[Path] | None = None) -> list[dict[str, Any]]:
    """The ``.rrd`` files in ``folder``, newest first: name, size in bytes, modification time
    (UTC ISO), whether a tab is still recording into it."""
    if folder is None or not folder.is_dir():
        return []
    active = active or set()
    rows = []
    for path in sorted(folder.glob("*.rrd"), key=lambda p: p.stat().st_mtime, reverse=True):
        stat = path.stat()
        rows.append({
            "name": path.name,
            "size_bytes": int(stat.st_size),
            "modified": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(stat.st_mtime)),
            "active": path.resolve() in active,
            "url": f"/recordings/{path.name}",
        })
    return rows
