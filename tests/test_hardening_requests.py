"""Bounded requests: a body over the limit is refused before it is read, error messages quote
only a short prefix of the input, and types are strict (no booleans or strings as numbers).

A real ``vcnode-app serve`` on 127.0.0.1 (``--max-body-bytes 4096`` in one module server, so
the limit is easy to reach), driven with httpx as any client would.
"""

from __future__ import annotations

import json
import socket
import time

import httpx
import pytest

GOOD = {"g": 10.0, "m": 1.0, "l": 1.0, "samples": 0}

pytestmark = pytest.mark.server


@pytest.fixture(scope="module")
def server(start_explorer):
    return start_explorer("--max-body-bytes", "4096", recordings="off")


def _raw(port: int, request: bytes, timeout: float = 20) -> tuple[int, bytes, float]:
    """Send raw bytes; (status, body, seconds until the status line came back)."""
    start = time.perf_counter()
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as sock:
        sock.sendall(request)
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
        elapsed = time.perf_counter() - start
        head, _, body = data.partition(b"\r\n\r\n")
        try:
            while True:
                chunk = sock.recv(65536)
                if not chunk:
                    break
                body += chunk
        except (TimeoutError, ConnectionResetError):
            pass
    return int(head.split()[1]), body, elapsed


def test_a_body_over_the_limit_is_refused_before_it_is_read(server) -> None:
    # a declared 10 MB body: answered 413 at once, although not one byte of it is sent
    head = (f"POST /api/identify HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nContent-Type: application/json\r\n"
            f"Content-Length: {10 * 2**20}\r\n\r\n").encode()
    status, body, seconds = _raw(server.port, head)
    assert status == 413 and "4096 bytes" in json.loads(body)["message"] and seconds < 5
    # a chunked body without a length: read up to the limit, then refused
    chunk = b"[" + b"1," * 3000 + b"1]"
    chunked = (f"POST /api/identify HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nContent-Type: application/json\r\n"
               f"Transfer-Encoding: chunked\r\n\r\n{len(chunk):x}\r\n").encode() + chunk + b"\r\n0\r\n\r\n"
    status, body, _ = _raw(server.port, chunked)
    assert status == 413
    # just under the limit is parsed (and refused for what it says)
    r = httpx.post(f"{server.url}/api/identify", content=json.dumps({**GOOD, "pad": "x" * 3900}),
                   headers={"content-type": "application/json"}, timeout=60)
    assert r.status_code == 422 and r.json()["message"].startswith("pad: Extra inputs")
    assert httpx.get(f"{server.url}/api/health", timeout=10).status_code == 200


def test_validation_messages_quote_a_short_prefix_only(server) -> None:
    big = [1.0] * 600  # about 3.6 KB of input in one field
    r = httpx.post(f"{server.url}/api/identify", json={**GOOD, "g": big}, timeout=60)
    assert r.status_code == 422
    assert len(r.content) < 1000, len(r.content)  # the answer does not copy the input
    body = r.json()
    assert body["message"].startswith("g: Input should be a valid number") and "<list of 600 items>" in body["message"]
    long_text = "A" * 3000
    r = httpx.post(f"{server.url}/api/identify", json={**GOOD, "solver": long_text}, timeout=60)
    assert r.status_code == 422 and len(r.content) < 1000
    assert "(3002 characters)" in r.json()["message"]
    assert all(len(json.dumps(item.get("input", ""))) < 120 for item in r.json()["detail"])


@pytest.mark.parametrize(("field", "value", "words"), [
    ("seed", True, "valid integer"),
    ("seed", 3.5, "valid integer"),
    ("seed", "3", "valid integer"),
    ("samples", False, "valid integer"),
    ("g", "1_0", "valid number"),
    ("g", "10", "valid number"),
    ("g", True, "valid number"),
    ("m", None, "valid number"),
])
def test_types_are_strict(server, field: str, value: object, words: str) -> None:
    r = httpx.post(f"{server.url}/api/identify", json={**GOOD, field: value}, timeout=60)
    assert r.status_code == 422, r.text
    assert r.json()["message"].startswith(f"{field}: ") and words in r.json()["message"]


def test_integers_are_numbers_and_good_bodies_pass(server) -> None:
    r = httpx.post(f"{server.url}/api/identify", json={"g": 10, "m": 1, "l": 1, "seed": 2, "samples": 0}, timeout=60)
    assert r.status_code == 200, r.text
    assert r.json()["g"] == 10.0 and r.json()["seed"] == 2
    # JSON Schema's integers include 4.0: a whole float is taken for an integer field, 4.5 is not
    r = httpx.post(f"{server.url}/api/identify", json={**GOOD, "seed": 2.0}, timeout=60)
    assert r.status_code == 200 and r.json()["seed"] == 2
    r = httpx.post(f"{server.url}/api/mpc", json={"g": 10.0, "m": 1.0, "l": 1.0, "steps": 10.5}, timeout=60)
    assert r.status_code == 422 and r.json()["message"].startswith("steps: ")
