"""The swing-up's excitation steps K (1 … 30): ``run_mpc(excitation_steps=K)`` plans from step K with
the window it has (growing to 30), K = 30 is the protocol of before, a bad K is refused naming
``excitation_steps``; the page's plots, the Rerun recording, ``POST /api/mpc`` (a real server on
127.0.0.1: 422 naming the field) and a tab's control (viser's real websocket, ``tests/viser_wire.py``).

Real model (the shipped default, which reads any window length; ``-cnode``, which reads only
whole windows, for the refusal), the real MuJoCo simulator and the real latent MPC.
"""

from __future__ import annotations

import math
from pathlib import Path

import httpx
import numpy as np
import pytest

from app import views
from app.scenario import DEFAULT_EXCITATION_STEPS, run_mpc, swing_up_controller
from serve_process import get_json, stop_and_read_recording, wait_for
from viser_wire import ViserClient
from vcnode.models.posterior_width import growing_window_widths

pytestmark = pytest.mark.closed_loop

CNODE = Path(__file__).resolve().parents[1] / "assets" / "models" / "mujoco-pendulum-cnode"
STEPS = 60


@pytest.fixture(scope="module")
def sim():
    from vcnode.systems.mujoco_pendulum import MujocoPendulumSim

    return MujocoPendulumSim()


@pytest.fixture(scope="module")
def controller(shipped_predictor):
    return swing_up_controller(shipped_predictor)


@pytest.fixture(scope="module")
def runs(shipped_predictor, sim):
    """K = 1 (streamed) and K = 30 (the default, by omission) of the same pendulum and seed, each
    with a controller of its own (one that ran an episode before plans slightly differently: its
    QP solver starts warm)."""
    streamed: list = []
    early = run_mpc(shipped_predictor, sim, 10.0, 1.0, 1.0, seed=0, steps=STEPS,
                    controller=swing_up_controller(shipped_predictor), excitation_steps=1, on_progress=streamed.append)
    late = run_mpc(shipped_predictor, sim, 10.0, 1.0, 1.0, seed=0, steps=STEPS)
    return early, late, streamed


def test_the_default_is_the_module_constant_and_30() -> None:
    import inspect

    from app.limits import Controls
    from app.schemas import MPCRequest
    from app.session import ExplorerParams

    assert DEFAULT_EXCITATION_STEPS == 30
    assert inspect.signature(run_mpc).parameters["excitation_steps"].default == DEFAULT_EXCITATION_STEPS
    assert ExplorerParams().excitation_steps == Controls().excitation_steps == DEFAULT_EXCITATION_STEPS
    assert MPCRequest(g=10.0, m=1.0, l=1.0).excitation_steps == DEFAULT_EXCITATION_STEPS


def test_one_excitation_step_plans_from_step_one_with_a_growing_window(runs, shipped_predictor) -> None:
    early, late, streamed = runs
    assert early.excitation_steps == 1 and late.excitation_steps == 30
    # the MPC planned at every step from step 1 on (the plan and its solve time), none at step 0
    planned = np.flatnonzero(np.all(np.isfinite(early.plans_torque[:, :, 0]), axis=1))
    assert planned.tolist() == list(range(1, STEPS))
    assert np.all(np.isfinite(early.solve_times[1:])) and math.isnan(early.solve_times[0])
    assert np.all(np.isfinite(early.plans_theta[1:])) and np.all(np.isnan(early.plans_theta[0]))
    # the same first (pumping) step; then the controller's torques, not the pump's, before step 30
    assert early.torques[0, 0] == late.torques[0, 0]
    assert np.any(np.abs(early.torques[1:30, 0] - late.torques[1:30, 0]) > 0.1)
    # the window it identified from grows 1, 2, …, 30, then stays 30; its widths are those windows'
    assert early.posterior_window.tolist() == [min(t, 30) for t in range(STEPS)]
    width, window = growing_window_widths(shipped_predictor, early.obs, early.torques)
    np.testing.assert_array_equal(window, early.posterior_window)
    np.testing.assert_allclose(early.posterior_width[1:], width[1:], rtol=1e-4)
    assert math.isnan(early.posterior_width[0])
    # streamed: every step carries K and, from step 1 on, its plan
    assert {p.excitation_steps for p in streamed} == {1} and len(streamed) == STEPS
    assert streamed[0].plan_theta is None and all(p.plan_theta is not None for p in streamed[1:])
    np.testing.assert_array_equal(streamed[-1].posterior_window, early.posterior_window)


