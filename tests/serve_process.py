"""Helpers for tests that run ``vcnode-app serve`` as a real subprocess on 127.0.0.1."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

VCNODE_APP = shutil.which("vcnode-app") or str(Path(sys.executable).with_name("vcnode-app"))
SERVE_ENV = {**os.environ, "MUJOCO_GL": "egl", "RERUN_ANALYTICS": "0"}


def serve_popen(*args: str, **kwargs: Any) -> subprocess.Popen:
    """``vcnode-app serve ARGS`` with text pipes for stdout and stderr."""
    return subprocess.Popen([VCNODE_APP, "serve", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=SERVE_ENV, **kwargs)


def start_serve(recordings: Path, timeout: float = 120.0) -> tuple[subprocess.Popen, str, int]:
    """Start serve on free ports recording to ``recordings``; wait for its URL line.

    Returns (process, base URL without trailing slash, viser port)."""
    proc = serve_popen("--port", "0", "--viser-port", "0", "--recordings", str(recordings))
    assert proc.stdout is not None
    url, viser_port, lines, deadline = None, None, [], time.time() + timeout
    while url is None and time.time() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("vcnode explorer: http://"):
            url = line.split()[2].rstrip("/")
            viser_port = int(line.split("viser GUI on port ")[1].split(";")[0])
    if url is None or viser_port is None:
        proc.kill()
        raise AssertionError("server did not start:\n" + "".join(lines) + (proc.stderr.read() if proc.stderr else ""))
    return proc, url, viser_port


def get_json(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.load(r)


def wait_for(what: str, check: Callable[[], Any], timeout: float = 90.0, interval: float = 0.25) -> Any:
    """Poll ``check`` until it returns something truthy; fail naming ``what`` after ``timeout`` s."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = check()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def stop_and_read_recording(proc: subprocess.Popen, recordings: Path) -> Any:
    """SIGTERM the server ``proc`` (it flushes its tab's recording), check it exits cleanly, and
    return the one ``.rrd`` in ``recordings`` as a Rerun chunk store."""
    import signal

    from rerun.chunk import RrdReader

    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 0
    (path,) = sorted(Path(recordings).glob("*.rrd"))
    return RrdReader(str(path)).stream().collect()
