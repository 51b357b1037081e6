"""``vcnode-app evaluate control`` runs end to end on a handful of instances (subprocess,
real simulators and solver, the shipped checkpoint) and its JSON has the documented keys
with values in range; bad arguments give one error line."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import SHIPPED_MODEL
from vcnode.mpc.pendulum.success import success_cadm, success_strict

pytestmark = pytest.mark.cli

CLI = [sys.executable, "-m", "app.cli", "evaluate", "control"]
METRICS = {"success_cadm", "success_strict", "return_mean", "return_std", "safe_action_rate", "model_failures", "budget_cuts", "n"}
LATENCY = {"identify_single", "identify_batched_per_instance", "qp", "qp_solve", "total_single"}


def test_success_rules():
    T = 201
    up = np.zeros((1, T))
    late = np.full((1, T), np.pi)
    late[0, 120:] = 0.05  # upright for the last 81 states only
    wobbly = np.zeros((1, T))
    wobbly[0, -10] = 0.2
    assert success_cadm(up)[0] and not success_cadm(late)[0] and success_cadm(wobbly)[0]
    assert success_strict(up, np.zeros((1, T)))[0] and success_strict(late, np.zeros((1, T)))[0]
    assert not success_strict(wobbly, np.zeros((1, T)))[0]
    assert not success_strict(up, np.full((1, T), 0.6))[0]


def test_evaluate_control_json_has_the_documented_keys(tmp_path):
    png = tmp_path / "control.png"
    repo = SHIPPED_MODEL.parents[2]
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.run(CLI + ["--model", str(SHIPPED_MODEL), "--instances", "4", "--seed", "3", "--chunk", "2",
                                 "--json", "--no-progress", "--png", str(png)],
                          capture_output=True, text=True, env=env, cwd=repo, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert out["instances"] == 4 and out["seed"] == 3 and out["steps"] == 200 and out["horizon"] == 24
    assert out["excitation"] == "pump" and out["excitation_steps"] == 30
    assert out["wall_time_s"] > 0 and out["png"] == str(png) and png.stat().st_size > 10_000
    assert set(out["params"]) == {"g", "m", "l"}
    for name, (nominal, s) in {"g": (10.0, out["params"]["g"]), "m": (1.0, out["params"]["m"]),
                               "l": (1.0, out["params"]["l"])}.items():
        assert 0.4 * nominal <= s["min"] <= s["mean"] <= s["max"] <= 1.6 * nominal, name
    assert set(out["results"]) == {"gym", "down"}
    for start, per in out["results"].items():
        assert set(per) == {"vcnode", "ilqr", "energy_lqr"}
        for name, m in per.items():
            assert set(m) == METRICS
            assert m["n"] == 4
            assert 0.0 <= m["success_cadm"] <= 1.0 and 0.0 <= m["success_strict"] <= 1.0
            assert 0.0 <= m["safe_action_rate"] <= 1.0
            assert -200 * (np.pi**2 + 0.1 * 64 + 0.004) <= m["return_mean"] <= 0.0 and m["return_std"] >= 0.0
        # the references know the true dynamics: from Gymnasium's starts they all swing up
    assert out["results"]["gym"]["energy_lqr"]["success_cadm"] >= 0.75
    assert out["outcomes"] is None
    for start, per in out["by_gravity_torque"].items():
        assert set(per) == set(out["results"][start])
        for rows in per.values():
            assert sum(r["n"] for r in rows) == 4
    from vcnode.evaluate.failure_modes import MODES

    for start, per in out["failure_modes"].items():
        assert set(per) == set(out["results"][start])
        for name, fr in per.items():
            assert list(fr) == list(MODES) and sum(fr.values()) == pytest.approx(1.0)
            # the held modes are CaDM's successes
            assert fr["held"] + fr["held_off"] == pytest.approx(out["results"][start][name]["success_cadm"])
    assert set(out["latency_ms"]) == LATENCY
    for v in out["latency_ms"].values():
        assert 0.0 < v["median"] <= v["p95"] < 10_000
    # one OSQP solve is part of a step's planning (which runs sqp_iterations of them)
    assert out["latency_ms"]["qp_solve"]["median"] <= out["latency_ms"]["qp"]["median"]
    # the learned controller's full settings, core and task, are recorded (the defaults change over time)
    from dataclasses import asdict

    from vcnode.mpc.core import LatentMPCConfig
    from vcnode.mpc.pendulum import PendulumSwingUp

    assert out["controller"] == json.loads(json.dumps({**asdict(LatentMPCConfig()), **asdict(PendulumSwingUp())}))
    assert out["results"]["gym"]["vcnode"]["model_failures"] == 0
    assert out["results"]["gym"]["vcnode"]["budget_cuts"] == 0  # no time budget by default


def test_mpc_options_reach_the_controller_and_are_recorded(tmp_path):
    repo = SHIPPED_MODEL.parents[2]
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.run(CLI + ["--model", str(SHIPPED_MODEL), "--instances", "2", "--controllers", "vcnode",
                                 "--starts", "gym", "--workers", "1", "--json", "--no-progress",
                                 "--mpc", "sqp_iterations=1", "--mpc", "ridge=0.01", "--mpc", "speed_weight=0.05"],
                          capture_output=True, text=True, env=env, cwd=repo, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert out["config"]["controller_options"] == {"sqp_iterations": 1, "ridge": 0.01, "speed_weight": 0.05}
    assert out["controller"]["sqp_iterations"] == 1 and out["controller"]["ridge"] == 0.01
    assert out["controller"]["speed_weight"] == 0.05  # a task setting


def test_references_only_run_needs_no_model(tmp_path):
    repo = SHIPPED_MODEL.parents[2]
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.run(CLI + ["--model", "unused", "--instances", "2", "--controllers", "energy_lqr",
                                 "--starts", "down", "--workers", "1", "--json", "--no-progress"],
                          capture_output=True, text=True, env=env, cwd=repo, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert set(out["results"]) == {"down"} and set(out["results"]["down"]) == {"energy_lqr"}
    assert out["latency_ms"] is None and out["png"] is None


def test_outcomes_file_and_gravity_torque_bins_agree_with_the_summary(tmp_path):
    """The per-instance table (``--outcomes``) holds what the summary is the mean of, and the
    ``by_gravity_torque`` bins partition the instances by m·g·l/2."""
    from vcnode.evaluate.breakdown import GRAVITY_TORQUE_EDGES

    repo = SHIPPED_MODEL.parents[2]
    env = dict(os.environ, MUJOCO_GL="egl")
    path = tmp_path / "outcomes.npz"
    proc = subprocess.run(CLI + ["--model", "unused", "--instances", "12", "--seed", "4", "--controllers", "energy_lqr",
                                 "--workers", "1", "--json", "--no-progress", "--outcomes", str(path)],
                          capture_output=True, text=True, env=env, cwd=repo, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert out["outcomes"] == str(path)
    with np.load(path, allow_pickle=False) as f:
        table = {k: f[k] for k in f.files}
    params = table["params"]
    assert params.shape == (12, 3) and list(table["param_names"]) == ["g", "m", "l"]
    np.testing.assert_allclose(table["gravity_torque"], params.prod(axis=1) / 2)
    assert table["start_state__gym"].shape == (12, 2) and np.all(table["start_state__down"][:, 1] == 0)
    bins_seen = 0
    for start in ("gym", "down"):
        summary = out["results"][start]["energy_lqr"]
        ret, cadm = table[f"{start}__energy_lqr__return"], table[f"{start}__energy_lqr__cadm"]
        strict = table[f"{start}__energy_lqr__strict"]
        assert cadm.dtype == bool and ret.shape == (12,)
        assert summary["success_cadm"] == pytest.approx(cadm.mean()) and summary["success_strict"] == pytest.approx(strict.mean())
        assert summary["return_mean"] == pytest.approx(ret.mean())
        mode = table[f"{start}__energy_lqr__mode"]
        assert mode.shape == (12,) and np.all(np.isin(mode, ["held", "held_off"]) == cadm)
        rows = out["by_gravity_torque"][start]["energy_lqr"]
        assert [r["lo"] for r in rows] == list(GRAVITY_TORQUE_EDGES[:-1]) and rows[-1]["hi"] is None
        assert sum(r["n"] for r in rows) == 12
        for r in rows:
            hi = np.inf if r["hi"] is None else r["hi"]
            inside = (table["gravity_torque"] >= r["lo"]) & (table["gravity_torque"] < hi)
            assert r["n"] == inside.sum()
            if r["n"]:
                bins_seen += 1
                assert r["success_cadm"] == pytest.approx(cadm[inside].mean())
                assert r["return_mean"] == pytest.approx(ret[inside].mean())
                assert r["modes"]["held"] == pytest.approx(np.mean(mode[inside] == "held"))
            else:
                assert r["success_cadm"] is None and r["return_mean"] is None
    assert bins_seen >= 4  # 12 instances of N(nominal, 30 %) fill more than one bin per start set


def test_the_excitation_is_chosen_and_recorded(tmp_path):
    """Same instances, energy pumping against Perlin torques for the first 30 steps: from
    hanging down, pumping leaves the swing-up less to do, so the reference's return is higher."""
    repo = SHIPPED_MODEL.parents[2]
    env = dict(os.environ, MUJOCO_GL="egl")
    out = {}
    for kind in ("pump", "perlin"):
        proc = subprocess.run(CLI + ["--model", "unused", "--instances", "8", "--controllers", "energy_lqr",
                                     "--starts", "down", "--workers", "1", "--excitation", kind, "--json",
                                     "--no-progress"], capture_output=True, text=True, env=env, cwd=repo, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        out[kind] = json.loads(proc.stdout)
        assert out[kind]["excitation"] == kind and out[kind]["config"]["excitation"] == kind
    assert out["pump"]["params"] == out["perlin"]["params"]
    pump, perlin = (out[k]["results"]["down"]["energy_lqr"]["return_mean"] for k in ("pump", "perlin"))
    assert pump > perlin, (pump, perlin)


def test_bad_arguments_give_one_error_line(tmp_path):
    repo = SHIPPED_MODEL.parents[2]
    env = dict(os.environ, MUJOCO_GL="egl")
    for args, needle in [
        (["--model", str(tmp_path / "missing"), "--instances", "2"], "checkpoint directory not found"),
        (["--model", str(tmp_path), "--instances", "0"], "--instances"),
        (["--model", str(tmp_path), "--instances", "ten"], "--instances must be an integer"),
        (["--model", str(tmp_path), "--controllers", "pid"], "--controllers"),
        (["--model", str(tmp_path), "--excitation", "chirp"], "--excitation must be one of pump, perlin"),
        (["--model", str(tmp_path), "--outcomes", str(tmp_path / "no" / "o.npz")], "--outcomes: cannot write"),
        (["--model", str(tmp_path), "--outcomes", str(tmp_path / "o.csv")], "--outcomes: output file must end in .npz"),
        (["--model", str(tmp_path), "--instances", "2"], "error:"),  # a folder that is no checkpoint
        (["--model", str(SHIPPED_MODEL), "--mpc", "sqp_iterations"], "NAME=VALUE"),
        (["--model", str(SHIPPED_MODEL), "--mpc", "sqp=2"], "unknown MPC setting"),
        (["--model", str(SHIPPED_MODEL), "--mpc", "sqp_iterations=0"], "at least 1"),
    ]:
        proc = subprocess.run(CLI + args, capture_output=True, text=True, env=env, cwd=repo, timeout=120)
        assert proc.returncode == 2, (args, proc.stderr)
        assert needle in proc.stderr and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_an_unknown_excitation_is_refused_not_replaced():
    """A typo must not quietly fall back to the Perlin torques."""
    from vcnode.evaluate.control import ControlEvalConfig, episode_excitation
    from vcnode.mpc.excitation import OpenLoopExcitation, excitation_actions

    torques = excitation_actions(0, 2)
    assert isinstance(episode_excitation(ControlEvalConfig(model="m", excitation="perlin"), torques), OpenLoopExcitation)
    with pytest.raises(ValueError, match="unknown excitation 'pmup'"):
        episode_excitation(ControlEvalConfig(model="m", excitation="pmup"), torques)