def test_thirty_excitation_steps_is_the_protocol_of_before(runs, shipped_predictor, sim) -> None:
    from app.scenario.closed_loop import SimSystem
    from vcnode.mpc.closed_loop import run_batch
    from vcnode.mpc.excitation import make_excitation

    _, late, _ = runs
    planned = np.flatnonzero(np.all(np.isfinite(late.plans_torque[:, :, 0]), axis=1))
    assert planned.tolist() == list(range(30, STEPS))
    assert late.posterior_window.tolist() == [min(t, 30) for t in range(STEPS)]
    # the library's closed loop with 30 pumping steps, run beside it: the same torques
    sim.set_params(10.0, 1.0, 1.0)
    system = SimSystem(sim, np.array([np.pi, 0.0]))
    ep = run_batch(system, np.array([[10.0, 1.0, 1.0]]), np.array([[np.pi, 0.0]]),
                   swing_up_controller(shipped_predictor), steps=STEPS,
                   excitation=make_excitation("pump", 1, 0, 30))
    np.testing.assert_allclose(late.torques, ep.u[0], atol=1e-9)
    np.testing.assert_allclose(late.costs, ep.cost[0], atol=1e-9)


@pytest.mark.parametrize(("bad", "words"), [(0, "within 1–30"), (31, "within 1–30"), (-2, "within 1–30"),
                                            (2.5, "whole number"), (True, "whole number"), ("5", "whole number")])
def test_a_bad_k_is_refused_before_anything_runs(shipped_predictor, sim, controller, bad, words) -> None:
    calls: list = []
    with pytest.raises(ValueError, match="excitation_steps") as err:
        run_mpc(shipped_predictor, sim, 10.0, 1.0, 1.0, steps=40, controller=controller, excitation_steps=bad,
                on_progress=calls.append)
    assert words in str(err.value) and calls == []


def test_a_model_that_reads_only_whole_windows_needs_thirty(sim) -> None:
    from vcnode.models.predictor import Predictor
    from vcnode.mpc.closed_loop import needed_prefix

    cnode = Predictor.load(CNODE)
    ctrl = swing_up_controller(cnode)
    assert needed_prefix(ctrl, 30) == 30
    for k in (1, 29):
        with pytest.raises(ValueError, match=rf"excitation_steps: {k} is too short .* at least 30 steps"):
            run_mpc(cnode, sim, 10.0, 1.0, 1.0, steps=40, controller=ctrl, excitation_steps=k)
    assert run_mpc(cnode, sim, 10.0, 1.0, 1.0, steps=32, controller=ctrl, excitation_steps=30).excitation_steps == 30


def test_the_plots_shade_k_excitation_steps(runs) -> None:
    early, late, _ = runs

    def excitation_times(r, k: int) -> np.ndarray:
        data, series = views.mpc_plot(views.mpc_progress(r, k), 24)[:2]
        first = next(i for i, s in enumerate(series) if s.get("label") == "excitation")
        cols = range(first, first + 3)  # the excitation's pieces (app.views.lines.PIECES), cut where θ wraps
        assert all(series[i]["stroke"] == series[first]["stroke"] for i in cols)
        return np.concatenate([np.asarray(data[0])[np.isfinite(np.asarray(data[i], dtype=float))] for i in cols])

    assert excitation_times(early, 20).max() == pytest.approx(early.dt)  # the first step only
    assert excitation_times(late, 40).max() == pytest.approx(30 * late.dt)
    # the counter says MPC from step K on
    assert "· MPC ·" in views.mpc_markdown(views.mpc_progress(early, 2))
    assert "· excitation ·" in views.mpc_markdown(views.mpc_progress(late, 2))


