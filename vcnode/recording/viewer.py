"""Open a ``.rrd`` file in the Rerun viewer that ships in the ``rerun-sdk`` wheel, privately.

- With a display (``DISPLAY`` or ``WAYLAND_DISPLAY`` set) the native viewer opens a window.
- Without one, the wheel's web viewer is served on 127.0.0.1 only and the URL printed.

Privacy (measured with rerun-sdk 0.41.0):

- The viewer binary is started with a private ``XDG_CONFIG_HOME``/``XDG_DATA_HOME`` whose
  ``rerun/analytics.json`` says ``analytics_enabled: false`` *before* the first start, so it
  never shows the first-run opt-in, never queues a usage event and never sends one (the
  ``RERUN_ANALYTICS`` environment variable does not turn analytics off in 0.41). Every
  server it opens binds 127.0.0.1 (its default is 0.0.0.0).
- The viewer (native and web) asks api.github.com for new releases and app.rerun.io for its
  example list at start, whatever the analytics setting. The binary's HTTP client honours
  ``HTTPS_PROXY``: we point it (and ``HTTP_PROXY``/``ALL_PROXY``) at a local *black hole*,
  a socket in this process that accepts, notes the request line (``Viewer.blocked``) and
  hangs up; ``NO_PROXY`` keeps 127.0.0.1 direct.
- The web viewer page of 0.41 loads fonts from fonts.googleapis.com, and its wasm posts usage
  events to tel.rerun.io (the browser-side analytics have no off switch) and makes the same
  version/example requests. So the page is not served by Rerun directly: a small proxy in
  this process serves it, drops the Google-font links and adds a
  ``Content-Security-Policy`` that lets the browser connect only to this page and the local
  gRPC port.

The viewer binary (``rerun_cli/rerun``, not the ``bin/rerun`` wrapper) runs in its own
process group; :meth:`Viewer.stop` ends the whole group, so Ctrl-C or SIGTERM leaves no
process behind.
"""

from __future__ import annotations

import http.client
import http.server
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

HOST = "127.0.0.1"
#: first bytes of every .rrd file (Rerun's "RRF" file magic; 0.41 writes ``RRF2``)
RRD_MAGIC = b"RRF"
_FONT_LINKS = (
    b'<link rel="preconnect" href="https://fonts.googleapis.com" />',
    b'<link rel="preconnect" href="https://fonts.gstatic.com" crossorigin />',
)


class ViewerError(ValueError):
    """A file that cannot be viewed or a viewer that did not start; the message says why."""


def check_rrd(path: str | Path) -> Path:
    """Return ``path`` resolved if it is a readable Rerun ``.rrd`` file, else raise ViewerError."""
    path = Path(path).expanduser()
    if not path.exists():
        raise ViewerError(f"no such file: {str(path)!r}")
    if path.is_dir():
        raise ViewerError(f"{str(path)!r} is a folder; give a .rrd file")
    if path.suffix != ".rrd":
        raise ViewerError(f"{str(path)!r} is not a .rrd file (Rerun recordings end in .rrd)")
    try:
        with path.open("rb") as handle:
            head = handle.read(4)
    except OSError as exc:
        raise ViewerError(f"cannot read {str(path)!r}: {exc.strerror}") from exc
    if not head.startswith(RRD_MAGIC):
        raise ViewerError(f"{str(path)!r} is not a Rerun recording (it does not start with the .rrd magic bytes)")
    return path.resolve()


def rerun_binary() -> Path:
    """The viewer executable inside the installed ``rerun-sdk`` wheel (``rerun_cli/rerun``)."""
    import rerun_cli

    binary = Path(rerun_cli.__file__).resolve().parent / "rerun"
    if not binary.is_file():
        raise ViewerError(f"the rerun-sdk wheel has no viewer binary at {binary}; reinstall rerun-sdk")
    return binary


def private_env(home: str | Path, base: dict[str, str] | None = None, proxy_port: int | None = None) -> dict[str, str]:
    """Environment for a Rerun CLI/viewer process whose config and data live in ``home``,
    with analytics disabled before it first runs. ``base`` defaults to ``os.environ``. With
    ``proxy_port`` every outbound HTTP(S) request goes to ``127.0.0.1:proxy_port`` (a
    :class:`BlackHole`), while 127.0.0.1/localhost stay direct."""
    home = Path(home)
    config, data = home / "config", home / "data"
    (config / "rerun").mkdir(parents=True, exist_ok=True)
    (data / "rerun").mkdir(parents=True, exist_ok=True)
    analytics = {
        "analytics_enabled": False,
        "analytics_id": "0" * 32,
        "metadata": {},
        "config_file_path": str(config / "rerun" / "analytics.json"),
        "data_dir_path": str(data / "rerun" / "analytics"),
    }
    (config / "rerun" / "analytics.json").write_text(json.dumps(analytics))
    env = dict(os.environ if base is None else base)
    env.update(XDG_CONFIG_HOME=str(config), XDG_DATA_HOME=str(data), XDG_CACHE_HOME=str(home / "cache"),
               RERUN_ANALYTICS="0")
    if proxy_port is not None:
        for name in ("HTTPS_PROXY", "HTTP_PROXY", "ALL_PROXY"):
            env[name] = env[name.lower()] = f"http://{HOST}:{proxy_port}"
        env["NO_PROXY"] = env["no_proxy"] = "127.0.0.1,localhost,::1"
    return env


