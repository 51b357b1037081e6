"""The swing-up side by side: a tab's MPC job also solves the same task with the true
dynamics (iLQR on the true g, m, l), on its own simulator, for the same pendulum; the
streamed steps carry it once it is done, and the finished result and the tab's snapshot too."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.main import make_sim
from app.scenario import run_reference
from app.session import Session


@pytest.mark.closed_loop
def test_mpc_job_carries_the_true_dynamics_reference_for_the_same_pendulum(shipped_predictor) -> None:
    session = Session("tab-ref", shipped_predictor, make_sim("mujoco-pendulum"), reference_sim=make_sim("mujoco-pendulum"))
    session.update(g=12.0, m=0.8, l=0.9, seed=3)
    shown, streamed = [], []
    t0 = time.perf_counter()

    def paced(p) -> None:  # as the explorer streams: never ahead of the pendulum's own time
        streamed.append((p.k, p.reference))
        time.sleep(max(0.0, t0 + p.k * p.dt - time.perf_counter()))

    session.request("mpc", shown.append, progress=paced)
    session.close()
    (result,) = shown
    ref = result.reference
    assert ref is not None and not ref.cancelled and ref.controller == "ilqr"
    assert (ref.g, ref.m, ref.l, ref.seed, ref.excitation) == (12.0, 0.8, 0.9, 3, "pump")
    assert ref.states.shape == result.states.shape == (201, 2)
    # the same pendulum after the same excitation: identical until the controllers take over
    np.testing.assert_allclose(ref.states[:31], result.states[:31], atol=1e-6)
    assert not np.allclose(ref.states[31:], result.states[31:])
    # the reference is iLQR on the true equations: the same run without a simulator agrees
    exact = run_reference(None, 12.0, 0.8, 0.9, seed=3)
    np.testing.assert_allclose(exact.states[:, 0], ref.states[:, 0], atol=1e-3)
    assert ref.success and np.isfinite(ref.total_cost)
    # streamed steps carry it once computed (from then on, and never a different one)
    assert [k for k, _ in streamed] == list(range(1, 201))
    carried = [k for k, r in streamed if r is not None]
    assert carried and carried == list(range(carried[0], 201)) and carried[0] < 200
    assert all(r is ref for _, r in streamed if r is not None)
    snap = session.snapshot()["mpc"]["reference"]
    assert snap["g"] == 12.0 and snap["total_cost"] == pytest.approx(ref.total_cost)
