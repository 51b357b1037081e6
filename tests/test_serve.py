"""``vcnode-app serve`` as a subprocess: taken ports give a clear error, port 0 a free port,
SIGTERM a clean shutdown (recordings flushed)."""

from __future__ import annotations

import signal
import socket
import time
import urllib.request
from pathlib import Path

import pytest

from app.ports import PortInUseError, bind_listening_socket, reserve_port
from serve_process import serve_popen

pytestmark = pytest.mark.server

def _listening() -> socket.socket:
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(1)
    return sock


def test_bind_helpers_name_the_taken_port() -> None:
    with _listening() as taken:
        port = taken.getsockname()[1]
        with pytest.raises(PortInUseError, match=f"port {port} on 127.0.0.1 is already in use"):
            bind_listening_socket("127.0.0.1", port)
        with pytest.raises(PortInUseError, match="pass 0"):
            reserve_port("127.0.0.1", port)
    assert reserve_port("127.0.0.1", 0) > 0


@pytest.mark.parametrize("which", ["--port", "--viser-port"])
def test_taken_port_is_a_clear_error(which: str) -> None:
    with _listening() as taken:
        port = str(taken.getsockname()[1])
        other = "--viser-port" if which == "--port" else "--port"
        proc = serve_popen(which, port, other, "0", "--no-recordings")
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, (out, err)
    assert f"error: port {port} on 127.0.0.1 is already in use" in err
    assert "Traceback" not in err


def test_missing_model_is_a_clear_error(tmp_path: Path) -> None:
    proc = serve_popen("--model", str(tmp_path / "nope"), "--port", "0", "--viser-port", "0", "--no-recordings")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "cannot load the model" in err and "Traceback" not in err


def test_free_ports_url_and_clean_sigterm(tmp_path: Path) -> None:
    recordings = tmp_path / "rec"
    proc = serve_popen("--port", "0", "--viser-port", "0", "--recordings", str(recordings))
    url = None
    lines: list[str] = []
    deadline = time.time() + 90
    assert proc.stdout is not None
    while time.time() < deadline and url is None:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("vcnode explorer: http://"):
            url = line.split()[2]
    assert url is not None, "".join(lines) + (proc.stderr.read() if proc.stderr else "")
    assert any(line.startswith("port 0: using free HTTP port") for line in lines)
    with urllib.request.urlopen(url + "api/health", timeout=10) as r:
        assert r.status == 200
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "recordings flushed" in out and out.rstrip().endswith("explorer stopped"), out
    assert recordings.is_dir()
