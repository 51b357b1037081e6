"""``evaluate control --system cartpole --rrd``: the recorded episodes are the evaluation's own
(read back with RrdReader: x, θ, force and cost per controller, start set and instance, the
outcome and the summary the JSON reports), the file carries its layout, ``--rrd-episodes`` caps
what is recorded, and a bad ``--rrd`` is one ``error:`` line with nothing written."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from app.cli import cli
from vcnode.evaluate.control_cartpole import CartPoleEvalConfig, draw_instances, evaluate_cartpole
from vcnode.mpc.cartpole.task import swingup_cost
from vcnode.recording import layout as L
from vcnode.recording.log_eval import CARTPOLE_EPISODE_QUANTITIES
from vcnode.systems.cartpole import CartPole

pytestmark = pytest.mark.cli
MODEL = str(Path(__file__).resolve().parents[1] / "assets" / "models" / "mujoco-cartpole-vcnodeti")
SEED = 5


def _series(store, path: str) -> np.ndarray:
    df = store.reader(index=L.MPC_STEP, contents=path).to_pandas()
    column = f"{path}:Scalars:scalars"
    df = df[df[column].notna()]
    assert list(df[L.MPC_STEP].astype(np.int64)) == list(range(len(df)))
    return np.array([v[0] for v in df[column]])


def _static(store, path: str) -> dict:
    row = store.reader(index=None, contents=path).to_pandas().iloc[0]
    return {k.split(":")[-1]: v[0] for k, v in row.items() if k.startswith(path) and v is not None}


def test_the_recording_holds_every_episode_as_evaluated(tmp_path: Path) -> None:
    out = tmp_path / "eval.rrd"
    controllers = ("energy_lqr", "energy_lqr_nominal")
    done = CliRunner().invoke(cli, ["evaluate", "control", "--system", "cartpole", "--model", MODEL, "--instances", "2",
                                    "--seed", str(SEED), "--controllers", ",".join(controllers), "--workers", "1",
                                    "--rrd", str(out), "--json", "--no-progress"])
    assert done.exit_code == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["rrd"] == str(out)
    assert RrdReader(str(out)).blueprints(), "the evaluation layout is stored in the file"
    store = RrdReader(str(out)).stream().collect()
    params, starts, _ = draw_instances(CartPole(), 2, SEED, 30)
    for start, per in result["results"].items():
        for controller in controllers:
            summary = _static(store, L.eval_control_summary(controller, start))
            assert summary["success_swingup"] == pytest.approx(per[controller]["success_swingup"])
            assert summary["cost_mean"] == pytest.approx(per[controller]["cost_mean"])
            totals = []
            for instance in (0, 1):
                x, theta, force, cost = (_series(store, L.eval_episode(controller, start, instance, q))
                                         for q in CARTPOLE_EPISODE_QUANTITIES)
                assert len(x) == len(theta) == 501 and len(force) == len(cost) == 500
                np.testing.assert_allclose([x[0], theta[0]], starts[start][instance, [0, 2]])
                assert np.all(np.abs(force) <= 10.0 + 1e-9)
                outcome = _static(store, L.eval_episode(controller, start, instance, "outcome"))
                assert int(outcome["instance"]) == instance and outcome["m_pole"] == pytest.approx(params[instance, 2])
                assert outcome["total_cost"] == pytest.approx(cost.sum())
                totals.append(cost.sum())
                # the stage cost is the task's, on the recorded state before each step (x and θ
                # are in the file; the speeds are not, so compare what they cannot change)
                assert np.all(cost >= swingup_cost(np.stack([x[:-1], 0 * x[:-1], theta[:-1], 0 * x[:-1]], axis=1),
                                                   force[:, None]) - 1e-9)
            assert np.mean(totals) == pytest.approx(per[controller]["cost_mean"])


@pytest.mark.closed_loop
def test_the_learned_controller_is_recorded_and_rrd_episodes_caps_the_file(tmp_path: Path) -> None:
    out = tmp_path / "vcnode.rrd"
    result = evaluate_cartpole(CartPoleEvalConfig(model=MODEL, instances=2, seed=SEED, controllers=("vcnode",),
                                                  starts=("swingup",), workers=1, progress=False, rrd=str(out),
                                                  rrd_episodes=1))
    store = RrdReader(str(out)).stream().collect()
    entities = store.summary()
    assert f"{L.eval_episode('vcnode', 'swingup', 0, 'theta')} " in entities
    assert f"{L.eval_control_set('vcnode', 'swingup')}/1/" not in entities  # only the first episode
    cost = _series(store, L.eval_episode("vcnode", "swingup", 0, "cost"))
    swung = _static(store, L.eval_episode("vcnode", "swingup", 0, "outcome"))["swingup"]
    assert result["results"]["swingup"]["vcnode"]["n"] == 2 and len(cost) == 500
    assert isinstance(swung, (bool, np.bool_))


@pytest.mark.parametrize("rrd", ["{tmp}/missing/e.rrd", "{tmp}/e.txt"])
def test_a_bad_rrd_is_one_line_and_nothing_runs_or_is_written(tmp_path: Path, rrd: str) -> None:
    done = CliRunner().invoke(cli, ["evaluate", "control", "--system", "cartpole", "--model", MODEL, "--instances", "2",
                                    "--controllers", "energy_lqr", "--rrd", rrd.format(tmp=tmp_path), "--no-progress"])
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: --rrd:"), done.stderr
    assert os.listdir(tmp_path) == []
