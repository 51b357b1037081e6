"""``vcnode-app view``: a recording served on 127.0.0.1 only, privately, and nothing left behind."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from vcnode.recording import log as rlog
from vcnode.recording.session import close_recording, open_recording
from vcnode.recording.viewer import ViewerError, check_rrd, start_web_viewer
from vcnode.systems.mujoco_pendulum import MujocoPendulumSim

pytestmark = pytest.mark.browser

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rrd(tmp_path_factory) -> Path:
    """A small real recording: 30 steps of the MuJoCo pendulum swinging under a constant torque."""
    path = tmp_path_factory.mktemp("view") / "swing.rrd"
    sim = MujocoPendulumSim(params=(9.0, 1.0, 1.0))
    sim.reset((np.pi - 0.4, 0.0))
    states = np.array([sim.step(0.3) for _ in range(30)])
    rec = open_recording(path, "vcnode-test", {"g": 9.0, "m": 1.0, "l": 1.0})
    rlog.log_window(rec, states[:, 0], states[:, 1], np.full(30, 0.3))
    close_recording(rec)
    return path


def _no_display_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _descendants(pid: int) -> set[int]:
    found, todo = set(), [pid]
    while todo:
        parent = todo.pop()
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                children = (task / "children").read_text().split()
            except OSError:
                continue
            for child in map(int, children):
                if child not in found:
                    found.add(child)
                    todo.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _listening_addresses(port: int) -> set[str]:
    """Local IPv4/IPv6 addresses (hex, as in /proc/net/tcp*) listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:
                found.add(address)
    return found


def _get(url: str):
    with urllib.request.urlopen(url, timeout=10) as response:
        return response.status, dict(response.headers), response.read()


@pytest.mark.parametrize("stop_signal", [signal.SIGTERM, signal.SIGINT])
def test_view_serves_the_file_on_loopback_and_stops_every_process(rrd, stop_signal):
    process = subprocess.Popen([sys.executable, "-m", "app.cli", "view", str(rrd)], cwd=REPO, env=_no_display_env(),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = process.stdout.readline()
        match = re.search(r"(http://127\.0\.0\.1:(\d+)/\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1%3A(\d+)%2Fproxy)", line)
        assert match, f"no URL in {line!r}; stderr: {process.stderr.read() if process.poll() is not None else ''}"
        url, web_port, grpc_port = match.group(1), int(match.group(2)), int(match.group(3))
        status, headers, body = _get(url)
        assert status == 200 and b"<title>Rerun Viewer</title>" in body
        assert b"fonts.googleapis.com" not in body  # the page loads nothing from outside
        assert f"connect-src 'self' http://127.0.0.1:{grpc_port}" in headers["Content-Security-Policy"]
        status, _, wasm = _get(f"http://127.0.0.1:{web_port}/re_viewer_bg.wasm")
        assert status == 200 and wasm[:4] == b"\0asm"
        for port in (web_port, grpc_port):
            assert _listening_addresses(port) == {"0100007F"}, f"port {port} is not bound to 127.0.0.1 only"
        children = _descendants(process.pid)
        assert children, "the viewer binary should run as a child process"
        process.send_signal(stop_signal)
        assert process.wait(timeout=20) == 0
        deadline = time.monotonic() + 5
        while any(map(_alive, children)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [pid for pid in children if _alive(pid)], "a viewer process outlived `view`"
        assert not _listening_addresses(web_port) and not _listening_addresses(grpc_port)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


@pytest.mark.parametrize("name, content, message", [
    ("missing.rrd", None, "no such file"),
    ("notes.txt", b"hello", "is not a .rrd file"),
    ("fake.rrd", b"hello world", "is not a Rerun recording"),
    ("folder.rrd", "dir", "is a folder"),
])
def test_view_rejects_bad_paths_with_one_clear_error(tmp_path, name, content, message):
    path = tmp_path / name
    if content == "dir":
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(ViewerError, match=message):
        check_rrd(path)
    done = subprocess.run([sys.executable, "-m", "app.cli", "view", str(path)], cwd=REPO, env=_no_display_env(),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], done.stderr


def test_the_web_viewer_page_only_talks_to_127_0_0_1(rrd):
    """A real browser opens the page: it loads the recording over the local gRPC port and
    requests nothing from any other host (no fonts, no usage data, no version check)."""
    from playwright.sync_api import sync_playwright

    viewer = start_web_viewer(rrd)
    requests: list[str] = []
    try:
        with sync_playwright() as playwright, tempfile.TemporaryDirectory() as profile:
            context = playwright.chromium.launch_persistent_context(
                profile, executable_path=shutil.which("chromium"), headless=True,
                args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
            context.on("request", lambda request: requests.append(request.url))
            page = context.new_page()
            page.goto(viewer.url)
            deadline = time.monotonic() + 40
            while time.monotonic() < deadline and not any("ReadMessages" in r for r in requests):
                page.wait_for_timeout(250)
            page.wait_for_timeout(2000)  # let the app start up fully (analytics, version check)
            context.close()
    finally:
        viewer.stop()
    assert any(f"127.0.0.1:{viewer.grpc_port}/" in r and "ReadMessages" in r for r in requests), requests
    outside = [r for r in requests if not r.startswith("http://127.0.0.1:")]
    assert not outside, outside


def test_the_native_viewer_cannot_reach_the_internet(rrd):
    """The native viewer asks api.github.com for new releases at start, whatever the analytics
    setting; its HTTP goes to our local black hole, which refuses it. (``--headless``: no
    display here; the request is made before the first frame.)"""
    from vcnode.recording.viewer import start_native_viewer

    viewer = start_native_viewer(rrd, extra_args=("--headless",), env=_no_display_env())
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not any("api.github.com" in line for line in viewer.blocked):
            time.sleep(0.05)
        assert any(line.startswith("CONNECT api.github.com:443") for line in viewer.blocked), (viewer.blocked, viewer.log_tail())
        assert "Welcome to Rerun" not in viewer.log_tail(100_000)
        events = viewer.home / "data" / "rerun" / "analytics"
        assert not events.exists() or not any(events.iterdir()), "the viewer queued an analytics event"
    finally:
        viewer.stop()
    assert not viewer.alive()
