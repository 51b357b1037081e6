"""Sharded evaluation: ``evaluate identify`` and ``evaluate control`` on two ``torchrun`` ranks
merge into the JSON of one process, bit for bit, but for the timings."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import SHIPPED_MODEL
from vcnode.evaluate.control import ControlEvalConfig, evaluate_control
from vcnode.evaluate.identify import SHARD_WINDOWS, run_identify_benchmark

pytestmark = pytest.mark.cli

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL="egl")
#: what differs between any two runs, sharded or not
TIMINGS = ("wall_time_s", "latency_ms")


def torchrun(*args: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                        "-m", "app.cli", "evaluate", *args, "--json"], cwd=ROOT, capture_output=True, text=True,
                       timeout=600, env=ENV)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)  # rank 0 alone prints: one JSON document


def without_timings(result: dict) -> str:
    rest = {k: v for k, v in result.items() if k not in TIMINGS}
    if "models" in rest:
        rest["models"] = {n: {k: v for k, v in m.items() if k != "latency_ms"} for n, m in rest["models"].items()}
    return json.dumps(rest, sort_keys=True)


def test_identify_on_two_ranks_equals_one_process():
    episodes = 2 * SHARD_WINDOWS + 88  # three blocks: rank 0 predicts two, rank 1 one
    sharded = torchrun("identify", "--model", str(SHIPPED_MODEL), "--episodes", str(episodes), "--seed", "777",
                       "--baselines", "cnode", "--no-latency")
    single = json.loads(json.dumps(run_identify_benchmark(str(SHIPPED_MODEL), episodes, 777, ["cnode"],
                                                          latency=False)))
    assert sharded["episodes"] == episodes and len(sharded["models"]) == 2
    assert without_timings(sharded) == without_timings(single)
    # the comparison can fail: another seed gives other numbers
    other = run_identify_benchmark(str(SHIPPED_MODEL), episodes, 778, ["cnode"], latency=False)
    assert other["rmse"] != sharded["rmse"]


def test_control_on_two_ranks_equals_one_process():
    args = dict(instances=4, seed=3, chunk=2, workers=1, controllers=("vcnode", "energy_lqr"))
    sharded = torchrun("control", "--model", str(SHIPPED_MODEL), "--instances", "4", "--seed", "3", "--chunk", "2",
                       "--workers", "1", "--controllers", "vcnode,energy_lqr", "--no-progress")
    single = json.loads(json.dumps(evaluate_control(ControlEvalConfig(model=str(SHIPPED_MODEL), progress=False,
                                                                      **args))))
    assert sharded["results"]["down"]["vcnode"]["n"] == 4
    assert without_timings(sharded) == without_timings(single)
    assert sharded["latency_ms"] is not None  # rank 0 still times the learned controller