class BlackHole:
    """A local "proxy" that forwards nothing: accepts a connection on 127.0.0.1, keeps the
    request line (e.g. ``CONNECT api.github.com:443 HTTP/1.1``) in :attr:`blocked`, closes."""

    def __init__(self) -> None:
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._socket.bind((HOST, 0))
        self._socket.listen(16)
        self.port: int = self._socket.getsockname()[1]
        self.blocked: list[str] = []
        self._thread = threading.Thread(target=self._serve, name="rerun-black-hole", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while True:
            try:
                connection, _ = self._socket.accept()
            except OSError:
                return
            with connection:
                connection.settimeout(2)
                data = b""
                try:
                    while b"\r\n" not in data and len(data) < 512:
                        chunk = connection.recv(512)
                        if not chunk:
                            break
                        data += chunk
                except OSError:
                    pass
                self.blocked.append(data.split(b"\r\n", 1)[0].decode("latin-1"))

    def close(self) -> None:
        try:
            self._socket.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._socket.close()


def has_display(env: dict[str, str] | None = None) -> bool:
    """True when a native window can open (``DISPLAY`` or ``WAYLAND_DISPLAY`` set)."""
    env = os.environ if env is None else env
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((HOST, 0))
        return sock.getsockname()[1]


def _check_port(port: int | None, name: str) -> int:
    if port is None or port == 0:
        return free_port()
    if not 1 <= int(port) <= 65535:
        raise ViewerError(f"{name} must be in 1..65535, got {port}")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((HOST, int(port)))
        except OSError as exc:
            raise ViewerError(f"{name} {port} on {HOST} is taken ({exc.strerror}); pick another") from exc
    return int(port)


# -- the privacy proxy for the web viewer page ------------------------------------------------
def _csp(grpc_port: int) -> str:
    return "; ".join([
        "default-src 'self'",
        "script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval'",
        "style-src 'self' 'unsafe-inline'",
        "img-src 'self' data: blob:",
        "font-src 'self' data:",
        "worker-src 'self' blob:",
        f"connect-src 'self' http://{HOST}:{grpc_port}",
    ])


def _make_proxy(web_port: int, upstream_port: int, grpc_port: int) -> http.server.ThreadingHTTPServer:
    """An HTTP server on 127.0.0.1:``web_port`` that relays GETs to the Rerun page server on
    ``upstream_port``, without the Google-font links and with a CSP limiting the page's
    connections to itself and the gRPC port."""
    csp = _csp(grpc_port)

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (http.server's name)
            connection = http.client.HTTPConnection(HOST, upstream_port, timeout=30)
            try:
                connection.request("GET", self.path)
                response = connection.getresponse()
                body = response.read()
            except OSError:
                self.send_error(502, "the Rerun web viewer is not answering")
                return
            finally:
                connection.close()
            if response.getheader("Content-Type", "").startswith("text/html"):
                for link in _FONT_LINKS:
                    body = body.replace(link, b"")
                start = body.find(b"<link\n      href=\"https://fonts.googleapis.com")
                if start >= 0:
                    body = body[:start] + body[body.index(b"/>", start) + 2:]
            self.send_response(response.status)
            for key, value in response.getheaders():
                if key.lower() not in ("content-length", "transfer-encoding", "connection",
                                       "content-security-policy"):
                    self.send_header(key, value)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Content-Security-Policy", csp)
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: object) -> None:  # noqa: A002
            pass

    return http.server.ThreadingHTTPServer((HOST, web_port), Handler)


# -- the viewer processes --------------------------------------------------------------------
@dataclass
class Viewer:
    """A started viewer: its process (group leader), URL (web only) and private home."""

    process: subprocess.Popen
    mode: str
    home: Path
    url: str | None = None
    grpc_port: int | None = None
    web_port: int | None = None
    log_path: Path | None = None
    black_hole: BlackHole | None = None
    _proxy: http.server.ThreadingHTTPServer | None = field(default=None, repr=False)

    @property
    def blocked(self) -> list[str]:
        """Request lines of outbound connections the viewer tried and the black hole refused."""
        return [] if self.black_hole is None else list(self.black_hole.blocked)

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the viewer's whole process group (SIGTERM, then SIGKILL) and the page proxy."""
        if self._proxy is not None:
            self._proxy.shutdown()
            self._proxy.server_close()
            self._proxy = None
        try:
            os.killpg(self.process.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pass
        try:  # anything left in the group (children of the viewer) goes too
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.process.wait()
        if self.black_hole is not None:
            self.black_hole.close()
        shutil.rmtree(self.home, ignore_errors=True)

    def log_tail(self, chars: int = 2000) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        return self.log_path.read_text(errors="replace")[-chars:]


def _spawn(args: list[str], home: Path, env_base: dict[str, str] | None,
           black_hole: BlackHole) -> tuple[subprocess.Popen, Path]:
    log_path = home / "viewer.log"
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            [str(rerun_binary()), *args], env=private_env(home, env_base, proxy_port=black_hole.port),
            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )
    return process, log_path


def _wait_http(port: int, process: subprocess.Popen, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.poll() is None:
        connection = http.client.HTTPConnection(HOST, port, timeout=1)
        try:
            connection.request("GET", "/")
            if connection.getresponse().status == 200:
                return True
        except OSError:
            time.sleep(0.1)
        finally:
            connection.close()
    return False


def start_web_viewer(path: str | Path, *, port: int | None = None, web_port: int | None = None,
                     timeout_s: float = 30.0, env: dict[str, str] | None = None) -> Viewer:
    """Serve ``path`` in the web viewer on 127.0.0.1: gRPC on ``port``, the page on
    ``web_port`` (free ports when None). Returns once the page answers; ``viewer.url`` opens it."""
    path = check_rrd(path)
    grpc_port = _check_port(port, "--port")
    web_port = _check_port(web_port, "--web-port")
    upstream_port = free_port()
    home = Path(tempfile.mkdtemp(prefix="vcnode-rerun-"))
    black_hole = BlackHole()
    process, log_path = _spawn(
        ["--serve-web", "--bind", HOST, "--port", str(grpc_port), "--web-viewer-port", str(upstream_port),
         "--cors-allow-origin", f"http://{HOST}:{web_port}", "--hide-welcome-screen", str(path)],
        home, env, black_hole,
    )
    viewer = Viewer(process=process, mode="web", home=home, grpc_port=grpc_port, web_port=web_port,
                    log_path=log_path, black_hole=black_hole)
    try:
        if not _wait_http(upstream_port, process, timeout_s):
            raise ViewerError(f"the Rerun web viewer did not start within {timeout_s:.0f} s:\n{viewer.log_tail()}")
        try:
            proxy = _make_proxy(web_port, upstream_port, grpc_port)
        except OSError as exc:
            raise ViewerError(f"cannot serve the page on {HOST}:{web_port}: {exc.strerror}") from exc
        viewer._proxy = proxy
        threading.Thread(target=proxy.serve_forever, name="rerun-page-proxy", daemon=True).start()
    except BaseException:
        viewer.stop()
        raise
    source = urllib.parse.quote(f"rerun+http://{HOST}:{grpc_port}/proxy", safe="")
    viewer.url = f"http://{HOST}:{web_port}/?url={source}"
    return viewer


def start_native_viewer(path: str | Path, *, port: int | None = None, env: dict[str, str] | None = None,
                        extra_args: tuple[str, ...] = ()) -> Viewer:
    """Open ``path`` in the native viewer window (its own gRPC server on 127.0.0.1).
    ``extra_args`` go to the viewer binary (e.g. ``("--headless",)``)."""
    path = check_rrd(path)
    grpc_port = _check_port(port, "--port")
    home = Path(tempfile.mkdtemp(prefix="vcnode-rerun-"))
    black_hole = BlackHole()
    process, log_path = _spawn(["--bind", HOST, "--port", str(grpc_port), *extra_args, str(path)], home, env,
                               black_hole)
    return Viewer(process=process, mode="native", home=home, grpc_port=grpc_port, log_path=log_path,
                  black_hole=black_hole)


def view(path: str | Path, *, web: bool | None = None, port: int | None = None, web_port: int | None = None,
         echo=print) -> int:
    """Open ``path`` (native with a display, else web unless ``web`` says otherwise) and block
    until the viewer exits, Ctrl-C or SIGTERM; then stop every process it started. Returns 0
    when stopped by a signal or closed normally, else the viewer's exit status."""
    use_web = (not has_display()) if web is None else web
    viewer = (start_web_viewer(path, port=port, web_port=web_port) if use_web
              else start_native_viewer(path, port=port))
    stop = threading.Event()
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    for sig in previous:
        signal.signal(sig, on_signal)
    try:
        if viewer.url:
            echo(f"Rerun web viewer for {Path(path).name}: {viewer.url}")
        else:
            echo(f"Rerun viewer opened {Path(path).name} (pid {viewer.process.pid})")
        echo("press Ctrl-C to stop")
        while not stop.is_set() and viewer.alive():
            stop.wait(0.2)
        status = 0 if stop.is_set() else (viewer.process.returncode or 0)
        if status:
            hint = "" if use_web else " (no usable display? --web serves it to a browser instead)"
            raise ViewerError(f"the Rerun viewer exited with status {status}{hint}:\n{viewer.log_tail()}")
    finally:
        viewer.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return status
