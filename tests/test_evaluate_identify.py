"""Identification: the shipped spiral model identifies each unseen spiral from its context; the
benchmark beats the hold prediction and its JSON has the documented keys; bad arguments fail in
one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcnode.data.generate import GenerateConfig, generate_dataset
from vcnode.data.windows import CONTEXT
from vcnode.evaluate.identify import run_identify_benchmark
from vcnode.models.checkpoint import load_checkpoint
from vcnode.models.predictor import Predictor

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parents[1]
SPIRAL = REPO / "assets" / "models" / "spiral-vcnodeti"
TOP_KEYS = {"model", "kind", "system", "episodes", "seed", "context", "horizon", "features", "measure", "data",
            "rmse", "models", "hold_rmse", "threads", "torch", "wall_time_s"}
MODEL_KEYS = {"path", "kind", "rmse", "rmse_per_feature", "rmse_per_step", "latency_ms"}


def test_shipped_spiral_model_identifies_each_instance_from_its_own_context():
    """Few-shot identification: with its own 30-step context a spiral is predicted far better
    than with the context of another spiral (same current state and horizon)."""
    loaded = load_checkpoint(SPIRAL)
    pred = Predictor(loaded)
    assert pred.latent_dim == 2
    ds = generate_dataset(GenerateConfig(system="spiral", episodes=200, steps=61, seed=424242))
    x, u = ds.x, ds.u
    target = pred.x_norm.transform(x[:, CONTEXT + 1:])

    def rmse(ctx_x: np.ndarray) -> float:
        out = pred.predict(ctx_x, u[:, :CONTEXT], x[:, CONTEXT], u[:, CONTEXT:CONTEXT + 30])[0]
        return float(np.sqrt(((pred.x_norm.transform(out) - target) ** 2).mean()))

    own = rmse(x[:, :CONTEXT])
    # another instance's context, moved so that it ends where this window's context ends
    other = np.roll(x[:, :CONTEXT], 1, axis=0)
    other = other - other[:, -1:] + x[:, CONTEXT - 1:CONTEXT]
    swapped = rmse(other)
    assert own < 0.8 * swapped, (own, swapped)
    # the identified systems differ between instances
    ident = pred.identify(x[:, :CONTEXT], u[:, :CONTEXT])
    assert np.std(ident.A_d.reshape(200, -1), axis=0).max() > 1e-3


def test_benchmark_beats_holding_the_state_and_reports_documented_keys():
    result = run_identify_benchmark(SPIRAL, episodes=64, seed=777, baselines=[], solvers=["exact", "rk4"],
                                    repeats=2)
    assert TOP_KEYS <= set(result)
    entry = result["models"]["spiral-vcnodeti"]
    assert MODEL_KEYS <= set(entry) and len(entry["rmse_per_step"]) == 30
    assert set(entry["rmse_per_feature"]) == {"x1", "x2"}
    assert set(entry["latency_ms"]) == {"exact", "rk4"}
    assert all(v > 0 for v in entry["latency_ms"]["exact"].values())
    assert entry["rmse"] < 0.8 * result["hold_rmse"], (entry["rmse"], result["hold_rmse"])
    # errors grow along the horizon
    assert entry["rmse_per_step"][-1] > entry["rmse_per_step"][0]


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", "evaluate", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


def test_identify_cli_prints_json_with_the_documented_keys():
    r = run_cli("identify", "--model", str(SPIRAL), "--episodes", "16", "--seed", "5", "--solvers", "exact",
                "--baselines", "none", "--json")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert TOP_KEYS <= set(result) and result["episodes"] == 16
    assert MODEL_KEYS <= set(result["models"]["spiral-vcnodeti"])
    assert set(result["rmse"]) == {"spiral-vcnodeti", "hold"}


@pytest.mark.parametrize("args, needle", [
    (["identify", "--model", "/nonexistent/model"], "no checkpoint"),
    (["identify", "--model", str(SPIRAL), "--episodes", "0"], "episodes must be"),
    (["identify", "--model", str(SPIRAL), "--solvers", "leapfrog"], "unknown solver"),
    (["identify", "--model", str(SPIRAL), "--baselines", "cnode"], "no baseline 'cnode'"),
])
def test_identify_cli_bad_arguments_fail_with_one_line(args, needle):
    r = run_cli(*args)
    assert r.returncode == 2
    lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], r.stderr


def test_held_out_windows_come_from_the_generated_files_only():
    """The shipped pendulum model was fine-tuned on an on-policy file (``vcnode-app collect``):
    the benchmark regenerates only the generated (excitation) files, with the same windows as a
    card that never listed the collected one."""
    import copy

    from vcnode.evaluate.identify import heldout_windows

    loaded = load_checkpoint(REPO / "assets" / "models" / "mujoco-pendulum-vcnodeti")
    files = loaded.card["data"]["files"]
    assert any((f.get("config") or {}).get("kind") == "mpc-collect" for f in files)
    x, u, p, used = heldout_windows(loaded, 40, seed=5)
    assert x.shape == (40, 61, 3) and all(c["actions"] in ("mixed", "perlin", "uniform") for c in used)
    stripped = copy.copy(loaded)
    stripped.card = dict(loaded.card, data=dict(loaded.card["data"],
                         files=[f for f in files if (f.get("config") or {}).get("kind") != "mpc-collect"]))
    x2, u2, p2, _ = heldout_windows(stripped, 40, seed=5)
    np.testing.assert_array_equal(x, x2)
    np.testing.assert_array_equal(u, u2)
