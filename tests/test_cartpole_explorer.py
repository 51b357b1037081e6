"""The cart-pole in the explorer: its scenarios against the true equations, its recording, its API
on a real ``vcnode-app serve`` (127.0.0.1), and a tab that switches to the cart-pole and back over
viser's real websocket (``tests/viser_wire.py``).

The shipped cart-pole model is a first checkpoint: nothing here asserts that its swing-up
succeeds; the outcome is checked against the success rules applied to the returned states.
"""

from __future__ import annotations

import json
import math
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from app.scenario import (
    CARTPOLE_NOMINAL,
    cartpole_excitation,
    pole_frequency,
    run_cartpole_identify,
    run_cartpole_mpc,
    run_cartpole_reference,
)
from app.views import cartpole_geometry as G
from serve_process import get_json, wait_for
from vcnode.mpc.cartpole.success import score_episodes
from vcnode.mpc.cartpole.task import swingup_cost
from vcnode.systems.cartpole import CartPole

CARTPOLE_MODEL = Path(__file__).resolve().parents[1] / "assets" / "models" / "mujoco-cartpole-vcnodeti"
pytestmark = pytest.mark.server  # the file's slowest parts start the explorer
HEAVY = {"g": 12.0, "m_cart": 0.8, "m_pole": 0.12, "l": 0.6}


@pytest.fixture(scope="module")
def predictor():
    from vcnode.models.predictor import Predictor

    return Predictor.load(CARTPOLE_MODEL)


@pytest.fixture(scope="module")
def sim():
    from vcnode.systems.mujoco_cartpole import MujocoCartPoleSim

    return MujocoCartPoleSim(mode="compatible")


