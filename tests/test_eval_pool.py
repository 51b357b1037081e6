"""Stopping an evaluation stops its workers: SIGTERM to ``evaluate control`` leaves no worker
process computing (they once ran on for 47 minutes after their parent was killed)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-eo", "pid,ppid"], capture_output=True, text=True).stdout.split()[2:]
    pairs = list(zip(map(int, out[::2]), map(int, out[1::2])))
    return [p for p, parent in pairs if parent == pid]


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    state = subprocess.run(["ps", "-o", "stat=", "-p", str(pid)], capture_output=True, text=True).stdout.strip()
    return bool(state) and not state.startswith("Z")


def test_sigterm_to_an_evaluation_ends_its_workers():
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "evaluate", "control", "--system", "cartpole",
                             "--model", "x", "--controllers", "ilqr", "--instances", "400", "--chunk", "50",
                             "--workers", "2", "--no-progress"], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        workers: list[int] = []
        while time.time() < deadline and len(workers) < 2:
            time.sleep(0.5)
            workers = [c for c in children(proc.pid) if "spawn_main" in
                       subprocess.run(["ps", "-o", "args=", "-p", str(c)], capture_output=True, text=True).stdout]
        assert len(workers) >= 2, "the pool never started"
        time.sleep(2)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        assert proc.returncode != 0
        deadline = time.time() + 30
        while time.time() < deadline and any(alive(w) for w in workers):
            time.sleep(0.5)
        assert not any(alive(w) for w in workers)
    finally:
        if proc.poll() is None:
            proc.kill()
