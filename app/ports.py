"""Binding the explorer's two TCP ports with a clear message when one is taken."""

from __future__ import annotations

import errno
import socket


class PortInUseError(RuntimeError):
    """The requested port is taken (or cannot be bound); the message says which and what to do."""


def bind_listening_socket(host: str, port: int) -> socket.socket:
    """A bound, listening TCP socket on ``host:port`` (``port=0``: a free port chosen by the OS).

    Raises :class:`PortInUseError` with a readable message if the port is taken or the host
    cannot be bound.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    # Like uvicorn: reuse TIME_WAIT ports, but a port another process listens on still fails.
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
        sock.listen(128)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise PortInUseError(
                f"port {port} on {host} is already in use; stop the other server, pick another "
                "port, or pass 0 to let the system choose a free one"
            ) from None
        raise PortInUseError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    return sock


def reserve_port(host: str, port: int) -> int:
    """Check that ``port`` can be bound on ``host`` now and return it (``port=0``: a free port).

    The port is released again before returning, for a server that binds it itself (viser);
    raises :class:`PortInUseError` when it is taken.
    """
    sock = bind_listening_socket(host, port)
    try:
        return int(sock.getsockname()[1])
    finally:
        sock.close()
