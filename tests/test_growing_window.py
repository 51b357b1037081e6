"""The learned MPC acts from the first steps with a window that grows (issue 40, item 2): the
closed loop hands it 1, 2, ... 30 observed steps, a model that reads only whole windows is
refused a shorter prefix, and ``evaluate control --excitation-steps K`` /
``--references-from-start`` run that protocol (real simulator, solver and shipped models)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import SHIPPED_MODEL
from vcnode.evaluate.control import ControlEvalConfig, evaluate_control
from vcnode.models.predictor import Predictor
from vcnode.mpc.closed_loop import needed_prefix, run_batch
from vcnode.mpc.energy_lqr import EnergyLQRController
from vcnode.mpc.excitation import make_excitation
from vcnode.mpc.tasks import latent_mpc
from vcnode.systems.pendulum import Pendulum

ANYK = SHIPPED_MODEL.parent / "mujoco-pendulum-vcnodeti-anyk"
CNODE = SHIPPED_MODEL.parent / "mujoco-pendulum-cnode"
CLI = [sys.executable, "-m", "app.cli", "evaluate", "control"]


class WindowLengths:
    """Passes a controller through and keeps the window length of every call."""

    def __init__(self, controller) -> None:
        self.controller, self.lengths = controller, []
        self.name, self.min_history = controller.name, controller.min_history

    def reset(self, n=None):
        self.controller.reset(n)

    def act_batch(self, obs_history, u_history, obs):
        self.lengths.append(obs_history.shape[1])
        return self.controller.act_batch(obs_history, u_history, obs)


@pytest.mark.closed_loop
def test_the_learned_mpc_plans_from_step_one_with_a_growing_window():
    system = Pendulum()
    rng = np.random.default_rng(5)
    params = np.array([[9.0, 1.1, 0.9], [11.5, 0.8, 1.2]])
    state0 = system.initial_state(rng, 2, "gym")
    mpc = latent_mpc(Predictor.load(ANYK), settings={"embedding_shift": 0.0})
    assert mpc.min_history == 1 and needed_prefix(mpc, 30) == 1
    probe = WindowLengths(mpc)
    ep = run_batch(system, params, state0, probe, steps=40, excitation=make_excitation("pump", 2, 0, 1), history=30)
    assert probe.lengths == list(range(1, 31)) + [30] * 9
    assert ep.excitation_steps == 1
    # it planned: the applied torques after step 0 are not the pump's ±2 bang-bang
    assert np.all(np.isfinite(ep.u)) and np.any(np.abs(ep.u[:, 1:30]) < 1.9)
    assert not ep.used_safe_action[:, 1:].all()


@pytest.mark.closed_loop
def test_a_model_that_reads_only_whole_windows_needs_the_whole_prefix():
    model = Predictor.load(CNODE)
    assert model.min_context == 30
    mpc = latent_mpc(model, settings={"embedding_shift": 0.0})
    assert mpc.min_history == 30
    with pytest.raises(ValueError, match="identifies from 30 steps"):
        run_batch(Pendulum(), np.array([[10.0, 1.0, 1.0]]), np.zeros((1, 2)), mpc, steps=5,
                  excitation=make_excitation("pump", 1, 0, 5), history=30)
    # a reference needs none
    assert needed_prefix(EnergyLQRController(np.array([[10.0, 1.0, 1.0]])), 30) == 0


@pytest.mark.closed_loop
def test_references_from_start_skip_the_excitation():
    base = dict(model=str(SHIPPED_MODEL), instances=3, seed=12, controllers=("energy_lqr",), starts=("down",),
                workers=1, chunk=3, progress=False, latency_steps=0)
    after = evaluate_control(ControlEvalConfig(**base))
    first = evaluate_control(ControlEvalConfig(**base, references_from_start=True))
    assert first["references_from_start"] and not after["references_from_start"]
    r_after = after["results"]["down"]["energy_lqr"]["return_mean"]
    r_first = first["results"]["down"]["energy_lqr"]["return_mean"]
    # 30 steps of bang-bang pumping cost torque and time that the reference's own swing-up does not
    assert r_first != pytest.approx(r_after, abs=1.0)


@pytest.mark.cli
@pytest.mark.parametrize("steps, model, needle", [
    ("31", SHIPPED_MODEL, "error: --excitation-steps must be at most 30"),
    ("-1", SHIPPED_MODEL, "error: --excitation-steps must be at least 0"),
    ("0", SHIPPED_MODEL, "error: --excitation-steps: excitation_steps 0 is too short"),
    ("5", CNODE, "error: --excitation-steps: excitation_steps 5 is too short"),
])
def test_a_bad_prefix_is_one_error_line(steps, model, needle):
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.run(CLI + ["--model", str(model), "--instances", "2", "--excitation-steps", steps,
                                 "--controllers", "vcnode", "--mpc", "embedding_shift=0", "--no-progress"],
                          capture_output=True, text=True, env=env, cwd=SHIPPED_MODEL.parents[2], timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(needle), proc.stderr


@pytest.mark.cli
def test_evaluate_control_with_a_short_prefix_reports_it(tmp_path):
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.run(CLI + ["--model", str(ANYK), "--instances", "2", "--seed", "4", "--excitation-steps", "1",
                                 "--references-from-start", "--controllers", "vcnode,energy_lqr", "--starts", "gym",
                                 "--mpc", "embedding_shift=0", "--json", "--no-progress", "--chunk", "2",
                                 "--workers", "1"],
                          capture_output=True, text=True, env=env, cwd=SHIPPED_MODEL.parents[2], timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["excitation_steps"] == 1 and out["references_from_start"] is True
    assert out["config"]["excitation_steps"] == 1
    assert set(out["results"]["gym"]) == {"vcnode", "energy_lqr"}


def test_the_swing_ups_gravity_estimate_follows_a_growing_window_then_is_kept(shipped_predictor):
    """The pump cap and the heavy-pendulum shift use the identified gravity acceleration; from a
    one-step window that is the model's prior, so it is re-estimated until the window is whole."""
    from vcnode.mpc.pendulum.task import PendulumSwingUp

    system = Pendulum()
    params = np.array([[14.0, 0.9, 0.8]])  # far from the nominal g = 10, l = 1
    state0 = np.array([[np.pi, 0.0]])
    u = np.clip(np.sin(np.arange(30) * 0.7)[None, :, None] * 2.0, -2, 2)
    x = np.empty((1, 31, 3))
    s = state0.copy()
    x[:, 0] = system.observe(s)
    for t in range(30):  # a window the model can read: forced by a known torque
        s = system.step(s, u[:, t], params)
        x[:, t + 1] = system.observe(s)
    shaping = PendulumSwingUp(embedding_shift=0.0).shaping(shipped_predictor)
    shaping.reset(1)
    accel = []
    for k in (1, 30):
        ident = shipped_predictor.identify(x[:, 30 - k:30], u[:, 30 - k:])
        shaping.window(k, 30)
        shaping.identified(ident.A_d, ident.B_d, ident.o_d)
        accel.append(float(shaping.accel[0]))
    # the one-step window's estimate was replaced by the whole window's
    assert accel[1] != pytest.approx(accel[0], rel=0.05)
    truth = 3 * 14.0 / (2 * 0.8)
    assert abs(accel[1] - truth) < abs(accel[0] - truth)
    # a whole window's estimate is kept for the episode
    ident = shipped_predictor.identify(x[:, 10:20], u[:, 10:20])
    shaping.window(30, 30)
    shaping.identified(ident.A_d, ident.B_d, ident.o_d)
    assert float(shaping.accel[0]) == accel[1]
