"""``vcnode-app evaluate control|identify --rrd FILE``: the recording holds the evaluated
episodes and windows, read back with RrdReader and checked against the command's JSON, against
the episodes' own arithmetic (return = -Σ cost, success rules on θ) and against a closed loop /
held-out windows recomputed here; ``rerun rrd verify`` accepts both files; bad paths fail in
one line before any work (subprocess CLI, the shipped checkpoints, a handful of instances)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from vcnode.recording import layout as L
from vcnode.recording.viewer import private_env, rerun_binary

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parents[1]
PENDULUM = REPO / "assets" / "models" / "mujoco-pendulum-vcnodeti"
SPIRAL = REPO / "assets" / "models" / "spiral-vcnodeti"
CONTROLLERS = ("vcnode", "ilqr", "energy_lqr")
STARTS = ("gym", "down")
SEED = 3


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "RERUN_ANALYTICS": "0"}
    return subprocess.run([sys.executable, "-m", "app.cli", "evaluate", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _json(proc: subprocess.CompletedProcess) -> dict:
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "RerunWarning" not in proc.stderr, proc.stderr[-3000:]
    return json.loads(proc.stdout)


def _store(path: Path):
    return RrdReader(path).stream().collect()


def _entities(store) -> set[str]:
    return {line.split()[0] for line in store.summary().splitlines() if line.startswith("/")}


def _series(store, path: str, timeline: str) -> tuple[np.ndarray, np.ndarray]:
    df = store.reader(index=timeline, contents=path).to_pandas()
    name = f"{path}:Scalars:scalars"
    df = df[df[name].notna()]
    return df[timeline].to_numpy().astype(np.int64), np.array([v[0] for v in df[name]], dtype=np.float64)


def _static(store) -> dict:
    """Every static value of the file: ``{"<entity>:<component>": first element}``."""
    row = store.reader(index=None).to_pandas().iloc[0]
    return {k: (v[0] if hasattr(v, "__len__") and not isinstance(v, str) and len(v) == 1 else v)
            for k, v in row.items()}


def _verify(path: Path, home: Path) -> None:
    done = subprocess.run([str(rerun_binary()), "rrd", "verify", str(path)], env=private_env(home),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "verified without error" in done.stdout + done.stderr


# -- control ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def control_run(tmp_path_factory):
    """All controllers and both start sets on 3 instances, the first 2 of each recorded."""
    path = tmp_path_factory.mktemp("control") / "control.rrd"
    out = _json(_cli("control", "--model", str(PENDULUM), "--instances", "3", "--seed", str(SEED), "--chunk", "3",
                     "--rrd", str(path), "--rrd-episodes", "2", "--json", "--no-progress"))
    return path, out


def test_control_recording_holds_the_capped_episodes_and_the_jsons_summary(control_run):
    path, out = control_run
    assert out["rrd"] == str(path) and out["config"]["rrd_episodes"] == 2
    store = _store(path)
    entities = _entities(store)
    static = _static(store)
    for start in STARTS:
        for controller in CONTROLLERS:
            for i in (0, 1):
                for quantity in L.EPISODE_QUANTITIES + ("outcome",):
                    assert L.eval_episode(controller, start, i, quantity) in entities
            assert L.eval_episode(controller, start, 2, "theta") not in entities  # the cap
            summary = L.eval_control_summary(controller, start)
            for key, value in out["results"][start][controller].items():
                assert static[f"{summary}:{key}"] == pytest.approx(value, abs=1e-12), (summary, key)
    assert static[f"{L.EVAL_CONTROL_CONFIG}:instances"] == 3 and static[f"{L.EVAL_CONTROL_CONFIG}:seed"] == SEED
    assert static[f"{L.EVAL_CONTROL_CONFIG}:controllers"] == ",".join(CONTROLLERS)
    text = static[f"{L.EVAL_CONTROL_INFO}:TextDocument:text"]
    assert "| gym | vcnode |" in text and '"rrd_episodes": 2' in text
    assert RrdReader(str(path)).blueprints(), "the evaluation layout is stored in the file"


def test_each_recorded_episode_is_consistent_and_is_the_real_closed_loop(control_run):
    from vcnode.data.randomize import sample_params
    from vcnode.mpc.pendulum.success import success_cadm, success_strict
    from vcnode.mpc.closed_loop import run_batch
    from vcnode.mpc.energy_lqr import EnergyLQRController
    from vcnode.mpc.excitation import EnergyPumpExcitation
    from vcnode.systems import get_system

    path, out = control_run
    store = _store(path)
    static = _static(store)
    system = get_system("pendulum")
    params = sample_params(system, 3, np.random.default_rng(SEED))
    for start in STARTS:
        for controller in CONTROLLERS:
            for i in (0, 1):
                steps, theta = _series(store, L.eval_episode(controller, start, i, "theta"), L.MPC_STEP)
                np.testing.assert_array_equal(steps, np.arange(201))
                _, theta_dot = _series(store, L.eval_episode(controller, start, i, "theta_dot"), L.MPC_STEP)
                steps, cost = _series(store, L.eval_episode(controller, start, i, "cost"), L.MPC_STEP)
                np.testing.assert_array_equal(steps, np.arange(200))
                _, torque = _series(store, L.eval_episode(controller, start, i, "torque"), L.MPC_STEP)
                assert np.all(np.abs(torque) <= 2.0 + 1e-9)
                outcome = L.eval_episode(controller, start, i, "outcome")
                assert static[f"{outcome}:instance"] == i
                assert static[f"{outcome}:return"] == pytest.approx(-cost.sum(), rel=1e-9)
                # Pendulum-v1's cost of the logged state and torque
                wrapped = np.arctan2(np.sin(theta), np.cos(theta))
                expected = wrapped[:-1] ** 2 + 0.1 * theta_dot[:-1] ** 2 + 0.001 * np.clip(torque, -2, 2) ** 2
                np.testing.assert_allclose(cost, expected, rtol=1e-5, atol=1e-6)
                assert bool(static[f"{outcome}:cadm"]) == bool(success_cadm(wrapped[None])[0])
                assert bool(static[f"{outcome}:strict"]) == bool(success_strict(wrapped[None], theta_dot[None])[0])
                assert [static[f"{outcome}:{k}"] for k in ("g", "m", "l")] == pytest.approx(params[i])
    # the energy+LQR episodes from hanging down, recomputed here, are the recorded ones
    state0 = system.initial_state(np.random.default_rng(SEED + 1), 3, "down")
    ep = run_batch(system, params[:2], state0[:2], EnergyLQRController(params[:2]), steps=200,
                   excitation=EnergyPumpExcitation(30), history=30)  # the evaluation's default
    for i in (0, 1):
        _, theta = _series(store, L.eval_episode("energy_lqr", "down", i, "theta"), L.MPC_STEP)
        np.testing.assert_allclose(theta, ep.state[i, :, 0], atol=1e-9)


def test_uncapped_recording_reproduces_the_jsons_rates_and_mean_return(tmp_path):
    path = tmp_path / "refs.rrd"
    out = _json(_cli("control", "--model", "unused", "--instances", "3", "--seed", "11", "--controllers", "energy_lqr",
                     "--workers", "1", "--rrd", str(path), "--json", "--no-progress", timeout=300))
    store = _store(path)
    static = _static(store)
    for start in STARTS:
        returns, cadm, strict = [], [], []
        for i in range(3):
            outcome = L.eval_episode("energy_lqr", start, i, "outcome")
            _, cost = _series(store, L.eval_episode("energy_lqr", start, i, "cost"), L.MPC_STEP)
            returns.append(-cost.sum())
            cadm.append(bool(static[f"{outcome}:cadm"]))
            strict.append(bool(static[f"{outcome}:strict"]))
        m = out["results"][start]["energy_lqr"]
        assert np.mean(returns) == pytest.approx(m["return_mean"], rel=1e-9)
        assert np.std(returns) == pytest.approx(m["return_std"], rel=1e-6, abs=1e-9)
        assert np.mean(cadm) == m["success_cadm"] and np.mean(strict) == m["success_strict"]
    _verify(path, tmp_path / "home")


def test_rerun_rrd_verify_accepts_the_control_recording(control_run, tmp_path):
    _verify(control_run[0], tmp_path / "home")


# -- identify --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def identify_run(tmp_path_factory):
    """4 held-out pendulum windows, all recorded (the default --rrd-windows is 4)."""
    path = tmp_path_factory.mktemp("identify") / "identify.rrd"
    out = _json(_cli("identify", "--model", str(PENDULUM), "--episodes", "4", "--seed", "5", "--baselines", "none",
                     "--no-latency", "--rrd", str(path), "--json", timeout=300))
    return path, out


def test_identify_recording_holds_the_rmse_table_and_the_windows(identify_run):
    from vcnode.evaluate.identify import heldout_windows
    from vcnode.models.checkpoint import load_checkpoint, normalizers_from_dict

    path, out = identify_run
    assert out["rrd"] == str(path)
    name = PENDULUM.name
    store = _store(path)
    static = _static(store)
    entities = _entities(store)
    assert static[f"{L.EVAL_IDENTIFY_RMSE}:{name}"] == pytest.approx(out["rmse"][name], abs=1e-12)
    assert static[f"{L.EVAL_IDENTIFY_RMSE}:hold"] == pytest.approx(out["rmse"]["hold"], abs=1e-12)
    model = L.eval_identify_model(name)
    for feature, value in out["models"][name]["rmse_per_feature"].items():
        assert static[f"{model}:rmse_{feature}"] == pytest.approx(value, abs=1e-12)
    np.testing.assert_allclose(np.asarray(static[f"{model}:rmse_per_step"]), out["models"][name]["rmse_per_step"])
    assert f"| {name} |" in static[f"{L.EVAL_IDENTIFY_INFO}:TextDocument:text"]
    assert RrdReader(str(path)).blueprints(), "the benchmark layout is stored in the file"
    assert L.eval_window_truth(4, "theta") not in entities
    # the truth is the benchmark's held-out windows; the predictions reproduce the JSON's RMSE
    loaded = load_checkpoint(PENDULUM)
    x, _, p, _ = heldout_windows(loaded, 4, 5)
    x_norm, _ = normalizers_from_dict(loaded.normalizer, 3, 1)
    preds = []
    for w in range(4):
        truth, pred = [], []
        for feature in out["features"]:
            steps, values = _series(store, L.eval_window_truth(w, feature), L.STEP)
            np.testing.assert_array_equal(steps, np.arange(61))
            truth.append(values)
            steps, values = _series(store, L.eval_window_prediction(w, feature, name), L.STEP)
            np.testing.assert_array_equal(steps, np.arange(31, 61))
            pred.append(values)
        np.testing.assert_allclose(np.stack(truth, axis=1), x[w], atol=1e-6)
        preds.append(np.stack(pred, axis=1))
        _, theta = _series(store, L.eval_window_truth(w, "theta"), L.STEP)
        np.testing.assert_allclose(np.cos(theta), x[w, :, 0], atol=1e-5)
        np.testing.assert_allclose(np.sin(theta), x[w, :, 1], atol=1e-5)
        _, theta_pred = _series(store, L.eval_window_prediction(w, "theta", name), L.STEP)
        assert abs(theta_pred[0] - theta[31]) < np.pi  # unwrapped next to the truth
        params = L.eval_window_params(w)
        assert [static[f"{params}:{k}"] for k in ("g", "m", "l")] == pytest.approx(p[w])
    sq = (x_norm.transform(np.stack(preds)) - x_norm.transform(x[:, 31:])) ** 2
    assert float(np.sqrt(sq.mean())) == pytest.approx(out["rmse"][name], rel=1e-5)


def test_identify_recording_of_a_spiral_keeps_only_the_asked_windows(tmp_path):
    path = tmp_path / "spiral.rrd"
    out = _json(_cli("identify", "--model", str(SPIRAL), "--episodes", "6", "--seed", "9", "--baselines", "none",
                     "--no-latency", "--rrd", str(path), "--rrd-windows", "2", "--json", timeout=300))
    assert out["features"] == ["x1", "x2"]
    entities = _entities(_store(path))
    assert {L.eval_window_truth(w, f) for w in (0, 1) for f in ("x1", "x2")} <= entities
    assert L.eval_window_truth(2, "x1") not in entities and L.eval_window_truth(0, "theta") not in entities
    assert L.eval_window_prediction(1, "x2", SPIRAL.name) in entities
    _verify(path, tmp_path / "home")


def test_rerun_rrd_verify_accepts_the_identify_recording(identify_run, tmp_path):
    _verify(identify_run[0], tmp_path / "home")


# -- bad paths -------------------------------------------------------------------------------
def _unwritable_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "readonly"
    folder.mkdir()
    folder.chmod(0o555)
    if os.access(folder, os.W_OK):  # root ignores the mode: sysfs refuses new files for everyone
        return Path("/sys")
    return folder


@pytest.mark.parametrize("command", ["control", "identify"])
def test_bad_rrd_paths_fail_in_one_line_before_any_work(tmp_path, command):
    existing = tmp_path / "keep.txt"
    existing.write_bytes(b"precious")
    (tmp_path / "dir.rrd").mkdir()
    # 100000 instances / episodes would take many minutes: a quick exit proves nothing ran
    size = ["--instances", "100000"] if command == "control" else ["--episodes", "100000"]
    for rrd, needle in [(str(existing), ".rrd file"), (str(tmp_path / "missing" / "e.rrd"), "does not exist"),
                        (str(tmp_path / "dir.rrd"), "is a folder"),
                        (str(_unwritable_folder(tmp_path) / "e.rrd"), "cannot write")]:
        t0 = time.perf_counter()
        proc = _cli(command, "--model", str(PENDULUM), *size, "--rrd", rrd, timeout=60)
        assert time.perf_counter() - t0 < 30
        assert proc.returncode == 2, (rrd, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: --rrd") and needle in lines[0], proc.stderr
        assert "Traceback" not in proc.stderr
    assert existing.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.glob("**/*.rrd")) == ["dir.rrd"]  # nothing written
