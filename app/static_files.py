"""Static files served from memory, on the event loop: they never wait for a thread.

Starlette's ``StaticFiles`` hands every ``stat``, ``open`` and read to a worker thread, and each
hop waits for the GIL, which the compute threads hold much of the time: measured under the
load test (50 clients computing), ``/static/explorer.js`` took 80 ms at the median and 180 ms
at p95 that way, against 17 and 54 ms for ``/api/health``. The explorer's page, script and
stylesheet and the offline API docs are a few files that never change while the server
runs, so :class:`MemoryStatic` reads each once (a regular file directly in its folder or
below, never through a symbolic link) and answers from memory.
"""

from __future__ import annotations

import mimetypes
from collections.abc import Callable
from pathlib import Path
from typing import Any


class MemoryStatic:
    """ASGI app serving the files under ``directory`` (GET and HEAD), each read once."""

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory).resolve()
        self._cache: dict[str, tuple[bytes, str] | None] = {}

    def _load(self, relative: str) -> tuple[bytes, str] | None:
        if relative in self._cache:
            return self._cache[relative]
        found = None
        parts = [p for p in relative.split("/") if p]
        if parts and all(p not in (".", "..") and not p.startswith(".") and "\\" not in p for p in parts):
            path = self.directory.joinpath(*parts)
            current, safe = self.directory, True
            for part in parts:  # no symbolic link anywhere below the folder
                current = current / part
                if current.is_symlink():
                    safe = False
                    break
            if safe and path.is_file():
                media = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
                if media.startswith("text/") or media in ("application/javascript", "application/json"):
                    media += "; charset=utf-8"
                found = (path.read_bytes(), media)
        if len(self._cache) < 1000:  # a bounded cache: unknown names cannot grow it without end
            self._cache[relative] = found
        return found

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        assert scope["type"] == "http"
        method = scope.get("method", "GET")
        if method not in ("GET", "HEAD"):
            await _send(send, 405, b"method not allowed", "text/plain; charset=utf-8", [(b"allow", b"GET, HEAD")])
            return
        path, root = scope.get("path", ""), scope.get("root_path", "")
        if root and path.startswith(root):  # a mounted app sees the mount point as its root_path
            path = path[len(root):]
        found = self._load(path.lstrip("/"))
        if found is None:
            await _send(send, 404, b"Not Found", "text/plain; charset=utf-8")
            return
        body, media = found
        await _send(send, 200, body, media, [(b"cache-control", b"no-cache")], head=method == "HEAD")


async def _send(send: Callable, status: int, body: bytes, media: str, headers: list[tuple[bytes, bytes]] = (),  # type: ignore[assignment]
                head: bool = False) -> None:
    await send({"type": "http.response.start", "status": status, "headers": [
        (b"content-type", media.encode()), (b"content-length", str(len(body)).encode()), *headers]})
    message: dict[str, Any] = {"type": "http.response.body", "body": b"" if head else body}
    await send(message)
