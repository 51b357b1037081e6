"""Identification: the shipped spiral model recovers eig(W) of unseen spirals; the benchmark
beats the hold prediction and its JSON has the documented keys; bad arguments fail in one line."""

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

REPO = Path(__file__).resolve().parents[1]
SPIRAL = REPO / "assets" / "models" / "spiral-vcnodeti"
TOP_KEYS = {"model", "kind", "system", "episodes", "seed", "context", "horizon", "features", "measure", "data",
            "rmse", "models", "hold_rmse", "threads", "torch", "wall_time_s"}
MODEL_KEYS = {"path", "kind", "rmse", "rmse_per_feature", "rmse_per_step", "latency_ms"}


def upper_eigenvalue(M: np.ndarray) -> np.ndarray:
    """The eigenvalue with non-negative imaginary part of each 2×2 matrix (E, 2, 2) -> (E,)."""
    ev = np.linalg.eigvals(M)
    return np.where(ev[:, 0].imag >= ev[:, 1].imag, ev[:, 0], ev[:, 1])


def test_shipped_spiral_model_recovers_the_eigenvalues_of_unseen_spirals():
    loaded = load_checkpoint(SPIRAL)
    pred = Predictor(loaded)
    assert pred.latent_dim == 2  # the identified system is exactly one oscillatory pair
    # fresh instances (seed never used for training), one 30-step context each
    ds = generate_dataset(GenerateConfig(system="spiral", episodes=200, steps=CONTEXT, seed=424242))
    ident = pred.identify(ds.x[:, :CONTEXT], ds.u[:, :CONTEXT])
    lam_model = np.log(upper_eigenvalue(ident.A_d.astype(np.float64)).astype(complex)) / loaded.dt  # continuous
    lam_true = upper_eigenvalue(ds.params.reshape(-1, 2, 2))
    freq_err = np.abs(lam_model.imag - lam_true.imag) / lam_true.imag
    decay_err = np.abs(lam_model.real - lam_true.real)
    # the frequency of rotation is identified within a few per cent for most spirals ...
    assert np.median(freq_err) < 0.05, np.median(freq_err)
    assert np.mean(freq_err < 0.15) > 0.9
    # ... and the decay rate (true Re λ = trace/2 ≈ -0.05 ± 0.035 1/s) to a fraction of its spread
    assert np.median(decay_err) < 0.02, np.median(decay_err)
    # identification is instance-specific: it tracks the true frequency across instances
    assert np.corrcoef(lam_model.imag, lam_true.imag)[0, 1] > 0.95


def test_benchmark_beats_holding_the_state_and_reports_documented_keys():
    result = run_identify_benchmark(SPIRAL, episodes=64, seed=777, baselines=[], solvers=["exact", "rk4"],
                                    repeats=2)
    assert TOP_KEYS <= set(result)
    entry = result["models"]["spiral-vcnodeti"]
    assert MODEL_KEYS <= set(entry) and len(entry["rmse_per_step"]) == 30
    assert set(entry["rmse_per_feature"]) == {"x1", "x2"}
    assert set(entry["latency_ms"]) == {"exact", "rk4"}
    assert all(v > 0 for v in entry["latency_ms"]["exact"].values())
    assert entry["rmse"] < 0.3 * result["hold_rmse"], (entry["rmse"], result["hold_rmse"])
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
])
def test_identify_cli_bad_arguments_fail_with_one_line(args, needle):
    r = run_cli(*args)
    assert r.returncode == 1
    lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], r.stderr
