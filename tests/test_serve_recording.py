"""A ``vcnode-app serve`` recording is complete and readable after SIGINT and after SIGTERM.

The server runs as a subprocess on free 127.0.0.1 ports; a viser client without a browser (a
``websockets`` client speaking viser's wire format: subprotocol ``viser-v<version>``, msgpack
messages, the first one a ``ViewerCameraMessage``) opens a tab, which identifies on connect;
it then moves the gravity slider (a ``GuiUpdateMessage``), which identifies again. Once
``/api/sessions`` shows that result, the signal stops the server; the exit code is 0, and the
tab's ``.rrd`` reads back with both identifications (the last one equal to what the API
showed) and passes ``rerun rrd verify``.
"""

from __future__ import annotations

import signal
import subprocess
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
import zstandard
from rerun.chunk import RrdReader
from viser._messages import GuiUpdateMessage, ViewerCameraMessage
from websockets.sync.client import ClientConnection, connect

from vcnode.recording import layout as L
from serve_process import get_json, start_serve, wait_for

from vcnode.recording.viewer import private_env, rerun_binary

pytestmark = pytest.mark.server

G_SLIDER_LABEL = "g (m/s²)"
NEW_G = 11.3


def _server_messages(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one server -> client frame: [8 B size][8 B compressed size][zstd msgpack]..."""
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


class ViserClient:
    """A headless viser client: sends the camera, reads every server frame in a thread and
    remembers the GUI sliders by label (``sliders[label] = uuid``)."""

    def __init__(self, port: int) -> None:
        self.ws: ClientConnection = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                                            max_size=None, open_timeout=20)
        self.sliders: dict[str, str] = {}
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.send(ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 4.2, 0.3), fov=1.0, near=0.01,
                                      far=100.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
                                      up_direction=(0.0, 0.0, 1.0)))

    def send(self, message: Any) -> None:
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if not isinstance(frame, bytes):
                    continue
                for message in _server_messages(frame):
                    if message.get("type") == "GuiSliderMessage":
                        with self._lock:
                            self.sliders[message["props"]["label"]] = message["uuid"]
        except Exception:  # the server went away: the reader ends
            return

    def slider(self, label: str) -> str | None:
        with self._lock:
            return self.sliders.get(label)

    def close(self) -> None:
        self.ws.close()
        self._reader.join(timeout=5)


def _settled(url: str, check: Callable[[dict[str, Any]], bool]) -> dict[str, Any] | None:
    """The one session once it is idle (its last result recorded) and ``check`` holds."""
    sessions = get_json(f"{url}/api/sessions")
    if len(sessions) == 1 and not sessions[0]["busy"] and "identify" in sessions[0] and check(sessions[0]):
        return sessions[0]
    return None


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_tabs_recording_is_complete_after_the_signal(tmp_path: Path, signum: signal.Signals) -> None:
    recordings = tmp_path / "recordings"
    proc, url, viser_port = start_serve(recordings)
    client = None
    try:
        client = ViserClient(viser_port)
        # the tab identifies on connect, with the nominal pendulum
        first = wait_for("the identification on connect", lambda: _settled(url, lambda s: s["identify_count"] >= 1))
        g0 = first["identify"]["g"]
        assert g0 == pytest.approx(10.0)
        uuid = wait_for("the g slider", lambda: client.slider(G_SLIDER_LABEL))
        client.send(GuiUpdateMessage(uuid=uuid, updates={"value": NEW_G}))
        shown = wait_for("the identification after moving g",
                      lambda: _settled(url, lambda s: s["identify"]["g"] == pytest.approx(NEW_G)))
        assert shown["identify_count"] >= 2 and shown["last_error"] is None
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=60)
    finally:
        if client is not None:
            client.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, err
    assert "recordings flushed" in out and out.rstrip().endswith("explorer stopped"), out

    (path,) = sorted(recordings.glob("*.rrd"))
    store = RrdReader(str(path)).stream().collect()
    entities = {line.split()[0] for line in store.summary().splitlines() if line.startswith("/")}
    expected = {L.RUN_INFO, L.RUN_PARAMS, L.IDENTIFY_PARAMS, L.EIG_IDENTIFIED, L.series(L.THETA, L.WINDOW_ROLE),
                L.series(L.THETA, L.TRUTH_ROLE), L.series(L.THETA, L.MEAN_ROLE), L.PENDULUM_TRUE}
    assert expected <= entities, sorted(expected - entities)
    params = store.reader(index=L.STEP, contents=L.IDENTIFY_PARAMS).to_pandas()
    steps = params[L.STEP].to_numpy().astype(int)
    g = np.array([v[0] for v in params[f"{L.IDENTIFY_PARAMS}:g"]])
    assert len(steps) == shown["identify_count"] and steps[0] == 0 and np.all(np.diff(steps) > 0)
    assert g[0] == pytest.approx(g0) and g[-1] == pytest.approx(NEW_G)
    # the last recorded run is the one the API showed
    eig = store.reader(index=L.STEP, contents=L.EIG_IDENTIFIED).to_pandas()
    last = np.array([list(p) for p in eig[f"{L.EIG_IDENTIFIED}:Points2D:positions"].iloc[-1]], dtype=np.float64)
    np.testing.assert_allclose(last, np.array(shown["identify"]["eigenvalues"]), atol=1e-5)
    mean = store.reader(index=L.STEP, contents=L.series(L.THETA, L.MEAN_ROLE)).to_pandas()
    assert int(mean[L.STEP].max()) == int(steps[-1]) + 60  # the last run's prediction is all there
    done = subprocess.run([str(rerun_binary()), "rrd", "verify", str(path)], env=private_env(tmp_path / "home"),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "verified without error" in done.stdout + done.stderr
