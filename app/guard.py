"""Only the explorer's own pages may talk to it: ``Host`` and ``Origin`` checks, a body limit.

Any web page the user visits can send requests to 127.0.0.1, and a DNS-rebinding page can
even make them same-origin. So both servers check every request:

- ``Host`` (HTTP API/page and the viser port): a loopback name (``localhost``, ``127.0.0.1``,
  ``::1``), the configured ``host``, or a name in ``allowed_hosts``; else 403.
- ``Origin`` (sent by browsers on websocket handshakes and cross-origin requests): an
  ``http(s)://`` origin whose host passes the ``Host`` rule *and* whose port is one of the
  explorer's two ports, or one listed in ``allowed_origins``; else 403. A request without an
  ``Origin`` (curl, a script, a test client) is not a web page and passes.
- Request bodies (HTTP): at most ``max_body_bytes``; a larger ``Content-Length`` is answered
  413 before anything is read, a body without one is read up to the limit and then refused.

``"*"`` in ``allowed_hosts`` / ``allowed_origins`` turns the respective check off (on purpose,
e.g. behind a reverse proxy). viser 1.1 has no hook for its websocket handshake, so
:func:`guarded_viser_handshake` wraps ``websockets``' ``serve`` while the ``ViserServer`` is
constructed (that is when viser calls it), adding the same check to viser's own
``process_request``; ``tests/test_hardening_origin.py`` fails if a viser upgrade bypasses it.
"""

from __future__ import annotations

import http
import json
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
_PATCH_LOCK = threading.Lock()


def host_name(value: str) -> str:
    """The host part of a ``Host`` header value: ``"[::1]:8000"`` -> ``"::1"``, lower case."""
    value = value.strip().lower()
    if value.startswith("["):
        return value[1:value.find("]")] if "]" in value else value[1:]
    if value.count(":") == 1:
        value = value.split(":", 1)[0]
    return value.rstrip(".")


@dataclass(frozen=True)
class Guard:
    """The ``Host``/``Origin`` rules of one explorer (see the module docstring)."""

    hosts: frozenset[str]
    """host names accepted in ``Host`` and in an ``Origin`` (``"*"``: any)"""
    ports: frozenset[int]
    """ports an ``Origin`` may name (the explorer's HTTP and viser ports)"""
    origins: frozenset[str] = field(default_factory=frozenset)
    """origins accepted as they are (``"*"``: any)"""

    @classmethod
    def for_settings(cls, host: str, ports: tuple[int, ...], allowed_hosts: list[str] = (),  # type: ignore[assignment]
                     allowed_origins: list[str] = ()) -> Guard:  # type: ignore[assignment]
        hosts = {*LOOPBACK_NAMES, host_name(host), *(host_name(h) if h != "*" else "*" for h in allowed_hosts)}
        hosts.discard("0.0.0.0")  # a wildcard bind is not a name a page may use
        hosts.discard("::")
        return cls(frozenset(hosts), frozenset(int(p) for p in ports if p), frozenset(
            o.strip().rstrip("/").lower() for o in allowed_origins))

    def host_ok(self, value: str | None) -> bool:
        return "*" in self.hosts or (value is not None and host_name(value) in self.hosts)

    def origin_ok(self, value: str | None) -> bool:
        if value is None or "*" in self.origins or value.strip().rstrip("/").lower() in self.origins:
            return True
        try:
            parts = urlsplit(value.strip())
            port = parts.port or {"http": 80, "https": 443}.get(parts.scheme)
        except ValueError:
            return False
        if parts.scheme not in ("http", "https") or parts.hostname is None:
            return False
        return ("*" in self.hosts or parts.hostname.rstrip(".") in self.hosts) and port in self.ports

    def refusal(self, headers: Mapping[str, str]) -> str | None:
        """Why a request with these headers is refused, or None. Header names lower case."""
        host = headers.get("host")
        if not self.host_ok(host):
            return (f"Host {host!r} is not this explorer's (allowed: {', '.join(sorted(self.hosts))}; "
                    "widen with allowed_hosts)")
        origin = headers.get("origin")
        if not self.origin_ok(origin):
            return f"Origin {origin[:100]!r} may not use this explorer (widen with allowed_origins)"
        return None


def _problem(status: int, message: str, extra_headers: list[tuple[bytes, bytes]] = ()) -> tuple[dict, dict]:  # type: ignore[assignment]
    body = json.dumps({"message": message, "detail": message}).encode()
    start = {"type": "http.response.start", "status": status,
             "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                         *extra_headers]}
    return start, {"type": "http.response.body", "body": body}


class RequestGuard:
    """ASGI middleware: the ``Host``/``Origin`` rules, then the body limit (module docstring).

    ``guard()`` is asked per request (the ports are known only once the servers listen)."""

    def __init__(self, app: Any, guard: Callable[[], Guard], max_body_bytes: int) -> None:
        self.app = app
        self.guard = guard
        self.max_body_bytes = int(max_body_bytes)

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        refusal = self.guard().refusal(headers)
        if refusal is not None:
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008})
                return
            for message in _problem(403, refusal):
                await send(message)
            return
        if scope["type"] == "http" and scope.get("method") not in ("GET", "HEAD", "OPTIONS"):
            receive = await self._bounded(headers, receive, send)
            if receive is None:
                return
        await self.app(scope, receive, send)

    async def _bounded(self, headers: dict[str, str], receive: Callable, send: Callable) -> Callable | None:
        """``receive`` if the body fits the limit (else 413 is sent and None returned)."""
        limit = self.max_body_bytes
        too_big = f"the request body is larger than the limit of {limit} bytes"
        length = headers.get("content-length")
        if length is not None:
            try:
                declared = int(length)
            except ValueError:
                declared = -1
            if declared < 0:
                for message in _problem(400, f"bad Content-Length {length[:40]!r}"):
                    await send(message)
                return None
            if declared > limit:
                for message in _problem(413, too_big, [(b"connection", b"close")]):
                    await send(message)
                return None
            return receive  # the server's HTTP parser delivers exactly Content-Length bytes
        # no length (chunked): read up to the limit, then replay what was read
        buffered: list[dict] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                buffered.append(message)
                break
            size += len(message.get("body", b""))
            if size > limit:
                for reply in _problem(413, too_big, [(b"connection", b"close")]):
                    await send(reply)
                return None
            buffered.append(message)
            if not message.get("more_body", False):
                break

        async def replay() -> dict:
            return buffered.pop(0) if buffered else await receive()

        return replay


@contextmanager
def guarded_viser_handshake(guard: Callable[[], Guard]) -> Iterator[None]:
    """While this block runs, websocket servers started with ``websockets.asyncio.server.serve``
    refuse requests that ``guard()`` refuses (403, before the websocket opens) and otherwise
    run their own ``process_request``. Construct the ``ViserServer`` inside the block."""
    import websockets.asyncio.server as ws_server

    original = ws_server.serve

    class GuardedServe(original):  # type: ignore[misc, valid-type]
        def __init__(self, *args: Any, process_request: Any = None, **kwargs: Any) -> None:
            def guarded(connection: Any, request: Any) -> Any:
                refusal = guard().refusal({k.lower(): v for k, v in request.headers.raw_items()})
                if refusal is not None:
                    return connection.respond(http.HTTPStatus.FORBIDDEN, refusal + "\n")
                return None if process_request is None else process_request(connection, request)

            super().__init__(*args, process_request=guarded, **kwargs)

    with _PATCH_LOCK:
        ws_server.serve = GuardedServe  # type: ignore[misc]
        try:
            yield
        finally:
            ws_server.serve = original  # type: ignore[misc]
