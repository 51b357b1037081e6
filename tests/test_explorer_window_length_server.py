"""The window length on a real ``vcnode-app serve`` (127.0.0.1): ``POST /api/identify`` with
``window_length``, its clear 422 for a bad one, the swing-up's width per step in ``POST /api/mpc``,
and a tab (viser's real websocket, ``tests/viser_wire.py``) whose window-length slider re-identifies
and changes the readout, refuses a bad value, streams the width during a swing-up and records it.

Both shipped pendulum models: the default (trained at 30 steps, whose posterior widens for short
windows) and ``-anyk`` (``serve --model``; its posterior width is not calibrated, so only that the
slider works is checked there).
"""

from __future__ import annotations

import math
from pathlib import Path

import httpx
import numpy as np
import pytest

from serve_process import get_json, stop_and_read_recording, wait_for
from viser_wire import ViserClient

pytestmark = pytest.mark.server

ANYK = Path(__file__).resolve().parents[1] / "assets" / "models" / "mujoco-pendulum-vcnodeti-anyk"
BODY = {"g": 10.0, "m": 1.0, "l": 1.0, "seed": 4, "samples": 16}
SLIDER = "window length N (steps)"


@pytest.fixture(scope="module")
def default_server(start_explorer):
    return start_explorer()


def _identify(url: str, **body) -> dict:
    r = httpx.post(f"{url}/api/identify", json={**BODY, **body}, timeout=60)
    assert r.status_code == 200, r.text
    return r.json()


def _cloud(response: dict) -> float:
    """Mean distance of the posterior draws' eigenvalues from the mean's, read from the JSON."""
    mean = np.array([z["re"] + 1j * z["im"] for z in response["eigenvalues"]["mean"]])
    draws = np.array([[z["re"] + 1j * z["im"] for z in row] for row in response["eigenvalues"]["samples"]])
    return float(np.mean(np.min(np.abs(draws.reshape(-1)[:, None] - mean[None]), axis=1)))


def _tab(url: str) -> dict:
    sessions = get_json(f"{url}/api/sessions")
    assert len(sessions) <= 1, sessions
    return sessions[0] if sessions else {"identify_count": 0, "busy": True}


def test_the_api_identifies_from_the_last_n_steps(default_server) -> None:
    url = default_server.url
    full, short = _identify(url), _identify(url, window_length=2)
    assert full["posterior"]["window_length"] == 30 and short["posterior"]["window_length"] == 2
    assert short["window"]["theta"] == full["window"]["theta"]  # the same 30 simulated steps
    assert short["prediction"]["mean"] != full["prediction"]["mean"]
    assert short["posterior"]["width"] > 3 * full["posterior"]["width"], (short["posterior"], full["posterior"])
    assert short["posterior"]["width"] == pytest.approx(np.mean(short["posterior"]["d_std"]))
    assert _cloud(short) > 3 * _cloud(full)
    assert short["posterior"]["eigenvalue_spread"] > full["posterior"]["eigenvalue_spread"]


@pytest.mark.parametrize(("value", "words"), [(0, "greater than or equal to 1"), (31, "less than or equal to 30"),
                                              (2.5, "valid integer"), ("5", "valid integer"), (True, "valid integer")])
def test_a_bad_window_length_is_a_clear_422(default_server, value, words) -> None:
    r = httpx.post(f"{default_server.url}/api/identify", json={**BODY, "window_length": value}, timeout=60)
    assert r.status_code == 422, r.text
    message = r.json()["message"]
    assert message.startswith("window_length: ") and words in message and "Traceback" not in r.text


def test_the_api_swing_up_has_one_width_per_step(default_server) -> None:
    r = httpx.post(f"{default_server.url}/api/mpc", json={"g": 10.0, "m": 1.0, "l": 1.0, "steps": 60}, timeout=120)
    assert r.status_code == 200, r.text
    body = r.json()
    width, window = body["posterior_width"], body["posterior_window"]
    assert len(width) == len(window) == len(body["torques"]) == 60
    assert width[0] is None and all(isinstance(w, float) for w in width[1:])
    assert window == [min(t, 30) for t in range(60)]
    assert width[1] > 5 * max(width[30:])  # tightening while the window grows


