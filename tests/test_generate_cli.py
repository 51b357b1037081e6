"""``vcnode-app generate`` in a subprocess: the happy path writes a loadable, reproducible file;
bad arguments print one ``error:`` line, exit non-zero and leave no file behind."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcnode.data.generate import load_dataset

pytestmark = pytest.mark.cli

ROOT = Path(__file__).resolve().parents[1]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", "generate", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_happy_path_pendulum_and_spiral(tmp_path):
    out = tmp_path / "p.npz"
    r = run("pendulum", "--episodes", "40", "--steps", "90", "--seed", "3", "--actions", "mixed",
            "--start", "down", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout
    ds = load_dataset(out)
    assert ds.x.shape == (40, 90, 3) and ds.system == "pendulum" and ds.seed == 3
    assert ds.config["actions"] == "mixed" and ds.config["start"] == "down"
    assert np.allclose(ds.state[:, 0], [np.pi, 0.0])
    again = tmp_path / "p2.npz"
    assert run("pendulum", "--episodes", "40", "--steps", "90", "--seed", "3", "--actions", "mixed",
               "--start", "down", "--out", str(again)).returncode == 0
    assert out.read_bytes() == again.read_bytes()

    # --params uniform: other instances, same support, recorded and reproduced by the card's command
    uni = tmp_path / "u.npz"
    r = run("pendulum", "--episodes", "200", "--steps", "3", "--seed", "3", "--params", "uniform", "--out", str(uni))
    assert r.returncode == 0, r.stderr
    du = load_dataset(uni)
    assert du.config["params"] == "uniform" and ds.config["params"] == "normal"
    g = du.params[:, 0]
    assert g.min() >= 4.0 and g.max() <= 16.0
    assert np.mean((g < 6.0) | (g > 14.0)) > 0.22  # uniform: 1/3 there; the normal: 14 %
    from vcnode.train.loop import generate_command
    assert "--params uniform" in generate_command(dict(path=str(uni), config=du.config))
    assert "--params" not in generate_command(dict(path=str(out), config=ds.config))

    sp = tmp_path / "s.npz"
    r = run("spiral", "--episodes", "12", "--out", str(sp))
    assert r.returncode == 0, r.stderr
    s = load_dataset(sp)
    assert s.x.shape == (12, 400, 2) and s.u.shape == (12, 400, 0) and s.params.shape == (12, 4)
    assert sorted(os.listdir(tmp_path)) == ["p.npz", "p2.npz", "s.npz", "u.npz"]  # no temporary files left


@pytest.mark.parametrize(
    "args, message",
    [
        (["nosuchsystem"], "unknown system"),
        (["pendulum", "--episodes", "0"], "episodes must be a positive integer"),
        (["pendulum", "--steps", "-5"], "steps must be a positive integer"),
        (["pendulum", "--actions", "sine"], "unknown action kind"),
        (["pendulum", "--start", "sideways"], "unknown start mode"),
        (["pendulum", "--out", "{tmp}/missing/d.npz"], "does not exist"),
        (["pendulum", "--out", "{tmp}/afile.txt/d.npz"], "does not exist"),
        (["pendulum", "--out", "{tmp}/d.txt"], "must end in .npz"),
        (["pendulum", "--no-out"], "--out"),
        (["pendulum", "--episodes", "many"], "--episodes must be an integer"),
        (["pendulum", "--seed", "-1"], "seed must be a non-negative integer"),
        (["--no-out"], "give a SYSTEM"),
        (["pendulum", "--params", "wide"], "unknown parameter distribution"),
        (["pendulum", "--nominal", "--params", "uniform"], "contradicts"),
        (["spiral", "--params", "uniform"], "its own way"),
    ],
)
def test_bad_arguments_fail_cleanly(tmp_path, args, message):
    (tmp_path / "afile.txt").write_text("not a folder")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "--no-out" in args:
        args.remove("--no-out")
    elif "--out" not in args:
        args += ["--out", str(tmp_path / "d.npz")]
    r = run(*args, "--episodes", "3") if "--episodes" not in args else run(*args)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert sorted(os.listdir(tmp_path)) == ["afile.txt"]  # nothing written, no partial file