def replay(params: dict[str, float], seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The seeded identification experiment on the numpy equations: states (61, 4), forces (60,)."""
    start, a_window, a_future, feedback = cartpole_excitation(seed)
    p = np.array([[params[k] for k in ("g", "m_cart", "m_pole", "l")]])
    state, states, forces = start[None], [start], []
    for a in np.concatenate([a_window, a_future]):
        force = feedback(state, a[None])
        state = CartPole().step(state, force, p)
        states.append(state[0])
        forces.append(force[0, 0])
    return np.array(states), np.array(forces)


# -- the scenarios -----------------------------------------------------------------------------
def test_the_drawn_cart_pole_is_the_simulators(sim) -> None:
    """The scene's geometry (app.views.cartpole_geometry) puts hinge and tip where MuJoCo does."""
    for x, theta, half in ((0.0, 0.0, 0.5), (1.3, 2.0, 0.3), (-2.0, -0.7, 0.8)):
        sim.set_params(9.8, 1.0, 0.1, half)
        sim.reset(np.array([x, 0.0, theta, 0.0]))
        pose = sim.pose()
        np.testing.assert_allclose(G.pivots([x])[0], pose.pivot, atol=1e-9)
        np.testing.assert_allclose(G.pole_tips([x], [theta], half)[0], pose.tip, atol=1e-9)
        np.testing.assert_allclose(G.cart_position(x), pose.cart, atol=1e-9)
        np.testing.assert_allclose(G.pole_wxyz(theta), pose.quat, atol=1e-9)


def test_identify_replays_the_equations_and_is_seeded(predictor, sim) -> None:
    r = run_cartpole_identify(predictor, sim, HEAVY, seed=3, samples=4)
    states, forces = replay(HEAVY, 3)
    np.testing.assert_allclose(r.window_state[:, 0], states[:30, 0], atol=1e-9)
    np.testing.assert_allclose(np.cos(r.window_state[:, 2]), np.cos(states[:30, 2]), atol=1e-9)
    np.testing.assert_allclose(r.truth_state[:, 0], states[31:, 0], atol=1e-9)
    np.testing.assert_allclose(r.window_u[:, 0], forces[:30], atol=1e-9)
    np.testing.assert_allclose(r.u_future[:, 0], forces[30:], atol=1e-9)
    assert r.pred_mean.shape == (30, 5) and r.pred_samples.shape == (4, 30, 5)
    assert r.eigenvalue_samples.shape == (4, len(r.eigenvalues))
    assert r.pole_frequency == pytest.approx(math.sqrt(12.0 / (0.6 * (4 / 3 - 0.12 / 0.92))))
    assert np.isfinite(r.rmse_x) and np.isfinite(r.rmse_theta)
    again = run_cartpole_identify(predictor, sim, HEAVY, seed=3, samples=4)
    np.testing.assert_array_equal(again.pred_mean, r.pred_mean)
    nominal = run_cartpole_identify(predictor, sim, CARTPOLE_NOMINAL, seed=3, samples=0)
    assert not np.allclose(nominal.window_state, r.window_state)  # other physics, same seeded draws
    assert nominal.pred_samples.shape == (0, 30, 5)
    assert nominal.in_distribution == {k: True for k in CARTPOLE_NOMINAL}
    far = run_cartpole_identify(predictor, sim, {**CARTPOLE_NOMINAL, "m_pole": 0.19}, seed=3, samples=0)
    assert far.in_distribution == {"g": True, "m_cart": True, "m_pole": False, "l": True}


def test_swing_up_and_its_reference_share_the_episode_and_the_rules(predictor, sim, tmp_path: Path) -> None:
    """130 steps: the learned MPC and the energy + LQR reference start alike (the same 30
    excitation steps), costs and success follow the task's rules on the returned states, and
    the run goes into a cart-pole recording with the layout's paths."""
    seen: list[int] = []
    m = run_cartpole_mpc(predictor, sim, CARTPOLE_NOMINAL, seed=2, steps=130, on_progress=lambda p: seen.append(p.k))
    ref = run_cartpole_reference(None, CARTPOLE_NOMINAL, seed=2, steps=130)
    assert seen == list(range(1, 131))
    assert m.states.shape == (131, 4) and m.forces.shape == (130, 1) and m.plans_x.shape == (130, m.horizon + 1)
    np.testing.assert_allclose(m.forces[:30], ref.forces[:30], atol=1e-9)  # same start, same excitation
    assert np.all(np.isnan(m.solve_times[:30])) and np.all(np.isfinite(m.solve_times[30:]))
    assert np.all(np.isfinite(m.plans_theta[30:])) and m.plan_dt == pytest.approx(0.04)
    np.testing.assert_allclose(m.costs, swingup_cost(m.states[:-1], m.forces), rtol=1e-12)
    score = score_episodes(m.states[None], m.forces[None])
    assert m.success == bool(score.swingup[0]) and m.inside_track == bool(score.inside[0])
    assert ref.controller == "energy_lqr" and ref.states.shape == (131, 4)
    with pytest.raises(ValueError, match="at least 100 steps"):
        run_cartpole_mpc(predictor, sim, CARTPOLE_NOMINAL, steps=60)
    with pytest.raises(ValueError, match="unknown reference"):
        run_cartpole_reference(None, CARTPOLE_NOMINAL, controller="pid")

    from rerun.chunk import RrdReader

    from app.recorder import open_cartpole_recording

    m.reference = ref
    ident = run_cartpole_identify(predictor, sim, CARTPOLE_NOMINAL, seed=2, samples=2)
    rec = open_cartpole_recording(tmp_path, "tab9", {"model": str(CARTPOLE_MODEL)})
    assert rec.log_identify(ident) == 0 and rec.log_mpc(m) == 0
    rec.close()
    store = RrdReader(str(rec.path)).stream().collect()
    x = store.reader(index="step", contents="/plots/x/window").to_pandas()
    assert len(x) == 30
    mpc = store.reader(index="mpc_step", contents="/plots/mpc/x").to_pandas()
    assert len(mpc) == 131
    summary = store.summary()
    for path in ("/world/cartpole/true/pole", "/plots/mpc/reference/x", "/mpc/summary", "/eigenvalues/reference_upright"):
        assert path in summary, path


# -- the server: API and a tab over the websocket -------------------------------------------------

@pytest.fixture(scope="module")
def server(start_explorer):
    return start_explorer()


def post(url: str, body: dict) -> tuple[int, dict]:
    request = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=120) as r:
            return r.status, json.load(r)
    except urllib.error.HTTPError as exc:
        return exc.code, json.load(exc)