def test_a_tab_slider_re_identifies_refuses_streams_and_records(default_server) -> None:
    url = default_server.url
    client = ViserClient(default_server.viser_port)
    try:
        wait_for("the first identification", lambda: _tab(url)["identify_count"] >= 1 and not _tab(url)["busy"],
                 timeout=90)
        first = _tab(url)["identify"]
        assert first["window_length"] == 30
        assert wait_for("the readout", lambda: client.markdown_containing("last **30 of 30**"), timeout=20)

        client.set_value(SLIDER, 3)
        moved = wait_for("the identification from 3 steps", lambda: (lambda t: t if t.get("identify", {}).get(
            "window_length") == 3 and not t["busy"] else None)(_tab(url)), timeout=60)
        ident = moved["identify"]
        assert moved["params"]["window_length"] == 3
        assert ident["posterior_width"] > 3 * first["posterior_width"]
        assert ident["eigenvalue_spread"] > first["eigenvalue_spread"]
        assert ident["pred_theta"] != first["pred_theta"]
        readout = wait_for("the readout for 3 steps", lambda: client.markdown_containing("last **3 of 30**"), timeout=20)
        assert f"**{ident['posterior_width']:.3f}**" in readout

        # out of range: refused with the field's name, nothing recomputed
        count = moved["identify_count"]
        client.set_value(SLIDER, 31)
        assert wait_for("the refusal", lambda: client.markdown_containing("window_length: Input should be less than"),
                        timeout=20)
        assert _tab(url)["params"]["window_length"] == 3 and _tab(url)["identify_count"] == count

        # the swing-up streams the width of each step; the plot gets new data as it runs
        plots = client.plots("σ(d)")
        assert len(plots) == 1
        before = client.plot_data(plots[0])
        client.set_value("Run MPC (swing-up)", True)
        done = wait_for("the swing-up", lambda: (lambda t: t if t.get("mpc_count", 0) >= 1 else None)(_tab(url)),
                        timeout=120)
        assert client.plot_data(plots[0]) > before + 5
        width = done["mpc"]["posterior_width"]
        assert len(width) == done["mpc"]["steps"] == 200 and width[0] is None
        assert done["mpc"]["posterior_window"] == [min(t, 30) for t in range(200)]
    finally:
        client.close()

    # the tab's recording holds the 200 widths (the server flushes it on SIGTERM)
    from vcnode.recording import layout as L

    store = stop_and_read_recording(default_server.proc, default_server.recordings)
    df = store.reader(index=L.MPC_STEP, contents=L.MPC_POSTERIOR_WIDTH).to_pandas()
    column = f"{L.MPC_POSTERIOR_WIDTH}:Scalars:scalars"
    values = [v[0] for v in df[df[column].notna()][column]]
    assert len(values) == 200 and math.isnan(values[0])
    np.testing.assert_allclose(values[1:], width[1:], rtol=1e-6)


def test_the_any_length_model_serves_the_slider(start_explorer) -> None:
    server = start_explorer("--model", str(ANYK), recordings="off")
    url = server.url
    assert get_json(f"{url}/api/model")["path"].endswith("mujoco-pendulum-vcnodeti-anyk")
    one, full = _identify(url, window_length=1), _identify(url)
    assert one["posterior"]["window_length"] == 1 and np.isfinite(one["posterior"]["width"])
    assert one["prediction"]["mean"] != full["prediction"]["mean"]
    client = ViserClient(server.viser_port)
    try:
        wait_for("the first identification", lambda: _tab(url)["identify_count"] >= 1 and not _tab(url)["busy"],
                 timeout=90)
        client.set_value(SLIDER, 7)
        moved = wait_for("the identification from 7 steps", lambda: (lambda t: t if t.get("identify", {}).get(
            "window_length") == 7 and not t["busy"] else None)(_tab(url)), timeout=60)
        assert moved["identify"]["posterior_width"] is not None
        assert wait_for("the readout", lambda: client.markdown_containing("last **7 of 30**"), timeout=20)
    finally:
        client.close()