def test_the_recording_plans_from_step_k(runs, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from vcnode.recording import layout as L
    from vcnode.recording import log as rlog
    from vcnode.recording.session import close_recording, open_recording

    early, _, _ = runs
    path = tmp_path / "k1.rrd"
    rec = open_recording(path, "vcnode-test", {"g": 10.0, "m": 1.0, "l": 1.0}, timeline=L.MPC_STEP)
    rlog.log_mpc_run(rec, early, m0=100)
    close_recording(rec)
    store = RrdReader(str(path)).stream().collect()
    df = store.reader(index=L.MPC_STEP, contents=L.MPC_PLAN_THETA).to_pandas()
    column = next(c for c in df.columns if c.startswith(L.MPC_PLAN_THETA))
    assert sorted(df[df[column].notna()][L.MPC_STEP].astype(int).tolist()) == list(range(101, 100 + STEPS))
    df = store.reader(index=L.MPC_STEP, contents=L.MPC_POSTERIOR_WINDOW).to_pandas()
    column = f"{L.MPC_POSTERIOR_WINDOW}:Scalars:scalars"
    assert [int(v[0]) for v in df[df[column].notna()][column]] == [min(t, 30) for t in range(STEPS)]
    df = store.reader(index=L.MPC_STEP, contents=L.MPC_SUMMARY).to_pandas()
    column = next(c for c in df.columns if c.endswith("excitation_steps"))
    assert [int(np.ravel(v)[0]) for v in df[df[column].notna()][column]] == [1]
    assert "excitation pump for 1 step\n" in rlog.mpc_outcome_markdown(
        False, 1.0, "rule", excitation="pump", g=10.0, m=1.0, l=1.0, excitation_steps=1)


# -- a real server ------------------------------------------------------------------------------
BODY = {"g": 10.0, "m": 1.0, "l": 1.0, "seed": 0, "steps": 40}
LABEL = "excitation steps K"


@pytest.fixture(scope="module")
def server(start_explorer):
    return start_explorer()


def _mpc(url: str, **body):
    return httpx.post(f"{url}/api/mpc", json={**BODY, **body}, timeout=120)


@pytest.mark.server
def test_the_api_takes_excitation_steps(server) -> None:
    r = _mpc(server.url, excitation_steps=1)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["excitation_steps"] == 1
    assert all(v is None for v in body["plans_torque"][0]) and all(v is not None for v in body["plans_torque"][1])
    assert body["solve_time_ms"][0] is None and all(v is not None for v in body["solve_time_ms"][1:])
    assert body["posterior_window"] == [min(t, 30) for t in range(40)]
    default = _mpc(server.url).json()
    assert default["excitation_steps"] == DEFAULT_EXCITATION_STEPS
    assert all(all(v is None for v in row) for row in default["plans_torque"][:30])
    assert body["torques"] != default["torques"]


@pytest.mark.server
@pytest.mark.parametrize(("value", "words"), [(0, "greater than or equal to 1"), (31, "less than or equal to 30"),
                                              (2.5, "valid integer"), ("5", "valid integer"), (True, "valid integer")])
def test_a_bad_excitation_steps_is_a_clear_422(server, value, words) -> None:
    r = _mpc(server.url, excitation_steps=value)
    assert r.status_code == 422, r.text
    message = r.json()["message"]
    assert message.startswith("excitation_steps: ") and words in message and "Traceback" not in r.text


def _tab(url: str) -> dict:
    sessions = get_json(f"{url}/api/sessions")
    assert len(sessions) <= 1, sessions
    return sessions[0] if sessions else {"identify_count": 0, "busy": True}


@pytest.mark.server
def test_the_tab_control_sets_k_refuses_streams_and_records(server) -> None:
    from app.mpc_stream import EXCITATION_STEPS_NOTE

    url = server.url
    client = ViserClient(server.viser_port)
    try:
        wait_for("the first identification", lambda: _tab(url)["identify_count"] >= 1 and not _tab(url)["busy"],
                 timeout=90)
        assert _tab(url)["params"]["excitation_steps"] == DEFAULT_EXCITATION_STEPS
        assert client.wait_uuid(LABEL) and client.markdown_containing(EXCITATION_STEPS_NOTE)
        count = _tab(url)["identify_count"]
        client.set_value(LABEL, 1)
        wait_for("K = 1", lambda: _tab(url)["params"]["excitation_steps"] == 1, timeout=20)
        client.set_value(LABEL, 31)  # out of range: refused with the field's name, K kept
        assert wait_for("the refusal", lambda: client.markdown_containing(
            "excitation_steps: Input should be less than or equal to 30"), timeout=20)
        tab = _tab(url)
        assert tab["params"]["excitation_steps"] == 1 and tab["identify_count"] == count  # nothing re-identified

        client.set_value("Run MPC (swing-up)", True)
        assert wait_for("the start line", lambda: client.markdown_containing("K = 1"), timeout=30)
        done = wait_for("the swing-up", lambda: (lambda t: t if t.get("mpc_count", 0) >= 1 else None)(_tab(url)),
                        timeout=120)
        mpc = done["mpc"]
        assert mpc["excitation_steps"] == 1 and mpc["steps"] == 200
        assert mpc["posterior_window"] == [min(t, 30) for t in range(200)]
        assert mpc["reference"]["excitation_steps"] == 1  # the true-dynamics reference after the same K steps
        client.set_value(LABEL, 30)  # the finished swing-up no longer matches the controls: stale, labelled
        assert wait_for("stale", lambda: client.markdown_containing("ran with g = 10.0 m/s², m = 1.00 kg, l = 1.00 m, "
                                                                     "seed 0, pump, K = 1"), timeout=20)
    finally:
        client.close()

    # the tab's recording: plans from step 1 of the swing-up on (the server flushes it on SIGTERM)
    from vcnode.recording import layout as L

    store = stop_and_read_recording(server.proc, server.recordings)
    df = store.reader(index=L.MPC_STEP, contents=L.MPC_PLAN_THETA).to_pandas()
    column = next(c for c in df.columns if c.startswith(L.MPC_PLAN_THETA))
    steps = sorted(df[df[column].notna()][L.MPC_STEP].astype(int).tolist())
    assert len(steps) == 199 and steps == list(range(steps[0], steps[0] + 199))
    df = store.reader(index=L.MPC_STEP, contents=L.MPC_SUMMARY).to_pandas()
    m0 = int(df[L.MPC_STEP].astype(int).min())
    assert steps[0] == m0 + 1
