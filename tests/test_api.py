"""The explorer API against the real app (lifespan: the shipped model, viser, the MuJoCo simulator).

Bad input is answered 422 with a message naming the field; good input is checked against
an independent simulation of the same seeded experiment.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from app.settings import Settings
from app.scenario import WINDOW, excitation
from vcnode.systems.pendulum import Pendulum, pendulum_cost

pytestmark = pytest.mark.server


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory):
    # TestClient sends ``Host: testserver``: allowed on purpose (the explorer refuses foreign hosts)
    settings = Settings(port=0, viser_port=0, recordings=tmp_path_factory.mktemp("recordings"),
                        allowed_hosts=["testserver"])
    with TestClient(create_app(settings)) as c:
        yield c


def _identify(client: TestClient, **body):
    return client.post("/api/identify", json={"g": 10.0, "m": 1.0, "l": 1.0, **body})


def test_health_and_model_card(client: TestClient) -> None:
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["viser_port"] > 0 and health["sessions"] == 0
    card = client.get("/api/model").json()
    assert card["model"] == "vcnodeti" and card["latent_dim"] > 0 and card["context_len"] == 30
    assert card["dt"] == pytest.approx(0.05)
    docs = client.get("/docs")
    assert docs.status_code == 200 and "cdn" not in docs.text.lower()  # offline: no CDN assets
    assert client.get("/docs-assets/swagger-ui-bundle.js").status_code == 200
    assert "/api/identify" in client.get("/openapi.json").json()["paths"]


def test_identify_matches_an_independent_simulation(client: TestClient) -> None:
    r = _identify(client, g=12.0, m=0.8, l=1.1, seed=3, samples=8)
    assert r.status_code == 200, r.text
    body = r.json()
    # the seeded experiment, replayed on the numpy Pendulum-v1 (MuJoCo "compatible" == Pendulum-v1)
    start, u_window, u_future = excitation(3)
    params = np.array([[12.0, 0.8, 1.1]])
    state, states = start[None], [start]
    for u in np.concatenate([u_window, u_future]):
        state = Pendulum().step(state, u[None], params)
        states.append(state[0])
    states = np.array(states)
    np.testing.assert_allclose(body["window"]["theta"], states[:WINDOW, 0], atol=1e-4)
    np.testing.assert_allclose(body["window"]["u"], u_window[:, 0], atol=1e-12)
    np.testing.assert_allclose(body["truth"]["theta"], states[WINDOW + 1:, 0], atol=1e-4)
    np.testing.assert_allclose(body["prediction"]["u"], u_future[:, 0], atol=1e-12)

    pred = body["prediction"]
    assert np.array(pred["mean"]).shape == (30, 3) and np.array(pred["samples"]).shape == (8, 30, 3)
    lo, hi = np.array(pred["theta_lo"]), np.array(pred["theta_hi"])
    assert np.all(lo <= hi + 1e-9)
    eig = body["eigenvalues"]
    nz = len(eig["mean"])
    assert nz > 0 and np.array([[c["re"] for c in row] for row in eig["samples"]]).shape == (8, nz)
    moduli = [math.hypot(c["re"], c["im"]) for c in eig["mean"]]
    assert moduli == sorted(moduli, reverse=True)
    assert body["frequency"]["true_rad_s"] == pytest.approx(math.sqrt(3 * 12.0 / (2 * 1.1)))
    w = body["frequency"]["identified_rad_s"]
    if w is not None:  # |arg λ*|/dt of the dominant eigenvalue
        lam = eig["dominant"]
        assert w == pytest.approx(abs(math.atan2(lam["im"], lam["re"])) / body["dt"], rel=1e-5)
    assert body["in_distribution"] == {"g": True, "m": True, "l": True}
    assert set(body["timings_ms"]) >= {"simulate", "identify", "predict", "eigenvalues", "total"}


def test_identify_is_seeded_and_follows_the_parameters(client: TestClient) -> None:
    a = _identify(client, seed=5, samples=4).json()
    b = _identify(client, seed=5, samples=4).json()
    assert a["prediction"] == b["prediction"] and a["eigenvalues"] == b["eigenvalues"]
    heavy = _identify(client, g=14.0, seed=5, samples=4).json()
    assert heavy["window"]["u"] == a["window"]["u"]  # same torques, other physics
    assert heavy["window"]["theta"] != a["window"]["theta"]
    assert heavy["eigenvalues"]["mean"] != a["eigenvalues"]["mean"]
    other_seed = _identify(client, seed=6, samples=4).json()
    assert other_seed["window"]["u"] != a["window"]["u"]


def test_out_of_distribution_is_allowed_and_flagged(client: TestClient) -> None:
    body = _identify(client, g=19.0, l=0.3, samples=0).json()
    assert body["in_distribution"] == {"g": False, "m": True, "l": False}
    assert body["prediction"]["samples"] == [] and body["eigenvalues"]["samples"] == []


@pytest.mark.parametrize(
    ("body", "field", "words"),
    [
        ({"g": 50.0, "m": 1.0, "l": 1.0}, "g", "less than or equal to 20"),
        ({"g": 10.0, "m": 0.0, "l": 1.0}, "m", "greater than or equal to 0.2"),
        ({"g": 10.0, "m": 1.0}, "l", "Field required"),
        ({"g": 10.0, "m": "heavy", "l": 1.0}, "m", "valid number"),
        ({"g": 10.0, "m": 1.0, "l": 1.0, "solver": "rk45"}, "solver", "'exact', 'rk4', 'euler' or 'dopri5'"),
        ({"g": 10.0, "m": 1.0, "l": 1.0, "samples": 1000}, "samples", "less than or equal to 64"),
        ({"g": 10.0, "m": 1.0, "l": 1.0, "seed": -1}, "seed", "greater than or equal to 0"),
        ({"g": 10.0, "m": 1.0, "l": 1.0, "gravity": 3}, "gravity", "Extra inputs are not permitted"),
    ],
)
def test_identify_rejects_bad_input_with_a_message(client: TestClient, body: dict, field: str, words: str) -> None:
    r = client.post("/api/identify", json=body)
    assert r.status_code == 422
    message = r.json()["message"]
    assert message.startswith(f"{field}:") and words in message, message


def test_identify_rejects_nan_and_broken_json(client: TestClient) -> None:
    r = client.post("/api/identify", content=b'{"g": NaN, "m": 1, "l": 1}', headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["message"].startswith("g:"), r.text
    r = client.post("/api/identify", content=b'{"g": 10,', headers={"content-type": "application/json"})
    assert r.status_code == 422 and "JSON" in r.json()["message"], r.text
    r = client.post("/api/identify")
    assert r.status_code == 422 and "Field required" in r.json()["message"]


def test_mpc_closed_loop(client: TestClient) -> None:
    r = client.post("/api/mpc", json={"g": 10.0, "m": 1.0, "l": 1.0, "seed": 0, "steps": 60})
    assert r.status_code == 200, r.text
    body = r.json()
    states, torques = np.array(body["states"]), np.array(body["torques"])
    assert states.shape == (61, 2) and torques.shape == (60,) and body["horizon"] == 24
    np.testing.assert_allclose(states[0], [np.pi, 0.0])
    # the stage costs are Pendulum-v1's on the visited states
    np.testing.assert_allclose(body["costs"], pendulum_cost(states[:-1], torques[:, None]), rtol=1e-9)
    np.testing.assert_allclose(body["running_cost"], np.cumsum(body["costs"]), rtol=1e-9)
    plans = body["plans_theta"]
    assert len(plans) == 60 and all(v is None for v in plans[0])  # excitation: no plan
    for t in (30, 45, 59):  # controlled: the plan starts at the state it was made from
        assert len(plans[t]) == 25 and plans[t][0] == pytest.approx(states[t, 0])
        assert all(abs(u) <= 2.0 + 1e-6 for u in body["plans_torque"][t])
    assert body["success"] is False  # 60 steps cannot hold the last 50 upright after a 30-step excitation
    assert "strict" in body["success_rule"]
    # the default excitation is energy pumping: full torque along the velocity below horizontal
    assert body["excitation"] == "pump"
    theta, theta_dot = states[:30, 0], states[:30, 1]
    below = np.cos(theta) < 0
    np.testing.assert_allclose(torques[:30][below], 2.0 * np.where(theta_dot[below] < 0, -1.0, 1.0))
    np.testing.assert_array_equal(torques[:30][~below], 0.0)


def test_mpc_excitation_can_be_perlin(client: TestClient) -> None:
    bodies = {}
    for seed in (0, 1):
        r = client.post("/api/mpc", json={"g": 10.0, "m": 1.0, "l": 1.0, "seed": seed, "steps": 40,
                                          "excitation": "perlin"})
        assert r.status_code == 200, r.text
        bodies[seed] = r.json()
        assert bodies[seed]["excitation"] == "perlin"
    # Perlin torques come from the seed (pumping has no randomness)
    assert not np.allclose(bodies[0]["torques"][:30], bodies[1]["torques"][:30])
    r = client.post("/api/mpc", json={"g": 10.0, "m": 1.0, "l": 1.0, "excitation": "chirp"})
    assert r.status_code == 422 and r.json()["message"].startswith("excitation:")


def test_mpc_rejects_bad_input(client: TestClient) -> None:
    r = client.post("/api/mpc", json={"g": 10.0, "m": 1.0, "l": 5.0})
    assert r.status_code == 422 and r.json()["message"].startswith("l:")
    r = client.post("/api/mpc", json={"g": 10.0, "m": 1.0, "l": 1.0, "steps": 5})
    assert r.status_code == 422 and r.json()["message"].startswith("steps:")


def test_sessions_and_recordings_without_browser(client: TestClient) -> None:
    assert client.get("/api/sessions").json() == []
    rec = client.get("/api/recordings").json()
    assert rec["enabled"] is True and rec["recordings"] == []
    assert client.get("/recordings/..%2Fsettings.py").status_code == 404
    assert client.get("/recordings/nothing.rrd").status_code == 404
    page = client.get("/")
    assert page.status_code == 200 and 'id="viser"' in page.text


def test_session_coalesces_concurrent_slider_moves(client: TestClient) -> None:
    """Many callbacks at once (viser's thread pool): no race, the last value wins, stale ones are skipped."""
    import threading

    from app.main import make_sim
    from app.session import Session

    ctx = client.app.state.ctx
    session = Session("test", ctx.predictor, make_sim("mujoco-pendulum"))
    shown: list[float] = []
    lock = threading.Lock()
    values = [8.0 + 0.1 * i for i in range(24)]
    barrier = threading.Barrier(len(values))

    def show(result) -> None:
        assert not isinstance(result, Exception), result
        with lock:
            shown.append(result.g)

    def move(g: float) -> None:
        barrier.wait()
        session.update(g=g)
        session.request("identify", show)

    threads = [threading.Thread(target=move, args=(g,)) for g in values]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not session.busy and session.last_error is None
    final = session.params.g
    assert session.identify_result is not None and session.identify_result.g == final
    assert shown[-1] == final
    assert 1 <= len(shown) < len(values)  # coalesced: not one computation per callback
    session.close()
    session.request("identify", show)  # a closed session ignores requests
    assert shown[-1] == final and session.identify_count == len(shown)


def test_session_swings_up_with_the_chosen_excitation(client: TestClient) -> None:
    import threading

    from app.main import make_sim
    from app.session import Session

    session = Session("excitation", client.app.state.ctx.predictor, make_sim("mujoco-pendulum"))
    with pytest.raises(ValueError, match="unknown excitation"):
        session.update(excitation="chirp")
    assert session.params.excitation == "pump"  # a bad value changes nothing
    session.update(excitation="perlin", seed=4)
    done = threading.Event()
    results = []

    def show(result) -> None:
        results.append(result)
        done.set()

    session.request("mpc", show)
    assert done.wait(timeout=120)
    assert not isinstance(results[0], Exception), results[0]
    snap = session.snapshot()
    assert snap["params"]["excitation"] == "perlin" and snap["mpc"]["excitation"] == "perlin"
    from vcnode.mpc.excitation import excitation_actions

    np.testing.assert_allclose(results[0].torques[:30, 0], excitation_actions(4, 1)[0, :, 0])
    session.close()
