"""Every bad argument to every subcommand: one ``error:`` line naming the option, exit 2,
nothing written and no folder created; output paths are checked before any work starts.

Most cases run the real command line in-process (typer's runner, the same ``cli`` object
the console script calls); the first two also run ``vcnode-app`` as a subprocess.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from app.cli import cli
from app.settings import DEFAULT_MODEL
from serve_process import SERVE_ENV, VCNODE_APP

MODEL = str(DEFAULT_MODEL)

pytestmark = pytest.mark.cli


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.fixture
def files(tmp_path: Path) -> dict[str, str]:
    """A corrupt ``.npz``, a spiral-shaped dataset (2 observations, no action), a plain file."""
    (tmp_path / "corrupt.npz").write_bytes(b"PK\x03\x04 not really a zip")
    np.savez(tmp_path / "spiral.npz", x=np.zeros((2, 10, 2)), u=np.zeros((2, 10, 0)), system=np.array("spiral"))
    (tmp_path / "afile").write_text("a file, not a folder")
    return {"tmp": str(tmp_path), "corrupt": str(tmp_path / "corrupt.npz"), "spiral": str(tmp_path / "spiral.npz"),
            "afile": str(tmp_path / "afile")}


CASES = [
    # the cases
    (["train", "--system", "pendulum", "--data", "{spiral}", "--out", "/proc/vcnode-run"], "--out"),
    (["train", "--system", "pendulum", "--data", "{spiral}", "--out", "{tmp}/run"], "--data"),  # 2 observations
    (["train", "--system", "pendulum", "--data", "{corrupt}", "--out", "{tmp}/run"], "--data"),
    (["evaluate", "control", "--model", MODEL, "--png", "/nonexistent-vcnode/c.png"], "--png"),
    (["record", "--samples", "-1", "--out", "{tmp}/r.rrd"], "--samples"),
    (["record", "--seed", "-1", "--out", "{tmp}/r.rrd"], "--seed"),
    # more of every subcommand
    (["record", "--g", "99", "--out", "{tmp}/r.rrd"], "--g"),
    (["record", "--out", "{tmp}/missing/r.rrd"], "--out"),
    (["record", "--out", "{tmp}/r.txt"], "--out"),
    (["record", "--solver", "rk45", "--out", "{tmp}/r.rrd"], "--solver"),
    (["record", "--frobnicate"], "--frobnicate"),
    (["generate", "pendulum", "--episodes", "0", "--out", "{tmp}/d.npz"], "--episodes"),
    (["generate", "pendulum", "--episodes", "3", "--out", "{afile}/d.npz"], "--out"),
    (["generate", "pendulum", "--episodes", "3", "--start", "up", "--out", "{tmp}/d.npz"], "--start"),
    (["generate", "pendulum", "--episodes", "3", "--seed", "-1", "--out", "{tmp}/d.npz"], "--seed"),
    (["collect", "--model", MODEL, "--noise", "x", "--out", "{tmp}/c.npz"], "--noise"),
    (["collect", "--model", MODEL, "--episodes", "0", "--out", "{tmp}/c.npz"], "--episodes"),
    (["collect", "--model", "{tmp}/nomodel", "--out", "{tmp}/c.npz"], "--model"),
    (["collect", "--model", MODEL, "--mpc", "nonsense=1", "--out", "{tmp}/c.npz"], "--mpc"),
    (["train", "--system", "pendulum", "--out", "{tmp}/run"], "--data"),
    (["train", "--system", "moon", "--data", "{spiral}", "--out", "{tmp}/run"], "--system"),
    (["train", "--system", "spiral", "--data", "{spiral}", "--out", "{afile}"], "--out"),
    (["train", "--system", "spiral", "--data", "{spiral}", "--out", "{tmp}/a/b/run"], "--out"),
    (["train", "--system", "spiral", "--data", "{spiral}", "--out", "{tmp}/run", "--epochs", "0"], "--epochs"),
    (["train", "--system", "spiral", "--data", "{spiral}", "--out", "{tmp}/run", "--init-from", "{tmp}/x"],
     "--init-from"),
    (["train", "--system", "spiral", "--data", "{spiral}"], "--out"),
    (["evaluate", "control", "--model", MODEL, "--instances", "0"], "--instances"),
    (["evaluate", "control", "--model", MODEL, "--rrd", "{tmp}/missing/e.rrd"], "--rrd"),
    (["evaluate", "control", "--model", "{tmp}", "--instances", "2"], "--model"),
    (["evaluate", "identify", "--model", "{tmp}/nomodel"], "--model"),
    (["evaluate", "identify", "--model", MODEL, "--solvers", "leapfrog"], "--solvers"),
    (["calibrate", "--model", "{tmp}/nomodel"], "--model"),
    (["calibrate", "--model", MODEL, "--instances", "0"], "--instances"),
    (["view", "{tmp}/missing.rrd"], "FILE"),
    (["view", "{afile}"], "FILE"),
    (["serve", "--port", "70000"], "--port"),
    (["serve", "--recordings", "{afile}", "--port", "0", "--viser-port", "0"], "--recordings"),
    (["serve", "--recordings", "{tmp}/no/rec", "--port", "0", "--viser-port", "0"], "--recordings"),
    (["serve", "--model", "{tmp}/nomodel", "--port", "0", "--viser-port", "0", "--no-recordings"], "--model"),
]


@pytest.mark.parametrize(("args", "option"), CASES, ids=[" ".join(a[:3]) + f" [{o}]" for a, o in CASES])
def test_a_bad_argument_is_one_line_naming_the_option(files: dict[str, str], args: list[str], option: str) -> None:
    root = Path(files["tmp"])
    before = _tree(root)
    argv = [a.format(**files) for a in args]
    done = CliRunner().invoke(cli, argv)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.exit_code == 2, (argv, done.stdout, done.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: ") and option in lines[0], done.stderr
    assert "Traceback" not in done.stdout + done.stderr and "╭" not in done.stderr  # no usage box
    assert _tree(root) == before, sorted(_tree(root) - before)  # nothing written, no folder made
    assert not Path("/nonexistent-vcnode").exists() and not Path("/proc/vcnode-run").exists()


@pytest.mark.parametrize("argv", [["record", "--samples", "-1"], ["evaluate", "control", "--model", MODEL,
                                                                    "--png", "/nonexistent-vcnode/c.png"]])
def test_the_console_script_says_the_same(tmp_path: Path, argv: list[str]) -> None:
    done = subprocess.run([VCNODE_APP, *argv], capture_output=True, text=True, env=SERVE_ENV, cwd=tmp_path,
                          timeout=120)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert os.listdir(tmp_path) == [] and not Path("/nonexistent-vcnode").exists()
