"""An explorer tab's recording keeps every identification's parameters at its own step
(not only the tab's first ones), read back from the closed ``.rrd``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from app.main import make_sim
from app.recorder import open_session_recording
from app.session import Session
from vcnode.recording import layout as L


def assert_timelines_from_the_first_entry(path: Path) -> None:
    """The recording in ``path`` holds the timeline its blueprint opens on from its first entry on
    any timeline: in file order, only static chunks (the SDK's properties) come before
    ``/run/timelines``, which is on both ``step`` and ``mpc_step``."""
    reader = RrdReader(str(path))
    chunks = reader.stream().to_chunks()  # the recording's chunks, as the file holds them
    first = next(i for i, chunk in enumerate(chunks) if not chunk.is_static)
    assert chunks[first].entity_path == L.RUN_TIMELINES
    assert {L.STEP, L.MPC_STEP} <= set(chunks[first].timeline_names)
    (blueprint,) = reader.blueprints()
    panel = next(c for c in reader.stream(store=blueprint).to_chunks() if c.entity_path == "/time_panel")
    batch = panel.to_record_batch()
    (opens_on,) = batch.column(batch.schema.names.index("TimePanelBlueprint:timeline")).to_pylist()[0]
    assert opens_on in chunks[first].timeline_names


def test_each_identification_logs_its_parameters_at_its_step(shipped_predictor, tmp_path: Path) -> None:
    recorder = open_session_recording(tmp_path, "tab-lecture", {"model": "shipped"})
    session = Session("tab-lecture", shipped_predictor, make_sim("mujoco-pendulum"), recorder)
    shown = []
    asked = [dict(g=10.0, m=1.0, l=1.0, seed=0), dict(g=12.5, m=1.3, l=0.7, seed=4), dict(g=4.0, m=0.5, l=1.5, seed=9)]
    for params in asked:
        session.update(samples=2, **params)
        session.request("identify", shown.append)  # no pool: computed and recorded here
    session.close()
    assert [r.g for r in shown] == [p["g"] for p in asked]

    store = RrdReader(str(recorder.path)).stream().collect()
    df = store.reader(index=L.STEP, contents=L.IDENTIFY_PARAMS).to_pandas()
    col = lambda name: [v[0] for v in df[f"{L.IDENTIFY_PARAMS}:{name}"]]  # noqa: E731
    assert len(df) == len(asked)
    steps = df[L.STEP].to_numpy().astype(np.int64)
    assert list(steps) == sorted(set(steps)) and steps[0] == 0  # one entry per identification, each at its own step
    for name in ("g", "m", "l"):
        assert col(name) == pytest.approx([p[name] for p in asked])
    assert [int(v) for v in col("seed")] == [p["seed"] for p in asked]
    assert col("omega_true") == pytest.approx([r.true_frequency for r in shown])
    assert_timelines_from_the_first_entry(recorder.path)  # a tab's file opens on step


def _swing_up_with_reference():
    """An MPCResult (40 steps, no model needed) carrying a ReferenceResult on another path."""
    import math

    from app.scenario import MPCResult, ReferenceResult

    T, H = 40, 24
    theta = np.concatenate([np.full(30, math.pi), np.linspace(math.pi, 2 * math.pi, T + 1 - 30)])
    ref_theta = np.concatenate([np.full(30, math.pi), np.linspace(math.pi, 0.1, T + 1 - 30)])
    states, ref_states = (np.stack([t, np.gradient(t) / 0.05], axis=1) for t in (theta, ref_theta))
    ref = ReferenceResult(g=10.0, m=1.0, l=1.0, seed=0, dt=0.05, excitation="pump", excitation_steps=30,
                          states=ref_states, torques=np.full((T, 1), -0.5), costs=np.full(T, 0.25), success=True)
    return MPCResult(g=10.0, m=1.0, l=1.0, seed=0, dt=0.05, horizon=H, excitation_steps=30, states=states,
                     obs=np.zeros((T + 1, 3)), torques=np.full((T, 1), 0.5), costs=np.full(T, 1.0 / 3.0),
                     plans_theta=np.full((T, H + 1), np.nan), plans_torque=np.full((T, H, 1), np.nan),
                     solve_times=np.full(T, np.nan), used_safe_action=np.zeros(T, bool), success=False,
                     success_rule="strict", in_distribution={"g": True, "m": True, "l": True}, reference=ref)


def test_the_swing_up_file_opens_on_its_timeline_with_the_reference_and_rounded_text(tmp_path: Path) -> None:
    from vcnode.recording import log as rlog
    from vcnode.recording.blueprint import build_blueprint, eigen_bounds
    from vcnode.recording.session import close_recording, open_recording

    result = _swing_up_with_reference()
    path = tmp_path / "swing.rrd"
    card = {"metrics": {"val_rmse": 0.012345678901234}}
    rec = open_recording(path, "vcnode-test", {"g": 9.80665, "m": 1.0, "l": 1.0, "card": card}, timeline=L.MPC_STEP)
    rlog.log_mpc_run(rec, result)
    close_recording(rec)
    store = RrdReader(str(path)).stream().collect()

    def series(entity: str) -> tuple[np.ndarray, np.ndarray]:
        df = store.reader(index=L.MPC_STEP, contents=entity).to_pandas()
        df = df[df[f"{entity}:Scalars:scalars"].notna()]
        return df[L.MPC_STEP].to_numpy().astype(int), np.array([v[0] for v in df[f"{entity}:Scalars:scalars"]])

    # the reference beside the learned loop, θ from upright with a gap where it wraps
    steps, ref_theta = series(L.MPC_REFERENCE_THETA_UP)
    assert list(steps) == list(range(41))
    np.testing.assert_allclose(ref_theta, rlog.from_upright(result.reference.states[:, 0]), equal_nan=True)
    assert np.nanmax(np.abs(ref_theta)) <= np.pi and ref_theta[-1] == pytest.approx(0.1)
    _, learned = series(L.MPC_THETA_UP)
    # the reference turns back through the bottom (a gap where it wraps), the learned loop not
    assert np.isnan(ref_theta).sum() == 1 and np.isnan(learned).sum() == 0 and learned[-1] == pytest.approx(0.0)
    _, ref_cost = series(L.MPC_REFERENCE_COST_TOTAL)
    assert ref_cost[-1] == pytest.approx(0.25 * 40)
    summary = store.reader(index=L.MPC_STEP, contents=L.MPC_SUMMARY).to_pandas()
    assert summary[f"{L.MPC_SUMMARY}:reference_total_cost"].iloc[0][0] == pytest.approx(10.0)
    # both returns and their gap in words, rounded to 0.1
    outcome = store.reader(index=L.MPC_STEP, contents=L.MPC_OUTCOME).to_pandas()
    text = str(outcome[f"{L.MPC_OUTCOME}:TextDocument:text"].iloc[0][0])
    assert "learned MPC: **-13.3**" in text and "true dynamics (iLQR): **-10.0** ✓" in text
    assert "cost of identifying: **3.3**" in text
    # the run's text rounds its numbers (the values keep theirs)
    info = store.reader(index=None, contents=L.RUN_INFO).to_pandas()
    info_text = str(info[f"{L.RUN_INFO}:TextDocument:text"].iloc[0][0])
    assert "0.01235" in info_text and "0.012345678" not in info_text and "9.807" in info_text
    params = store.reader(index=None, contents=L.RUN_PARAMS).to_pandas()
    assert params[f"{L.RUN_PARAMS}:g"].iloc[0][0] == pytest.approx(9.80665)
    # both timelines exist from the file's start (the blueprint names one of them)
    for timeline in (L.STEP, L.MPC_STEP):
        marker = store.reader(index=timeline, contents=L.RUN_TIMELINES).to_pandas()
        assert list(marker[timeline].astype(int)) == [0]
    assert_timelines_from_the_first_entry(path)  # a swing-up's file opens on mpc_step
    # the blueprint: the MPC tab on mpc_step; an identification file on step, its tab first
    tabs = build_blueprint(L.MPC_STEP).root_container.contents[1]
    assert tabs.contents[tabs.active_tab].name == "MPC" and build_blueprint().root_container.contents[1].active_tab == 0
    assert build_blueprint(L.MPC_STEP).time_panel.timeline == L.MPC_STEP
    # the eigenvalue view zoomed near λ = 1, holding what it is asked to hold
    lam = np.exp(1j * np.array([0.19, -0.19, 0.6]))
    (x0, x1), (y0, y1) = eigen_bounds(lam)
    assert x0 < lam.real.min() and x1 > 1.0 and y1 > lam.imag.max() and x1 - x0 == pytest.approx(y1 - y0)
    (x0, x1), _ = eigen_bounds()
    assert 0.3 < x0 < 1.0 < x1 < 1.2  # not the whole unit disc
