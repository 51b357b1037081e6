"""Open and close one ``.rrd`` recording of a run (CLI) or of a browser session (server).

>>> rec = open_recording("run.rrd", "vcnode", {"g": 10.0, "m": 1.0, "l": 1.0, "seed": 0})
>>> ...                                    # vcnode.recording.log.log_*(rec, ...)
>>> close_recording(rec)                   # flush + disconnect: the file is complete

A server that records a whole browser session (several runs) uses :class:`SessionRecording`,
which places run k of each kind at its own stretch of the timeline and is thread-safe.

Each call makes its own :class:`rerun.RecordingStream` (never the global one) with its own
recording id and a file sink, so any number of sessions can record side by side in one
process without mixing. Nothing leaves the machine: the stream only writes the file (the
Python SDK sends no usage data; see :mod:`vcnode.recording.viewer` for the CLI/viewer).
"""

from __future__ import annotations

import json
import math
import threading
import uuid
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

import rerun as rr

from vcnode.recording import layout as L
from vcnode.recording.blueprint import build_blueprint
from vcnode.recording.log import log_identify_run, log_mpc_run, log_scene_setup

#: keys of ``run_info`` that must be finite numbers: gravity (m/s²), mass (kg), length (m)
REQUIRED_PARAMS = ("g", "m", "l")


class RecordingError(ValueError):
    """A recording that cannot be opened or written; the message says why."""


def check_output_path(path: str | Path) -> Path:
    """Validate the path of a new recording: ``.rrd`` suffix, an existing folder, not a folder."""
    path = Path(path).expanduser()
    if path.suffix != ".rrd":
        raise RecordingError(f"a recording must be a .rrd file, got {str(path)!r}")
    if path.is_dir():
        raise RecordingError(f"{str(path)!r} is a folder, not a .rrd file")
    if not path.parent.is_dir():
        raise RecordingError(f"folder {str(path.parent)!r} does not exist")
    return path


def _markdown(app_id: str, recording_id: str, run_info: Mapping[str, object]) -> str:
    lines = [f"# {app_id}", "", f"recording `{recording_id}`", ""]
    card = run_info.get("card")
    for key, value in run_info.items():
        if key != "card":
            lines.append(f"- **{key}**: {value}")
    if card is not None:
        lines += ["", "## model card", "", "```json", json.dumps(card, indent=2, default=str), "```"]
    return "\n".join(lines)


def _scalar_values(run_info: Mapping[str, object]) -> dict[str, object]:
    """The entries of ``run_info`` Rerun can store as one value each (numbers, bools, strings);
    g, m, l always as floats (Rerun keeps one type per value name across entities)."""
    values = {str(k): v for k, v in run_info.items() if isinstance(v, (bool, int, float, str)) and k != "card"}
    values.update({name: float(run_info[name]) for name in REQUIRED_PARAMS})
    return values


def open_recording(path: str | Path, app_id: str, run_info: Mapping[str, object],
                   recording_id: str | None = None) -> rr.RecordingStream:
    """Start a recording that streams into ``path`` (a new or overwritten ``.rrd`` file).

    ``run_info`` must hold ``g`` (m/s²), ``m`` (kg) and ``l`` (m); anything else (seed,
    model path, solver, a ``card`` dict with the model card, ...) is kept too. They are
    logged as static data: ``/run/info`` (Markdown) and ``/run/params`` (values), and as the
    recording's properties. The default blueprint goes into the file. Raises
    :class:`RecordingError` for a bad path or missing/non-finite parameters.
    """
    path = check_output_path(path)
    for name in REQUIRED_PARAMS:
        value = run_info.get(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise RecordingError(f"run_info needs a finite number {name!r} (g in m/s², m in kg, l in m), got {value!r}")
    recording_id = recording_id or uuid.uuid4().hex
    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    rec.set_log_tick_enabled(False)
    rec.set_log_time_enabled(False)
    try:
        rec.save(path, default_blueprint=build_blueprint())
    except Exception as exc:  # e.g. permission denied
        raise RecordingError(f"cannot write {str(path)!r}: {exc}") from exc
    values = _scalar_values(run_info)
    rec.send_recording_name(str(run_info.get("name", path.stem)))
    rec.send_property("run", rr.AnyValues(**values))
    rec.log(L.RUN_PARAMS, rr.AnyValues(**values), static=True)
    rec.log(L.RUN_INFO, rr.TextDocument(_markdown(app_id, recording_id, run_info), media_type=rr.MediaType.MARKDOWN),
            static=True)
    log_scene_setup(rec)
    return rec


def close_recording(rec: rr.RecordingStream, timeout_s: float = 10.0) -> None:
    """Flush everything logged so far into the file and close it (footer written); safe to
    call twice and from a signal handler's ``finally``."""
    rec.flush(timeout_sec=timeout_s)
    rec.disconnect()


@contextmanager
def recording(path: str | Path, app_id: str, run_info: Mapping[str, object]) -> Iterator[rr.RecordingStream]:
    """``with recording(path, app_id, run_info) as rec: ...``; closes (flushes) on any exit."""
    rec = open_recording(path, app_id, run_info)
    try:
        yield rec
    finally:
        close_recording(rec)


#: runs recorded in one session start at multiples of this many steps on their timeline
RUN_STRIDE = 100


def _next_start(start: int, length: int) -> int:
    """The first multiple of RUN_STRIDE at least 10 steps after a run of ``length`` from ``start``."""
    return -(-(start + length + 10) // RUN_STRIDE) * RUN_STRIDE


class SessionRecording:
    """One ``.rrd`` for a session of many runs (e.g. one browser tab of the explorer).

    Identify runs go to the ``step`` timeline at ``t0 = 0, 100, 200, ...`` and closed loops to
    ``mpc_step`` at ``m0 = 0, 300, ...`` (the next multiple of :data:`RUN_STRIDE` after the
    previous run), so runs sit side by side and never overwrite each other. All methods are
    thread-safe; after :meth:`close` (idempotent, flushes) logging calls are ignored, so a
    request racing a shutdown cannot fail.
    """

    def __init__(self, path: str | Path, app_id: str, run_info: Mapping[str, object]) -> None:
        self.path = check_output_path(path)
        self.rec = open_recording(self.path, app_id, run_info)
        self._lock = threading.Lock()
        self._next_step = 0
        self._next_mpc_step = 0
        self.closed = False

    def log_identify(self, result, frames=None) -> int | None:
        """Log a :class:`vcnode.scenario.IdentifyResult`; returns its ``t0`` (None if closed)."""
        with self._lock:
            if self.closed:
                return None
            t0 = self._next_step
            log_identify_run(self.rec, result, t0=t0, frames=frames)
            self._next_step = _next_start(t0, len(result.window_state) + 1 + len(result.truth_state))
            return t0

    def log_mpc(self, result) -> int | None:
        """Log a :class:`vcnode.scenario.MPCResult`; returns its ``m0`` (None if closed)."""
        with self._lock:
            if self.closed:
                return None
            m0 = self._next_mpc_step
            log_mpc_run(self.rec, result, m0=m0)
            self._next_mpc_step = _next_start(m0, len(result.states))
            return m0

    def close(self, timeout_s: float = 10.0) -> None:
        """Flush and close the file (safe to call more than once, from any thread)."""
        with self._lock:
            if not self.closed:
                self.closed = True
                close_recording(self.rec, timeout_s)

    def __enter__(self) -> SessionRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
