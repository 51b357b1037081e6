"""Crash-safe recordings and a recordings folder that serves only its own files.

SIGKILL leaves a tab's ``.rrd`` without its footer; the next server on the folder repairs it
(and says so), after which it passes ``rerun rrd verify`` with everything logged before the
kill in it. A symbolic link in the folder is neither listed nor served, wherever it points.
Real ``vcnode-app serve`` processes and a headless viser tab over the real websocket.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import httpx
import pytest
from rerun.chunk import RrdReader

from serve_process import get_json, wait_for
from vcnode.recording import layout as L
from vcnode.recording.session import open_marker
from vcnode.recording.viewer import private_env, rerun_binary
from viser_wire import ViserClient

pytestmark = pytest.mark.server


def _verify(paths: list[Path], home: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(rerun_binary()), "rrd", "verify", *map(str, paths)], env=private_env(home),
                          capture_output=True, text=True, timeout=120)


def test_a_recording_killed_with_sigkill_is_repaired_at_the_next_start(start_explorer, tmp_path: Path) -> None:
    folder = tmp_path / "recordings"
    server = start_explorer(recordings=folder)
    client = ViserClient(server.viser_port)
    try:
        def identified(count: int):
            sessions = get_json(f"{server.url}/api/sessions")
            return sessions if sessions and sessions[0]["identify_count"] >= count and not sessions[0]["busy"] else None

        wait_for("the first identification", lambda: identified(1))
        client.set_value("g (m/s²)", 12.5)
        shown = wait_for("the identification at g = 12.5", lambda: (s := identified(2)) and
                         s[0]["identify"]["g"] == 12.5 and s)[0]
        time.sleep(1.2)  # the promise: what was logged a second before the kill is kept
        (path,) = folder.glob("*.rrd")
        assert open_marker(path).exists()  # still being written
        assert server.stop(signal.SIGKILL) == -signal.SIGKILL
    finally:
        client.close()
    assert _verify([path], tmp_path / "home").returncode != 0  # no footer: verify fails as it stands

    again = start_explorer(recordings=folder)
    assert any(f"repaired {path.name}" in line for line in again.out), again.out
    assert not open_marker(path).exists()
    done = _verify([path], tmp_path / "home")
    assert done.returncode == 0, done.stdout + done.stderr
    store = RrdReader(str(path)).stream().collect()
    params = store.reader(index=L.STEP, contents=L.IDENTIFY_PARAMS).to_pandas()
    g = [v[0] for v in params[f"{L.IDENTIFY_PARAMS}:g"]]
    assert len(g) == shown["identify_count"] and g[-1] == 12.5  # both runs, the last one complete
    mean = store.reader(index=L.STEP, contents=L.series(L.THETA, L.MEAN_ROLE)).to_pandas()
    assert int(mean[L.STEP].max()) == int(params[L.STEP].max()) + 60
    listed = get_json(f"{again.url}/api/recordings")["recordings"]
    assert [r["name"] for r in listed] == [path.name] and not listed[0]["active"]


def test_symbolic_links_in_the_recordings_folder_are_refused(start_explorer, tmp_path: Path) -> None:
    folder = tmp_path / "recordings"
    folder.mkdir()
    secret = tmp_path / "secret.rrd"
    secret.write_bytes(b"RRF2 not yours")
    os.symlink(secret, folder / "outside.rrd")
    os.symlink("/etc/passwd", folder / "passwd.rrd")
    (folder / "inside.rrd").write_bytes(b"RRF2 a recording")
    os.symlink(folder / "inside.rrd", folder / "alias.rrd")  # even one that stays inside
    server = start_explorer(recordings=folder)
    names = [r["name"] for r in get_json(f"{server.url}/api/recordings")["recordings"]]
    assert names == ["inside.rrd"]
    for name in ("outside.rrd", "passwd.rrd", "alias.rrd", "..%2Fsecret.rrd", ".inside.rrd"):
        r = httpx.get(f"{server.url}/recordings/{name}", timeout=20)
        assert r.status_code == 404, (name, r.status_code)
        assert b"not yours" not in r.content and b"root:" not in r.content
    r = httpx.get(f"{server.url}/recordings/inside.rrd", timeout=20)
    assert r.status_code == 200 and r.content == b"RRF2 a recording"
