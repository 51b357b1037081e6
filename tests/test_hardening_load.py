"""Compute cannot starve the server: ``/api/health`` stays fast while 50 clients compute,
every compute request is answered (result, 503 with Retry-After, or 504) within its
timeout, concurrent identifications give the same results as alone, and work is stopped
when its client disconnects or its timeout passes.

A real ``vcnode-app serve`` on 127.0.0.1 (2 compute workers, a queue of 8) and an asyncio
httpx client in its own process, loopback only, bounded in time: ``VCNODE_LOAD_SECONDS``
(default 30; the issue's target is stated for 60). Clients wait as a 503's ``Retry-After``
says; ``VCNODE_LOAD_RETRY_S=0.25`` makes them retry that fast instead (a retry storm). The
figures are printed (``pytest -s``).
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest

CLIENTS = 50
SECONDS = float(os.environ.get("VCNODE_LOAD_SECONDS", "30"))
IDENTIFY_TIMEOUT_S = 20.0
HEALTH_P95_MS = 100.0
RETRY_S = float(os.environ.get("VCNODE_LOAD_RETRY_S", "0"))  # 0: as Retry-After says

pytestmark = pytest.mark.server


#: a 400-step swing-up takes well over this (about 3 ms a step on this machine, 1.2 s in all), so it
#: times out however fast the machine is; a disconnect is still noticed first (polled every 0.1 s)
MPC_TIMEOUT_S = 0.5


@pytest.fixture(scope="module")
def server(start_explorer):
    return start_explorer("--workers", "2", "--queue", "8", recordings="off",
                          env={"VCNODE_IDENTIFY_TIMEOUT_S": str(IDENTIFY_TIMEOUT_S),
                               "VCNODE_MPC_TIMEOUT_S": str(MPC_TIMEOUT_S)})


async def _clients(url: str, seconds: float) -> list[tuple[int, float, list | None, tuple, str | None]]:
    """``CLIENTS`` clients that each identify in a loop for ``seconds`` s and wait as long as a
    503's ``Retry-After`` says (as a polite client does): (status, seconds, predicted θ, request
    key, Retry-After) per answer."""
    answers: list[tuple[int, float, list | None, tuple, str | None]] = []
    stop = time.monotonic() + seconds
    # idle connections expire before uvicorn's 5 s keep-alive closes them (no stale reuse)
    limits = httpx.Limits(max_connections=CLIENTS + 5, max_keepalive_connections=CLIENTS + 5, keepalive_expiry=4.0)
    async with httpx.AsyncClient(base_url=url, limits=limits, timeout=IDENTIFY_TIMEOUT_S + 30) as http:
        async def client(k: int) -> None:
            rng = np.random.default_rng(k)
            while time.monotonic() < stop:
                body = {"g": float(rng.choice([8.0, 12.0])), "m": 1.0, "l": 1.0, "seed": int(rng.integers(0, 3)),
                        "samples": 16}
                start = time.perf_counter()
                r = await http.post("/api/identify", json=body)
                elapsed = time.perf_counter() - start
                theta = r.json()["prediction"]["theta_mean"] if r.status_code == 200 else None
                retry = r.headers.get("retry-after")
                answers.append((r.status_code, elapsed, theta, (body["g"], body["seed"]), retry))
                if r.status_code == 503:
                    polite = min(float(retry or 1), max(0.0, stop - time.monotonic()))
                    await asyncio.sleep(RETRY_S or polite)

        await asyncio.gather(*(client(k) for k in range(CLIENTS)))
    return answers


def _probe(url: str, seconds: float) -> dict[str, list[float]]:
    """``/api/health`` and a static file, in turn every 50 ms for ``seconds`` s: latencies in ms."""
    out: dict[str, list[float]] = {"/api/health": [], "/static/explorer.js": []}
    stop = time.monotonic() + seconds
    with httpx.Client(base_url=url, timeout=30) as http:
        while time.monotonic() < stop:
            for path, times in out.items():
                start = time.perf_counter()
                r = http.get(path)
                times.append((time.perf_counter() - start) * 1000.0)
                assert r.status_code == 200, path
            time.sleep(0.05)
    return out


def test_health_stays_fast_while_fifty_clients_compute(server, tmp_path) -> None:
    # the clients run in their own process, so parsing their answers never delays the probe here
    report = tmp_path / "answers.json"
    load = subprocess.Popen([sys.executable, __file__, server.url, str(SECONDS), str(report)])
    try:
        time.sleep(1.0)  # let every client have its first request in
        probed = _probe(server.url, SECONDS - 1.0)
        assert load.wait(timeout=IDENTIFY_TIMEOUT_S + 60) == 0
    finally:
        if load.poll() is None:
            load.kill()
            load.wait(timeout=10)
    answers = json.loads(report.read_text())
    statuses = [a[0] for a in answers]
    counts = {s: statuses.count(s) for s in sorted(set(statuses))}
    longest = max(a[1] for a in answers)
    p95 = {}
    print(f"\n{CLIENTS} clients for {SECONDS:.0f} s: identify answers {counts}, longest {longest:.1f} s")
    for path, times in probed.items():
        p50, p95[path], worst = (float(np.percentile(times, q)) for q in (50, 95, 100))
        print(f"  {path}: n={len(times)} p50 {p50:.1f} ms, p95 {p95[path]:.1f} ms, max {worst:.1f} ms")
    assert set(statuses) <= {200, 503, 504}, counts
    assert counts.get(200, 0) >= 4, counts  # the workers made progress
    assert longest <= IDENTIFY_TIMEOUT_S + 5.0
    assert all(a[4] is not None and int(a[4]) >= 1 for a in answers if a[0] == 503)  # Retry-After on every 503
    # concurrent identifications of the same request agree exactly: no state is shared
    by_key: dict[str, list] = {}
    for _, _, theta, key, _ in answers:
        if theta is not None:
            by_key.setdefault(str(key), []).append(theta)
    for key, thetas in by_key.items():
        assert all(t == thetas[0] for t in thetas), key
    assert max(p95.values()) <= HEALTH_P95_MS, f"p95 under load: {p95}"
    assert _wait_idle(server.url)["in_flight"] == 0


def _compute_stats(url: str) -> dict:
    return httpx.get(f"{url}/api/health", timeout=10).json()["compute"]


def _wait_idle(url: str, timeout: float = 30) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        stats = _compute_stats(url)
        if stats["in_flight"] == 0:
            return stats
        time.sleep(0.1)
    raise AssertionError(f"compute still busy after {timeout} s: {stats}")


def test_a_swing_up_past_its_timeout_is_answered_504_and_stopped(server) -> None:
    before = _wait_idle(server.url)
    start = time.perf_counter()
    r = httpx.post(f"{server.url}/api/mpc", json={"g": 10.0, "m": 1.0, "l": 1.0, "steps": 400}, timeout=60)
    seconds = time.perf_counter() - start
    assert r.status_code == 504 and f"within {MPC_TIMEOUT_S:g} s" in r.json()["message"], r.status_code
    assert seconds < MPC_TIMEOUT_S + 2.0
    after = _wait_idle(server.url, timeout=5)  # the episode stopped at its next control step
    assert after["timed_out"] == before["timed_out"] + 1


def test_work_whose_client_disconnected_is_dropped(server) -> None:
    before = _wait_idle(server.url)
    body = b'{"g": 10.0, "m": 1.0, "l": 1.0, "steps": 400}'
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as sock:
        sock.sendall(f"POST /api/mpc HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nContent-Type: application/json\r\n"
                     f"Content-Length: {len(body)}\r\n\r\n".encode() + body)
        deadline = time.time() + 10
        while _compute_stats(server.url)["in_flight"] == 0 and time.time() < deadline:
            time.sleep(0.02)
    # the socket is closed: the server notices within its poll interval and stops the episode
    after = _wait_idle(server.url, timeout=5)
    assert after["abandoned"] == before["abandoned"] + 1, after


if __name__ == "__main__":  # the load: python tests/test_hardening_load.py URL SECONDS REPORT.json
    found = asyncio.run(_clients(sys.argv[1], float(sys.argv[2])))
    with open(sys.argv[3], "w") as handle:
        json.dump(found, handle)
