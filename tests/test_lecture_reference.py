"""The swing-up side by side: a tab's MPC job also solves the same task with the true
dynamics (iLQR on the true g, m, l), on its own simulator, for the same pendulum, in lockstep
with it: every streamed step carries the reference up to the same step, the finished result
and the tab's snapshot carry it whole; the two loops take turns, never computing at once."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.lockstep import Lockstep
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
    # every streamed step carries the reference up to the same step (the two advance together)
    assert [k for k, _ in streamed] == list(range(1, 201))
    for k, r in streamed:
        assert r is not None and len(r.torques) == len(r.costs) == k and r.states.shape == (k + 1, 2)
        np.testing.assert_allclose(r.states, ref.states[:k + 1], atol=1e-12)
    assert not any(r.success for _, r in streamed[:-1])  # decided at the end
    np.testing.assert_allclose(np.cumsum(streamed[-1][1].costs), np.cumsum(ref.costs))
    snap = session.snapshot()["mpc"]["reference"]
    assert snap["g"] == 12.0 and snap["total_cost"] == pytest.approx(ref.total_cost)


def _busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def test_the_two_loops_take_turns_and_a_stuck_follower_is_let_loose() -> None:
    """Leader and follower never compute at the same time; ``advance(k)`` returns once the
    follower has finished k steps, with what it had then; a follower that takes longer than
    the step timeout is let run freely instead of blocking the leader."""
    spans: list[tuple[str, float, float]] = []

    def follower(report) -> str:
        for step in range(1, 21):
            t0 = time.perf_counter()
            _busy(0.002)
            spans.append(("follower", t0, time.perf_counter()))
            report(step, f"after {step}")
        return "done"

    lock = Lockstep(follower, name="test-follower")
    time.sleep(0.02)
    assert spans == [] and lock.so_far is None  # nothing runs before the first turn
    for k in range(1, 21):
        assert lock.advance(k) == f"after {k}"
        t0 = time.perf_counter()
        _busy(0.002)
        spans.append(("leader", t0, time.perf_counter()))
    assert not lock.free  # it never timed out
    assert lock.finish(5.0) == "done" and lock.error is None
    spans.sort(key=lambda s: s[1])
    assert [who for who, _, _ in spans] == ["follower", "leader"] * 20  # strictly in turns
    assert all(a[2] <= b[1] for a, b in zip(spans, spans[1:]))  # no two spans overlap

    def slow(report) -> str:
        report(1, "one")
        time.sleep(0.5)  # a stuck step, longer than the timeout
        report(2, "two")
        report(3, "three")
        return "slow done"

    lock = Lockstep(slow, name="test-slow", step_timeout_s=0.1)
    assert lock.advance(1) == "one"
    t0 = time.perf_counter()
    assert lock.advance(2) == "one"  # timed out: the leader goes on with what there is
    assert time.perf_counter() - t0 < 0.4 and lock.free
    assert lock.finish(5.0) == "slow done" and lock.so_far == "three"  # free: it ran to its end