def test_api_identifies_and_swings_up_the_cart_pole(server) -> None:
    url = server.url
    systems = {s["name"]: s for s in get_json(f"{url}/api/systems")}
    assert systems["cartpole"]["params"]["l"]["trained"] == [0.2, 0.8]
    assert systems["pendulum"]["loaded"]
    status, body = post(f"{url}/api/cartpole/identify", {**HEAVY, "seed": 3, "samples": 4})
    assert status == 200, body
    states, forces = replay(HEAVY, 3)
    np.testing.assert_allclose(body["window"]["x"], states[:30, 0], atol=1e-9)
    np.testing.assert_allclose(body["truth"]["x"], states[31:, 0], atol=1e-9)
    np.testing.assert_allclose(body["prediction"]["u"], forces[30:], atol=1e-9)
    assert np.array(body["prediction"]["samples"]).shape == (4, 30, 5)
    assert body["eigenvalues"]["pole_frequency_rad_s"] == pytest.approx(pole_frequency(**HEAVY))
    assert get_json(f"{url}/api/model?system=cartpole")["system"] == "mujoco-cartpole"
    assert {s["name"]: s for s in get_json(f"{url}/api/systems")}["cartpole"]["loaded"]

    status, mpc = post(f"{url}/api/cartpole/mpc", {**CARTPOLE_NOMINAL, "seed": 1, "steps": 130})
    assert status == 200, mpc
    s, f = np.array(mpc["states"]), np.array(mpc["forces"])
    assert s.shape == (131, 4) and len(mpc["plans_theta"]) == 130
    assert mpc["success"] == bool(score_episodes(s[None], f[:, None][None]).swingup[0])
    ref = mpc["reference"]
    assert ref["controller"] == "energy_lqr" and np.allclose(ref["forces"][:30], f[:30], atol=1e-9)


@pytest.mark.parametrize(("path", "body", "words"), [
    ("/api/cartpole/identify", {**CARTPOLE_NOMINAL, "m_pole": 0.5}, "m_pole: Input should be less than or equal to 0.2"),
    ("/api/cartpole/identify", {**CARTPOLE_NOMINAL, "l": float("nan")}, "l:"),
    ("/api/cartpole/identify", {"g": 9.8, "m": 1.0, "l": 0.5}, "m_cart: Field required"),
    ("/api/cartpole/mpc", {**CARTPOLE_NOMINAL, "steps": 50}, "steps: Input should be greater than or equal to 130"),
    ("/api/cartpole/mpc", {**CARTPOLE_NOMINAL, "reference": "pid"}, "reference:"),
])
def test_api_refuses_bad_cart_pole_input(server, path: str, body: dict, words: str) -> None:
    status, answer = post(server.url + path, body)  # json.dumps writes NaN as JSON's NaN extension
    assert status == 422 and words in answer["message"], answer


def test_an_unknown_system_is_refused(server) -> None:
    try:
        urllib.request.urlopen(f"{server.url}/api/model?system=moon", timeout=10)
        raise AssertionError("an unknown system was accepted")
    except urllib.error.HTTPError as exc:
        assert exc.code == 422 and "system: Input should be 'pendulum' or 'cartpole'" in json.load(exc)["message"]


def _tab(url: str) -> dict:
    """The one tab's snapshot (before the tab connects: nothing identified yet)."""
    sessions = get_json(f"{url}/api/sessions")
    assert len(sessions) <= 1, sessions
    return sessions[0] if sessions else {"identify_count": 0, "system": None}


