"""A headless viser client for tests: the real websocket and viser 1.1's wire format.

Subprotocol ``viser-v<version>``; client -> server frames are msgpack, server -> client
frames ``[8 B size][8 B compressed size][zstd msgpack]``; the first message is a
``ViewerCameraMessage`` (only then is the connection a client, and the explorer builds its
tab). The client remembers every GUI element by label (``uuid(label)``), the last
content of each markdown element, each element's visibility and, per uPlot chart (found by
its y axis title), how often its data arrived, so a test can move a control as a page would
and read what the tab shows.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import msgspec
import viser
import zstandard
from websockets.sync.client import ClientConnection, connect

CAMERA = {"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (0.0, 4.2, 0.3), "fov": 1.0,
          "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640, "look_at": (0.0, 0.0, 0.0),
          "up_direction": (0.0, 0.0, 1.0)}


def server_messages(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one server -> client frame."""
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


class ViserClient:
    """One browser tab without a browser (see the module docstring). ``origin``: the
    ``Origin`` header of the handshake, as a page at that origin would send it."""

    def __init__(self, port: int, origin: str | None = None, camera: bool = True, open_timeout: float = 30) -> None:
        headers = {"Origin": origin} if origin is not None else None
        self.ws: ClientConnection = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                                            max_size=None, open_timeout=open_timeout, additional_headers=headers)
        self._lock = threading.Lock()
        self._uuids: dict[str, str] = {}
        self._markdown: dict[str, str] = {}
        self._plots: dict[str, str | None] = {}  # uuid -> the y axis title of a uPlot chart
        self._plot_data: dict[str, int] = {}  # uuid -> data messages so far (its first included)
        self._visible: dict[str, bool] = {}  # uuid -> the element's last visibility
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        if camera:
            self.send(CAMERA)

    def send(self, message: dict[str, Any]) -> None:
        self.ws.send(msgspec.msgpack.encode(message))

    def set_value(self, label: str, value: Any, timeout: float = 60) -> None:
        """Send a new value for the control labelled ``label`` (as moving it would)."""
        uuid = self.wait_uuid(label, timeout)
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

    def wait_uuid(self, label: str, timeout: float = 60) -> str:
        deadline = time.time() + timeout
        while time.time() < deadline:
            with self._lock:
                if label in self._uuids:
                    return self._uuids[label]
            time.sleep(0.05)
        raise AssertionError(f"no GUI element labelled {label!r} within {timeout} s")

    def markdown_containing(self, text: str) -> str | None:
        """The content of a markdown element that contains ``text`` now, if any."""
        with self._lock:
            return next((c for c in self._markdown.values() if text in c), None)

    def plots(self, y_title: str, visible: bool | None = None) -> list[str]:
        """The uPlot charts whose y axis is titled ``y_title`` (visible or hidden ones only, if given)."""
        with self._lock:
            return [u for u, t in self._plots.items() if t == y_title
                    and (visible is None or self._visible.get(u, True) == visible)]

    def plot_data(self, uuid: str) -> int:
        """How many times a chart's data arrived (its creation counts once)."""
        with self._lock:
            return self._plot_data.get(uuid, 0)

    def forget_markdown(self) -> None:
        """Forget the markdown seen so far (to wait for a new message)."""
        with self._lock:
            self._markdown.clear()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if not isinstance(frame, bytes):
                    continue
                for message in server_messages(frame):
                    kind = message.get("type", "")
                    with self._lock:
                        props = message.get("props") or {}
                        if kind.startswith("Gui") and "label" in props:
                            self._uuids[props["label"]] = message["uuid"]
                        uuid = message.get("uuid")
                        if kind == "GuiUplotMessage":
                            axes = props.get("axes") or []
                            second = axes[1] if len(axes) > 1 and isinstance(axes[1], dict) else {}
                            self._plots[uuid] = second.get("label")
                            self._plot_data[uuid] = 1
                        if kind.startswith("Gui") and "visible" in props:
                            self._visible[uuid] = bool(props["visible"])
                        if kind == "GuiMarkdownMessage":  # viser keeps the text in the private prop _markdown
                            self._markdown[message["uuid"]] = str(props.get("_markdown", ""))
                        updates = message.get("updates") or {}
                        if kind == "GuiUpdateMessage" and "_markdown" in updates:
                            self._markdown[message["uuid"]] = str(updates["_markdown"])
                        if kind == "GuiUpdateMessage" and "data" in updates and uuid in self._plot_data:
                            self._plot_data[uuid] += 1
                        if kind == "GuiUpdateMessage" and "visible" in updates:
                            self._visible[uuid] = bool(updates["visible"])
        except Exception:  # the server went away or the test closed the socket: the reader ends
            return

    def close(self) -> None:
        try:
            self.ws.close()
        finally:
            self._reader.join(timeout=5)
