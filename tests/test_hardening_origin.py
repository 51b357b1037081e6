"""Only the explorer's own pages drive it: Host and Origin are checked on both ports, and a
value a tab sends over the websocket meets the API's limits.

A real ``vcnode-app serve`` on free 127.0.0.1 ports; the websocket is opened with the
``websockets`` client speaking viser's wire format (``tests/viser_wire.py``), with the
``Origin`` a page at that address would send.
"""

from __future__ import annotations

import json
import time
import urllib.request
from typing import Any

import httpx
import pytest
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app.limits import MAX_SAMPLES, PARAM_LIMITS
from serve_process import get_json, wait_for
from viser_wire import ViserClient

pytestmark = pytest.mark.server


@pytest.fixture(scope="module")
def server(start_explorer):
    return start_explorer(recordings="off")


def _handshake_status(port: int, origin: str | None = None, host: str | None = None) -> int:
    """101 when the websocket opens, else the HTTP status of the refusal."""
    headers = {k: v for k, v in (("Origin", origin), ("Host", host)) if v is not None}
    try:
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                     additional_headers=headers, open_timeout=20):
            return 101
    except InvalidStatus as exc:
        return exc.response.status_code


def test_the_websocket_refuses_foreign_origins_at_the_handshake(server) -> None:
    port = server.viser_port
    assert _handshake_status(port, origin=f"http://127.0.0.1:{port}") == 101  # the embedded viser page
    assert _handshake_status(port, origin=f"http://localhost:{port}") == 101
    assert _handshake_status(port, origin=f"http://127.0.0.1:{server.port}") == 101  # the explorer's page
    assert _handshake_status(port) == 101  # no Origin: not a web page (a script, this test)
    for foreign in ("http://evil.example", f"http://evil.example:{port}", "http://127.0.0.1:9",
                    "null", "file://", f"https://127.0.0.1.evil.example:{port}"):
        assert _handshake_status(port, origin=foreign) == 403, foreign
    # DNS rebinding: a page at evil.example that resolves to 127.0.0.1 sends its own Host
    assert _handshake_status(port, origin=f"http://evil.example:{port}", host=f"evil.example:{port}") == 403
    assert _handshake_status(port, host=f"evil.example:{port}") == 403
    # viser's own client page (same port) is refused under a foreign Host too
    r = httpx.get(f"http://127.0.0.1:{port}/", headers={"Host": f"evil.example:{port}"}, timeout=20)
    assert r.status_code == 403 and "allowed_hosts" in r.text
    assert httpx.get(f"http://127.0.0.1:{port}/", timeout=20).status_code == 200
    time.sleep(0.5)
    assert get_json(f"{server.url}/api/sessions") == []  # no refused connection became a tab


def test_http_refuses_foreign_hosts_and_origins(server) -> None:
    url = server.url
    body = {"g": 10.0, "m": 1.0, "l": 1.0, "samples": 0}
    assert httpx.get(f"{url}/api/health", timeout=20).status_code == 200
    assert httpx.get(f"{url}/api/health", headers={"Host": f"localhost:{server.port}"}, timeout=20).status_code == 200
    r = httpx.get(f"{url}/api/health", headers={"Host": "evil.example"}, timeout=20)
    assert r.status_code == 403 and r.json()["message"].startswith("Host 'evil.example'")
    r = httpx.post(f"{url}/api/identify", json=body, headers={"Origin": "http://evil.example"}, timeout=60)
    assert r.status_code == 403 and "Origin" in r.json()["message"]
    r = httpx.post(f"{url}/api/identify", json=body, headers={"Origin": f"http://127.0.0.1:{server.port}"}, timeout=60)
    assert r.status_code == 200, r.text


def test_a_wider_host_and_origin_can_be_allowed_on_purpose(start_explorer) -> None:
    wide = start_explorer("--allow-host", "pc.lan", "--allow-origin", "http://dash.lan:3000", recordings="off")
    assert httpx.get(f"{wide.url}/api/health", headers={"Host": "pc.lan:8000"}, timeout=20).status_code == 200
    assert httpx.get(f"{wide.url}/api/health", headers={"Host": "other.lan"}, timeout=20).status_code == 403
    port = wide.viser_port
    assert _handshake_status(port, origin=f"http://pc.lan:{port}", host=f"pc.lan:{port}") == 101
    assert _handshake_status(port, origin="http://dash.lan:3000") == 101
    assert _handshake_status(port, origin="http://dash.lan:3001") == 403
    open_env = start_explorer(env={"VCNODE_ALLOWED_HOSTS": "*", "VCNODE_ALLOWED_ORIGINS": "*"}, recordings="off")
    assert _handshake_status(open_env.viser_port, origin="http://anything.example",
                             host="anything.example") == 101


def _session(url: str) -> dict[str, Any] | None:
    sessions = get_json(f"{url}/api/sessions")
    return sessions[0] if len(sessions) == 1 and not sessions[0]["busy"] and sessions[0]["identify_count"] else None


def test_a_tab_cannot_send_values_beyond_the_api_limits(server) -> None:
    """K = 4000 and g = 29.9 (the API caps 64 and 20) are refused, the session keeps its
    values and the tab says why; a value inside the limits is taken."""
    client = ViserClient(server.viser_port, origin=f"http://127.0.0.1:{server.viser_port}")
    try:
        first = wait_for("the tab's first identification", lambda: _session(server.url))
        count = first["identify_count"]
        for label, value in (("posterior samples K", 4000), ("g (m/s²)", 29.9), ("g (m/s²)", 0.1),
                             ("seed", 2**40), ("solver", "rk45"), ("posterior samples K", -1)):
            client.set_value(label, value)
            wait_for(f"the refusal of {label} = {value}", lambda: client.markdown_containing("refused"), timeout=30)
            snap = get_json(f"{server.url}/api/sessions")[0]
            assert snap["params"]["samples"] == 16 and snap["params"]["g"] == pytest.approx(10.0), snap["params"]
            assert snap["params"]["seed"] == 0 and snap["params"]["solver"] == "exact"
            client.forget_markdown()  # the next refusal must be a new message
        time.sleep(1.0)
        assert get_json(f"{server.url}/api/sessions")[0]["identify_count"] == count  # nothing was computed
        lo, hi = PARAM_LIMITS["g"]
        client.set_value("g (m/s²)", hi)
        client.set_value("posterior samples K", MAX_SAMPLES)
        done = wait_for("the identification at the limits", lambda: (
            (s := _session(server.url)) and s.get("identify", {}).get("samples") == MAX_SAMPLES
            and s["identify"]["g"] == pytest.approx(hi)) and s)
        assert done["last_error"] is None
    finally:
        client.close()
    assert not any("Traceback" in line for line in server.err), "".join(server.err)


def test_openapi_documents_the_refusals(server) -> None:
    with urllib.request.urlopen(f"{server.url}/openapi.json", timeout=20) as r:
        schema = json.load(r)
    for path in ("/api/identify", "/api/mpc"):
        assert {"403", "413", "422", "503", "504"} <= set(schema["paths"][path]["post"]["responses"]), path
