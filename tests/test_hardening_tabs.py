"""No leaks and no half-built tabs: browser tabs opened and closed in rounds leave the server's
threads and memory where they were, every closed tab's recording is complete, and a value
sent the moment a control appears never reaches a tab whose scene is not built yet.

A real ``vcnode-app serve`` (recording on: each tab owns a Rerun stream with its threads) and
headless viser clients over the real websocket (``tests/viser_wire.py``). Tabs per round and
rounds: ``VCNODE_SOAK_TABS`` (10) and ``VCNODE_SOAK_ROUNDS`` (10), so 100 tabs by default;
the figures are printed (``pytest -s``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from serve_process import get_json, wait_for
from vcnode.recording.viewer import private_env, rerun_binary
from viser_wire import ViserClient

TABS = int(os.environ.get("VCNODE_SOAK_TABS", "10"))
ROUNDS = int(os.environ.get("VCNODE_SOAK_ROUNDS", "10"))
MEMORY_SLACK_MB = 50.0
THREAD_SLACK = 4  # viser's callback pool may start a thread or two more than the warm-up needed

pytestmark = pytest.mark.server


def _proc_status(pid: int) -> tuple[int, float]:
    """(threads, resident MB) of process ``pid``."""
    fields = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
    return int(fields["Threads"]), int(fields["VmRSS"].split()[0]) / 1024.0


def _thread_names(pid: int) -> dict[str, int]:
    """How many threads of process ``pid`` carry each name (the kernel's ``comm``)."""
    names: dict[str, int] = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
        except OSError:
            continue
        names[name] = names.get(name, 0) + 1
    return names


def _round(server, n: int, g: float) -> None:
    """Open ``n`` tabs at once, move g on each the moment its slider appears, wait until each
    showed that identification, close them all and wait until the server has no session."""
    clients: list[ViserClient] = []
    movers = []
    failures: list[BaseException] = []

    def move(client: ViserClient) -> None:
        try:
            client.set_value("g (m/s²)", g, timeout=170)
        except BaseException as exc:  # reported by the test thread below
            failures.append(exc)

    for _ in range(n):
        client = ViserClient(server.viser_port, origin=f"http://127.0.0.1:{server.viser_port}")
        clients.append(client)
        mover = threading.Thread(target=move, args=(client,), daemon=True)
        mover.start()
        movers.append(mover)
    try:
        for mover in movers:
            mover.join(timeout=180)
        assert not failures, failures

        seen: list = []

        def all_moved() -> bool:
            seen[:] = get_json(f"{server.url}/api/sessions")
            return len(seen) == n and all(
                not s["busy"] and abs(s.get("identify", {}).get("g", 0.0) - g) < 1e-9 for s in seen)

        try:
            wait_for(f"{n} tabs to show g = {g}", all_moved, timeout=180)
        except AssertionError as exc:
            brief = [(s["id"], s["busy"], s["params"]["g"], s.get("identify", {}).get("g"), s["identify_count"],
                      s["last_error"]) for s in seen]
            server.proc.send_signal(signal.SIGUSR1)  # serve dumps every thread's stack to stderr
            time.sleep(2)
            raise AssertionError(f"{exc}: {brief}; server said: {''.join(server.err)[-6000:]}") from None
        errors = [s["last_error"] for s in get_json(f"{server.url}/api/sessions") if s["last_error"]]
        assert not errors, errors
    finally:
        for client in clients:
            client.close()
    wait_for("every tab to be closed", lambda: get_json(f"{server.url}/api/sessions") == [], timeout=60)
    time.sleep(0.5)  # the disconnect callbacks close the recordings after the session list is empty


@pytest.mark.slow
def test_tabs_opened_and_closed_in_rounds_leave_nothing_behind(start_explorer) -> None:
    server = start_explorer()
    pid = server.proc.pid
    _round(server, TABS, 11.0)  # warm-up: viser's callback pool, torch and MuJoCo reach their working set
    threads0, rss0 = _proc_status(pid)
    trace = [(threads0, rss0)]
    start = time.perf_counter()
    for k in range(ROUNDS):
        _round(server, TABS, 9.0 + 0.1 * k)
        trace.append(_proc_status(pid))
    seconds = time.perf_counter() - start
    threads, rss = trace[-1]
    print(f"\n{ROUNDS} rounds of {TABS} tabs in {seconds:.0f} s: threads {threads0} -> {threads} "
          f"(max {max(t for t, _ in trace)}), RSS {rss0:.0f} -> {rss:.0f} MB (max {max(m for _, m in trace):.0f})")
    names = _thread_names(pid)
    assert not {"ChunkBatcher::c", "RecordingStream", "file_writer"} & set(names), names  # no stream left
    assert threads <= threads0 + THREAD_SLACK, (trace, names)
    assert rss - rss0 <= MEMORY_SLACK_MB, trace
    # every closed tab's recording is complete: no marker left, each file verifies with its footer
    folder = server.recordings
    files = sorted(folder.glob("*.rrd"))
    assert len(files) == TABS * (ROUNDS + 1)
    assert not list(folder.glob(".*.open"))
    done = subprocess.run([str(rerun_binary()), "rrd", "verify", *map(str, files)], capture_output=True, text=True,
                          env=private_env(folder.parent / f"{folder.name}-home"), timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert not any("Traceback" in line or "AttributeError" in line for line in server.err), "".join(server.err)
