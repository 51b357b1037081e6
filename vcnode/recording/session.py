"""Open and close one ``.rrd`` recording of a run (CLI) or of a browser session (server).

>>> rec = open_recording("run.rrd", "vcnode", {"g": 10.0, "m": 1.0, "l": 1.0, "seed": 0})
>>> ...                                    # vcnode.recording.log.log_*(rec, ...)
>>> close_recording(rec)                   # flush + disconnect: the file is complete

A server that records a whole browser session (several runs) uses :class:`SessionRecording`,
which places run k of each kind at its own stretch of the timeline and is thread-safe.
While it is open, a marker ``.<name>.rrd.open`` (holding the writer's process id) sits
beside the file; :meth:`SessionRecording.close` writes the footer, removes the marker and
releases the stream's threads. A process killed with SIGKILL leaves the marker: the file
then lacks its footer (``rerun rrd verify`` fails) but holds everything flushed, which the
stream does about every 0.2 s, and every run is flushed when it is logged.
:func:`unfinished_recordings` finds such files and :func:`repair_recording` rewrites one
with ``rerun rrd merge`` into a file that verifies, keeping its data and modification time.

Each call makes its own :class:`rerun.RecordingStream` (never the global one) with its own
recording id and a file sink, so any number of sessions can record side by side in one
process without mixing. Nothing leaves the machine: the stream only writes the file (the
Python SDK sends no usage data; see :mod:`vcnode.recording.viewer` for the CLI/viewer).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import tempfile
import threading
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from vcnode.recording import layout as L
from vcnode.recording.blueprint import build_blueprint
from vcnode.recording.log import log_identify_run, log_mpc_run, log_scene_setup, log_timelines

#: keys of ``run_info`` that must be finite numbers: gravity (m/s²), mass (kg), length (m)
REQUIRED_PARAMS = ("g", "m", "l")

#: held around every Rerun call of this module: rerun-sdk 0.41's sweep of released streams
#: (:func:`_release_stream_threads`) deadlocks when another thread opens, logs to or closes a
#: stream at the same time (measured: 8 threads opening and closing recordings hang for good
#: without it, finish in 1.4 s with it)
_RERUN = threading.RLock()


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


#: significant digits of the numbers in a recording's text (the values themselves keep theirs)
TEXT_DIGITS = 4


def rounded(value: object, digits: int = TEXT_DIGITS) -> object:
    """``value`` with every float (also inside dicts and lists) rounded to ``digits``
    significant digits, for text a person reads."""
    if isinstance(value, float):
        return float(f"{value:.{digits}g}") if math.isfinite(value) else value
    if isinstance(value, Mapping):
        return {k: rounded(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [rounded(v, digits) for v in value]
    return value


def _markdown(app_id: str, recording_id: str, run_info: Mapping[str, object]) -> str:
    lines = [f"# {app_id}", "", f"recording `{recording_id}`", ""]
    card = run_info.get("card")
    for key, value in run_info.items():
        if key != "card":
            lines.append(f"- **{key}**: {rounded(value)}")
    if card is not None:
        lines += ["", "## model card", "", "```json", json.dumps(rounded(card), indent=2, default=str), "```"]
    return "\n".join(lines)


def _scalar_values(run_info: Mapping[str, object], required: Sequence[str] = REQUIRED_PARAMS) -> dict[str, object]:
    """The entries of ``run_info`` Rerun can store as one value each (numbers, bools, strings);
    the ``required`` parameters (g, m, l) always as floats (Rerun keeps one type per value name
    across entities)."""
    values = {str(k): v for k, v in run_info.items() if isinstance(v, (bool, int, float, str)) and k != "card"}
    values.update({name: float(run_info[name]) for name in required})
    return values


@dataclass(frozen=True)
class RecordingFamily:
    """What differs between the recordings of two system families (the pendulum's,
    :data:`PENDULUM`, and the cart-pole's, :data:`vcnode.recording.cartpole.CARTPOLE`): the
    parameters ``run_info`` must hold, the blueprint (``blueprint(timeline)``), the static
    setup, and how one identify run (``log_identify(rec, result, t0, frames)``, which covers
    ``identify_steps(result)`` steps) and one closed loop (``log_mpc(rec, result, m0)``) are logged."""

    required: tuple[str, ...]
    blueprint: Callable[[str], rrb.Blueprint]
    setup: Callable[[rr.RecordingStream], None]
    log_identify: Callable[..., None]
    log_mpc: Callable[..., None]
    identify_steps: Callable[[object], int]


def _pendulum_blueprint(timeline: str) -> rrb.Blueprint:
    return build_blueprint(timeline)


#: the pendulum's recordings (the default of :func:`open_recording` and :class:`SessionRecording`)
PENDULUM = RecordingFamily(
    required=REQUIRED_PARAMS, blueprint=_pendulum_blueprint, setup=log_scene_setup,
    log_identify=lambda rec, result, t0, frames=None: log_identify_run(rec, result, t0=t0, frames=frames),
    log_mpc=lambda rec, result, m0: log_mpc_run(rec, result, m0=m0),
    identify_steps=lambda result: len(result.window_state) + 1 + len(result.truth_state))


def open_recording(path: str | Path, app_id: str, run_info: Mapping[str, object],
                   recording_id: str | None = None, *, timeline: str = L.STEP,
                   eigenvalues: Sequence[complex] | None = None,
                   family: RecordingFamily | None = None) -> rr.RecordingStream:
    """Start a recording that streams into ``path`` (a new or overwritten ``.rrd`` file).

    ``run_info`` must hold ``g`` (m/s²), ``m`` (kg) and ``l`` (m); anything else (seed,
    model path, solver, a ``card`` dict with the model card, ...) is kept too. They are
    logged as static data: ``/run/info`` (Markdown) and ``/run/params`` (values), and as the
    recording's properties. The default blueprint goes into the file, opening on ``timeline``
    (``step``: the identification; ``mpc_step``: the swing-up's tab) with the eigenvalue view
    zoomed to ``eigenvalues`` (the λ to keep in view; default: near λ = 1). Raises
    :class:`RecordingError` for a bad path or missing/non-finite parameters. ``family``
    (default :data:`PENDULUM`): another family's parameters, blueprint and static setup
    (``eigenvalues`` is the pendulum's only).
    """
    path = check_output_path(path)
    family = family or PENDULUM
    for name in family.required:
        value = run_info.get(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise RecordingError(f"run_info needs a finite number {name!r} (the parameters "
                                 f"{', '.join(family.required)}), got {value!r}")
    recording_id = recording_id or uuid.uuid4().hex
    blueprint = build_blueprint(timeline, eigenvalues=eigenvalues) if family is PENDULUM else family.blueprint(timeline)
    with _RERUN:
        return _open_stream(path, app_id, run_info, recording_id, blueprint, family)


def _open_stream(path: Path, app_id: str, run_info: Mapping[str, object], recording_id: str,
                 blueprint: rrb.Blueprint, family: RecordingFamily | None = None) -> rr.RecordingStream:
    family = family or PENDULUM
    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    rec.set_log_tick_enabled(False)
    rec.set_log_time_enabled(False)
    try:
        _save_with_blueprint(rec, path, app_id, blueprint)
    except Exception as exc:  # e.g. permission denied
        raise RecordingError(f"cannot write {str(path)!r}: {exc}") from exc
    # first, in a batch of its own: the timelines the blueprint names exist from the recording's
    # first entry on any timeline (before it: only the SDK's static properties), so a viewer
    # reading the file never holds a blueprint whose timeline it has not seen
    log_timelines(rec)
    rec.flush(timeout_sec=0.0)
    values = _scalar_values(run_info, family.required)
    rec.send_recording_name(str(run_info.get("name", path.stem)))
    rec.send_property("run", rr.AnyValues(**values))
    rec.log(L.RUN_PARAMS, rr.AnyValues(**values), static=True)
    rec.log(L.RUN_INFO, rr.TextDocument(_markdown(app_id, recording_id, run_info), media_type=rr.MediaType.MARKDOWN),
            static=True)
    family.setup(rec)
    return rec


def _save_with_blueprint(rec: rr.RecordingStream, path: Path, app_id: str, blueprint: rrb.Blueprint) -> None:
    """``rec.save(path, default_blueprint=blueprint)`` without its leak: in rerun-sdk
    0.41 that call builds a blueprint stream that is never released (a batcher and a stream
    thread per file, for good). Here the blueprint stream is built the same way, handed to the
    file sink and then disconnected, so it goes with its threads. Falls back to ``save`` if
    the SDK's internals differ."""
    from rerun import bindings
    from rerun.recording_stream import RecordingStream

    try:
        stream = RecordingStream._from_native(bindings.new_blueprint(
            application_id=app_id, make_default=False, make_thread_default=False, default_enabled=True))
        stream.set_time("blueprint", sequence=0)
        blueprint.to_blueprint()._log_to_stream(stream)
        memory = stream.memory_recording()
    except (AttributeError, TypeError):  # another rerun-sdk: its own way
        rec.save(path, default_blueprint=blueprint)
        return
    try:
        bindings.save(path=str(path), default_blueprint=memory.storage, recording=rec.to_native(), write_footer=True)
    finally:
        stream.disconnect()
        del stream, memory
        _release_stream_threads()


def close_recording(rec: rr.RecordingStream, timeout_s: float = 10.0) -> None:
    """Flush everything logged so far into the file and close it (footer written); safe to
    call twice and from a signal handler's ``finally``."""
    with _RERUN:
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
#: suffix of the marker beside an open session recording (``.<name>.rrd.open``)
OPEN_MARKER = ".open"


def open_marker(path: str | Path) -> Path:
    """The marker that says ``path`` is still being written: ``.<name>.open`` beside it."""
    path = Path(path)
    return path.with_name(f".{path.name}{OPEN_MARKER}")


def _release_stream_threads() -> None:
    """Let Rerun drop the native streams no Python object refers to any more: each keeps a
    batcher and a ``RecordingStream`` thread until this sweep (rerun-sdk 0.41)."""
    from rerun import bindings

    cleanup = getattr(bindings, "flush_and_cleanup_orphaned_recordings", None)
    if cleanup is not None:
        with _RERUN:
            cleanup()


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # this process opens its own recordings only after it has repaired
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def unfinished_recordings(folder: str | Path) -> list[Path]:
    """The ``.rrd`` files in ``folder`` whose writer died before closing them (their marker is
    still there and its process is gone). A marker whose ``.rrd`` is missing is removed."""
    out = []
    for marker in sorted(Path(folder).glob(f".*.rrd{OPEN_MARKER}")):
        path = marker.with_name(marker.name[1:-len(OPEN_MARKER)])
        try:
            pid = int(marker.read_text().strip() or 0)
        except (OSError, ValueError):
            pid = 0
        if pid and _pid_alive(pid):
            continue  # another live process is writing it
        if path.is_file() and not path.is_symlink():
            out.append(path)
        else:
            marker.unlink(missing_ok=True)
    return out


def _rerun(args: list[str], home: str, timeout_s: float) -> subprocess.CompletedProcess:
    from vcnode.recording.viewer import private_env, rerun_binary

    return subprocess.run([str(rerun_binary()), *args], env=private_env(home), capture_output=True, text=True,
                          timeout=timeout_s)


def repair_recording(path: str | Path, timeout_s: float = 120.0) -> Path:
    """Rewrite an unfinished ``.rrd`` (no footer: its writer was killed) into one that passes
    ``rerun rrd verify``, in place, with the same modification time; removes its marker.
    Everything the file holds is kept (``rerun rrd merge --continue-on-error``). Raises
    :class:`RecordingError` if the file cannot be read or the result does not verify (the
    original is then left as it was)."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.repair.rrd")
    stat = path.stat()
    try:
        with tempfile.TemporaryDirectory(prefix="vcnode-rerun-") as home:
            merged = _rerun(["rrd", "merge", "--continue-on-error", str(path), "-o", str(tmp)], home, timeout_s)
            if merged.returncode != 0 or not tmp.is_file():
                raise RecordingError(f"cannot read {path.name}: {(merged.stderr or merged.stdout).strip()[-300:]}")
            verified = _rerun(["rrd", "verify", str(tmp)], home, timeout_s)
            if verified.returncode != 0:
                raise RecordingError(f"the repaired {path.name} does not verify: "
                                     f"{(verified.stderr or verified.stdout).strip()[-300:]}")
        os.utime(tmp, ns=(stat.st_atime_ns, stat.st_mtime_ns))
        os.replace(tmp, path)
    except subprocess.TimeoutExpired:
        raise RecordingError(f"repairing {path.name} took longer than {timeout_s:g} s") from None
    finally:
        tmp.unlink(missing_ok=True)
    open_marker(path).unlink(missing_ok=True)
    return path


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

    def __init__(self, path: str | Path, app_id: str, run_info: Mapping[str, object],
                 family: RecordingFamily | None = None) -> None:
        self.family = family or PENDULUM
        self.path = check_output_path(path)
        self.marker = open_marker(self.path)
        try:
            self.marker.write_text(str(os.getpid()))
        except OSError as exc:
            raise RecordingError(f"cannot write {str(self.marker)!r}: {exc}") from exc
        try:
            self.rec: rr.RecordingStream | None = open_recording(self.path, app_id, run_info, family=self.family)
        except BaseException:
            self.marker.unlink(missing_ok=True)
            raise
        self._lock = threading.Lock()
        self._next_step = 0
        self._next_mpc_step = 0
        self.closed = False

    def log_identify(self, result, frames=None) -> int | None:
        """Log a :class:`app.scenario.IdentifyResult` (or the family's); returns its ``t0`` (None if closed)."""
        with self._lock, _RERUN:
            if self.closed:
                return None
            t0 = self._next_step
            self.family.log_identify(self.rec, result, t0, frames)
            self.rec.flush(timeout_sec=0.0)  # on its way to the file now, not at the next batch
            self._next_step = _next_start(t0, self.family.identify_steps(result))
            return t0

    def log_mpc(self, result) -> int | None:
        """Log a :class:`app.scenario.MPCResult` (or the family's); returns its ``m0`` (None if closed)."""
        with self._lock, _RERUN:
            if self.closed:
                return None
            m0 = self._next_mpc_step
            self.family.log_mpc(self.rec, result, m0)
            self.rec.flush(timeout_sec=0.0)
            self._next_mpc_step = _next_start(m0, len(result.states))
            return m0

    def close(self, timeout_s: float = 10.0) -> None:
        """Flush and close the file (footer written), remove its marker and release the
        stream's threads (safe to call more than once, from any thread)."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            rec, self.rec = self.rec, None
            with _RERUN:
                try:
                    if rec is not None:
                        close_recording(rec, timeout_s)
                finally:
                    del rec  # the stream's __del__ calls into Rerun too: under the lock
                    self.marker.unlink(missing_ok=True)
        _release_stream_threads()

    def __enter__(self) -> SessionRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
