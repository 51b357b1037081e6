"""``vcnode-app record --system cartpole``: a real short run (the shipped cart-pole model, the
MuJoCo cart-pole, a 100-step swing-up) writes a ``.rrd`` that reads back with the run's own values,
the cart-pole's entities and the explorer's cart-pole blueprint; a bad value is one ``error:``
line naming its option and nothing is written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from app.cli import cli
from vcnode.recording import layout as L

pytestmark = pytest.mark.cli
REPO = Path(__file__).resolve().parents[1]
CARTPOLE_MODEL = REPO / "assets" / "models" / "mujoco-cartpole-vcnodeti"
PARAMS = {"g": 11.0, "m_cart": 1.2, "m_pole": 0.08, "l": 0.6}


def _views(path: Path) -> set[tuple[str, str, str]]:
    """(class, name, origin) of every view in the file's blueprint."""
    reader = RrdReader(str(path))
    (blueprint,) = reader.blueprints()
    views = set()
    for chunk in reader.stream(store=blueprint).to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "ViewBlueprint:class_identifier" in names:
            get = lambda c: batch.column(names.index(f"ViewBlueprint:{c}")).to_pylist()[0][0]  # noqa: E731
            views.add((get("class_identifier"), get("display_name"), get("space_origin")))
    return views


def _series(store, path: str, timeline: str = L.STEP) -> np.ndarray:
    df = store.reader(index=timeline, contents=path).to_pandas()
    df = df[df[f"{path}:Scalars:scalars"].notna()]
    return np.array([v[0] for v in df[f"{path}:Scalars:scalars"]])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("record") / "cartpole.rrd"
    args = ["record", "--system", "cartpole", *[a for k, v in PARAMS.items() for a in (f"--{k.replace('_', '-')}", str(v))],
            "--seed", "3", "--samples", "2", "--mpc", "--mpc-steps", "100", "--out", str(out)]
    done = subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "MUJOCO_GL": "egl", "RERUN_ANALYTICS": "0"})
    assert done.returncode == 0, done.stderr
    assert f"wrote {out}" in done.stdout and "+ MPC swing-up" in done.stdout, done.stdout
    return out


def test_the_recording_holds_the_runs_values_and_the_cartpoles_entities(recorded: Path) -> None:
    from app.scenario import run_cartpole_identify
    from vcnode.models.predictor import Predictor
    from vcnode.systems.mujoco_cartpole import MujocoCartPoleSim

    store = RrdReader(str(recorded)).stream().collect()
    library = run_cartpole_identify(Predictor.load(CARTPOLE_MODEL), MujocoCartPoleSim(), PARAMS, seed=3, samples=2)
    np.testing.assert_allclose(_series(store, L.series(L.X, L.WINDOW_ROLE)), library.window_state[:, 0])
    np.testing.assert_allclose(_series(store, L.series(L.THETA, L.MEAN_ROLE)), library.pred_theta, atol=1e-6)
    assert len(_series(store, L.MPC_X, L.MPC_STEP)) == 101  # the 100-step swing-up's states
    assert len(_series(store, L.MPC_REFERENCE_X, L.MPC_STEP)) == 101  # beside the true-dynamics reference
    summary = store.summary()
    for path in (L.CARTPOLE_TRACK, f"{L.CARTPOLE_TRUE}/{L.POLE}", L.CARTPOLE_PREDICTED, L.MPC_CARTPOLE,
                 L.EIG_REFERENCE_UPRIGHT, L.MPC_SUMMARY, L.CAMERA_IMAGE):
        assert f"{path} " in summary, path
    images = store.reader(index=L.STEP, contents=L.CAMERA_IMAGE).to_pandas()
    assert len(images) == 61  # one MuJoCo camera image per true state
    params = store.reader(index=L.STEP, contents=L.IDENTIFY_PARAMS).to_pandas()
    for name, value in PARAMS.items():
        assert params[f"{L.IDENTIFY_PARAMS}:{name}"].iloc[0][0] == pytest.approx(value)


def test_the_recording_has_the_explorers_cartpole_blueprint(recorded: Path, tmp_path: Path) -> None:
    from app.recorder import open_cartpole_recording, open_session_recording

    explorer = open_cartpole_recording(tmp_path, "tab", {"model": str(CARTPOLE_MODEL)})
    pendulum = open_session_recording(tmp_path, "tab", {"model": "pendulum"})
    explorer.close()
    pendulum.close()
    ours = _views(recorded)
    assert ours == _views(explorer.path)
    assert ours != _views(pendulum.path)  # the comparison can tell the two families apart


BAD = [
    (["--m-pole", "-1"], "--m-pole"),
    (["--g", "nan"], "--g"),
    (["--l", "50"], "--l"),
    (["--m-cart", "0"], "--m-cart"),
    (["--m", "2"], "--m"),  # the pendulum's
    (["--excitation", "pump"], "--excitation"),
    (["--mpc", "--mpc-steps", "60"], "--mpc-steps"),
    (["--model", str(REPO / "assets" / "models" / "mujoco-pendulum-vcnodeti")], "--model"),
    (["--model", "{tmp}/nomodel"], "--model"),
    (["--solver", "leapfrog"], "--solver"),
]


@pytest.mark.parametrize(("args", "option"), BAD, ids=[o + " " + a[-1][-12:] for a, o in BAD])
def test_a_bad_value_is_one_line_naming_the_option_and_writes_nothing(tmp_path: Path, args, option) -> None:
    out = tmp_path / "r.rrd"
    argv = ["record", "--system", "cartpole", "--no-camera", *[a.format(tmp=tmp_path) for a in args], "--out", str(out)]
    done = CliRunner().invoke(cli, argv)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.exit_code == 2, (argv, done.stdout, done.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"error: {option}:"), done.stderr
    assert os.listdir(tmp_path) == []


def test_an_unknown_system_and_a_cartpole_option_on_the_pendulum_are_refused(tmp_path: Path) -> None:
    for argv, option in ((["--system", "moon"], "--system"), (["--m-cart", "2"], "--m-cart")):
        done = CliRunner().invoke(cli, ["record", *argv, "--out", str(tmp_path / "r.rrd")])
        assert done.exit_code == 2 and done.stderr.strip().startswith(f"error: {option}:"), done.stderr
    assert os.listdir(tmp_path) == []