def test_a_tab_switches_to_the_cart_pole_and_back(server) -> None:
    from viser_wire import ViserClient

    url = server.url
    client = ViserClient(server.viser_port)
    try:
        wait_for("the pendulum's first identification", lambda: _tab(url)["identify_count"] >= 1, timeout=60)
        first = _tab(url)
        assert first["system"] == "pendulum" and "cartpole" not in first
        torque = client.plots("N·m")  # the pendulum's torque strips
        assert torque and client.plots("x (m)") == []

        # a value that names no system: refused, nothing changes
        client.set_value("system", "moon")
        wait_for("the refusal", lambda: client.markdown_containing("unknown system 'moon'"), timeout=20)
        assert _tab(url)["system"] == "pendulum" and "cartpole" not in _tab(url)

        # the cart-pole: its plots drawn, the pendulum's hidden
        client.set_value("system", "cart-pole")
        wait_for("the cart-pole's identification drawn",
                 lambda: (_tab(url).get("cartpole") or {}).get("view", {}).get("cartpole_plots_drawn"), timeout=60)
        tab = _tab(url)
        assert tab["system"] == "cartpole" and tab["cartpole"]["view"]["cartpole_plots_drawn"]
        assert tab["cartpole"]["identify"]["g"] == pytest.approx(9.8)
        x_plots = client.plots("x (m)", visible=True)
        assert len(x_plots) == 2 and client.plots("N·m", visible=True) == []  # identification's and swing-up's x
        before = {u: client.plot_data(u) for u in x_plots}
        eig_before = tab["cartpole"]["identify"]["eigenvalues"]

        # a slider: a new identification, drawn
        client.set_value("gravity g (m/s²)", 11.0)
        wait_for("the identification for g = 11 drawn", lambda: (lambda c: c["view"].get("identify_shown_g") == 11.0
                                                                 and not c["busy"])(_tab(url)["cartpole"]), timeout=60)
        moved = _tab(url)["cartpole"]
        assert moved["params"]["g"] == pytest.approx(11.0) and moved["identify"]["eigenvalues"] != eig_before
        wait_for("the x plot redrawn", lambda: any(client.plot_data(u) > before[u] for u in x_plots), timeout=20)

        # out of range: refused, the session keeps its value, nothing is recomputed
        count = moved["identify_count"]
        client.set_value("pole mass m_pole (kg)", 0.9)
        wait_for("the refusal", lambda: client.markdown_containing("m_pole: Input should be less than or equal to 0.2"),
                 timeout=20)
        time.sleep(0.5)
        after = _tab(url)["cartpole"]
        assert after["params"]["m_pole"] == pytest.approx(0.1) and after["identify_count"] == count

        # the swing-up streams step by step, the reference beside it
        client.set_value("Run MPC (cart-pole swing-up)", True)
        wait_for("a streamed MPC step", lambda: (_tab(url)["cartpole"]["view"].get("mpc_stream_step") or 0) > 31,
                 timeout=60, interval=0.1)
        view = _tab(url)["cartpole"]["view"]
        assert view["mpc_reference_shown"] and _tab(url)["cartpole"]["mpc_count"] == 0  # still running

        # back to the pendulum: its plots again, the cart-pole's swing-up stopped
        client.set_value("system", "pendulum")
        wait_for("the pendulum", lambda: _tab(url)["system"] == "pendulum", timeout=20)
        wait_for("the cart-pole idle", lambda: not _tab(url)["cartpole"]["busy"], timeout=30)
        assert _tab(url)["cartpole"]["mpc_count"] == 0
        wait_for("the pendulum's plots shown", lambda: client.plots("N·m", visible=True) and
                 not client.plots("x (m)", visible=True), timeout=20)
        client.set_value("g (m/s²)", 10.5)
        wait_for("the pendulum's identification for g = 10.5",
                 lambda: abs(_tab(url).get("identify", {}).get("g", 0) - 10.5) < 1e-9, timeout=60)
        assert _tab(url)["cartpole"]["params"]["g"] == pytest.approx(11.0)  # the cart-pole kept its state
    finally:
        client.close()

    # the tab's recordings: the pendulum's and the cart-pole's, complete once the tab closed
    wait_for("the tab closed", lambda: get_json(f"{url}/api/sessions") == [], timeout=30)
    files = wait_for("recordings complete", lambda: (lambda rows: rows if rows and not any(r["active"] for r in rows)
                                                      else None)(get_json(f"{url}/api/recordings")["recordings"]))
    names = sorted(r["name"] for r in files)
    assert len(names) == 2 and sum(n.endswith("-cartpole.rrd") for n in names) == 1, names
    from rerun.chunk import RrdReader

    cart = next(server.recordings / n for n in names if n.endswith("-cartpole.rrd"))
    store = RrdReader(str(cart)).stream().collect()
    rows = store.reader(index="step", contents="/identify/params").to_pandas()
    assert len(rows) >= 2  # g = 9.8 and g = 11 (the refused m_pole never ran)


def test_without_a_cart_pole_model_the_switch_and_the_api_say_why(start_explorer) -> None:
    from viser_wire import ViserClient

    server = start_explorer("--no-cartpole", recordings="off")
    status, body = post(f"{server.url}/api/cartpole/identify", dict(CARTPOLE_NOMINAL))
    assert status == 503 and "no cart-pole model" in body["message"], body
    client = ViserClient(server.viser_port)
    try:
        wait_for("the pendulum's first identification", lambda: _tab(server.url)["identify_count"] >= 1, timeout=60)
        client.set_value("system", "cart-pole")
        wait_for("the refusal", lambda: client.markdown_containing("no cart-pole model"), timeout=20)
        tab = _tab(server.url)
        assert tab["system"] == "pendulum" and "cartpole" not in tab
    finally:
        client.close()


def test_serve_refuses_a_cart_pole_folder_that_is_no_checkpoint(tmp_path: Path) -> None:
    from serve_process import serve_popen

    proc = serve_popen("--cartpole-model", str(tmp_path), "--port", "0", "--viser-port", "0", "--no-recordings")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "error: --cartpole-model:" in err and "Traceback" not in err, err
