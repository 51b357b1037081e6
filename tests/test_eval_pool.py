"""Stopping an evaluation stops its workers: SIGTERM to ``evaluate control`` leaves no worker
process computing (they once ran on for 47 minutes after their parent was killed)."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]


def pool_workers(parent: psutil.Process) -> list[psutil.Process]:
    """The multiprocessing workers ``parent`` spawned (not its resource tracker)."""
    found = []
    for child in parent.children():
        try:
            cmdline = " ".join(child.cmdline())
        except psutil.NoSuchProcess:
            continue
        if "spawn_main" in cmdline:
            found.append(child)
    return found


def running(proc: psutil.Process) -> bool:
    """Alive and not a zombie (a container's first process may never reap an orphan)."""
    try:
        return proc.is_running() and proc.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_sigterm_to_an_evaluation_ends_its_workers(tmp_path):
    log = tmp_path / "stderr.txt"
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "evaluate", "control", "--system", "cartpole",
                                 "--model", "x", "--controllers", "ilqr", "--instances", "400", "--chunk", "50",
                                 "--workers", "2", "--no-progress"], cwd=REPO, stdout=subprocess.DEVNULL,
                                stderr=err)
    try:
        parent = psutil.Process(proc.pid)
        deadline = time.time() + 180
        workers: list[psutil.Process] = []
        while time.time() < deadline and len(workers) < 2:
            assert proc.poll() is None, f"the evaluation ended first ({proc.returncode}): {log.read_text()[-2000:]}"
            time.sleep(0.5)
            workers = pool_workers(parent)
        assert len(workers) >= 2, f"no pool after 180 s: {log.read_text()[-2000:]}"
        time.sleep(2)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        assert proc.returncode != 0
        deadline = time.time() + 30
        while time.time() < deadline and any(running(w) for w in workers):
            time.sleep(0.5)
        alive = [w for w in workers if running(w)]
        assert not alive, f"workers still running after their parent ended: {[p.pid for p in alive]}"
    finally:
        if proc.poll() is None:
            proc.kill()
