"""``evaluate control --system cartpole``: the references on the same instances and start sets,
the documented JSON keys, the learned controller's pipeline, and bad input as one error line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcnode.evaluate.control_cartpole import CartPoleEvalConfig, draw_instances, run_task
from vcnode.systems import get_system

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "assets" / "models" / "mujoco-cartpole-vcnodeti"
METRICS = {"success_swingup", "success_balance", "cost_mean", "cost_std", "left_track", "up_median_s",
           "safe_action_rate", "model_failures", "budget_cuts", "n"}


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", "evaluate", "control", "--system", "cartpole", *args],
                          cwd=REPO, capture_output=True, text=True, timeout=600)


def test_references_swing_up_and_balance_and_nominal_knowledge_is_worse(tmp_path):
    out = tmp_path / "o.npz"
    r = run_cli("--model", str(MODEL), "--controllers", "energy_lqr,energy_lqr_nominal", "--instances", "12",
                "--seed", "5", "--workers", "1", "--json", "--no-progress", "--outcomes", str(out))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert set(res["results"]) == {"swingup", "balance"} and res["steps"] == 500 and res["instances"] == 12
    for per in res["results"].values():
        for m in per.values():
            assert METRICS <= set(m) and m["n"] == 12
    down, up = res["results"]["swingup"], res["results"]["balance"]
    assert down["energy_lqr"]["success_swingup"] >= 0.9 and down["energy_lqr"]["success_balance"] == 0.0
    assert up["energy_lqr"]["success_balance"] == 1.0 and up["energy_lqr_nominal"]["success_balance"] == 1.0
    assert down["energy_lqr_nominal"]["cost_mean"] > down["energy_lqr"]["cost_mean"]
    saved = np.load(out)
    assert saved["params"].shape == (12, 4) and saved["swingup__energy_lqr__swingup"].shape == (12,)
    assert res["controller"] is None and res["latency_ms"] is None


def test_the_learned_controller_runs_the_same_episodes_from_its_history():
    cfg = CartPoleEvalConfig(model=str(MODEL), instances=2, steps=110, seed=4)
    params, starts, noise = draw_instances(get_system("cartpole"), 2, cfg.seed, cfg.excitation_steps)
    task = dict(cfg=cfg, start="balance", controller="vcnode", index=np.arange(2), params=params,
                state0=starts["balance"], noise=noise)
    out = run_task(task)
    assert out["cost"].shape == (2,) and np.all(np.isfinite(out["cost"]))
    assert out["qp_s"].shape == (2 * 80,) and np.all(np.isfinite(out["qp_s"]))  # it planned every controlled step
    assert out["model_failures"] == 0
    # the excitation is the same for every controller: the first 30 states agree with the reference's
    ref = run_task({**task, "controller": "energy_lqr"})
    np.testing.assert_array_equal(out["trace_state"][:, :31], ref["trace_state"][:, :31])


@pytest.mark.parametrize("args, option", [
    (["--starts", "gym"], "--starts"),
    (["--controllers", "vcnode,lqr"], "--controllers"),
    (["--rrd", "/nonexistent-vcnode/x.rrd"], "--rrd"),  # --rrd works for the cart-pole; a bad path does not
    (["--excitation", "perlin"], "--excitation"),
    (["--model", "assets/models/mujoco-pendulum-vcnodeti"], "--model"),
])
def test_bad_input_is_one_error_line_naming_the_option(args, option, tmp_path):
    r = run_cli("--instances", "2", "--workers", "1", "--outcomes", str(tmp_path / "o.npz"),
                *(["--model", str(MODEL)] if "--model" not in args else []), *args)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith(f"error: {option}"), r.stderr
    assert not (tmp_path / "o.npz").exists()
