"""The per-step time budget of the latent MPC: planning stops when the next round would not
fit, keeps the best plan found so far, and every cut is counted and reported.

The planner reads deadlines on its ``clock``; here a clock that advances a fixed amount per
reading makes "the next round does not fit" deterministic (wall-clock bounds are measured in
``benchmarks/bench_control_step.py``)."""

import numpy as np
import pytest

from vcnode.mpc.sqp import OUT_OF_TIME
from vcnode.mpc.tasks import controller_settings, latent_mpc

pytestmark = pytest.mark.unit


class StepClock:
    """A clock that advances ``tick`` seconds at every reading."""

    def __init__(self, tick: float) -> None:
        self.now, self.tick = 0.0, tick

    def __call__(self) -> float:
        self.now += self.tick
        return self.now


def _windows(seed: int = 4, n: int = 3):
    rng = np.random.default_rng(seed)
    th = rng.uniform(-np.pi, np.pi, (n, 31))
    x = np.stack([np.cos(th), np.sin(th), rng.uniform(-3, 3, (n, 31))], axis=-1)
    return x[:, :30], rng.uniform(-2, 2, (n, 30, 1)), x[:, 30]


def test_without_a_budget_nothing_is_cut(shipped_predictor):
    ctrl = latent_mpc(shipped_predictor)
    _, info = ctrl.act_batch(*_windows())
    assert not info.budget_cut.any() and ctrl.budget_cuts == 0 and info.solved.all()


def test_a_budget_no_round_fits_in_gives_the_safe_plan_and_is_counted(shipped_predictor):
    ctrl = latent_mpc(shipped_predictor, settings={"time_budget_ms": 1.0})
    xh, uh, obs = _windows()
    ctrl.planner.clock = StepClock(tick=0.0)  # a stopped clock: everything fits
    _, first = ctrl.act_batch(xh, uh, obs)
    assert first.solved.all() and ctrl.budget_cuts == 0
    ctrl.planner.clock = StepClock(tick=1.0)  # every reading one second later: nothing fits in 1 ms
    u, info = ctrl.act_batch(xh, uh, obs)
    assert info.budget_cut.all() and ctrl.budget_cuts == 1
    assert info.used_safe_action.all() and set(info.status) == {OUT_OF_TIME}
    np.testing.assert_array_equal(u, first.plan[:, 1])  # the previous plan, shifted
    ctrl.act_batch(xh, uh, obs)
    assert ctrl.budget_cuts == 2


def test_a_budget_that_admits_one_round_keeps_that_rounds_plan(shipped_predictor):
    """One round = one reading at its start and one at its end; with ticks of 1 s and a budget
    of 3.5 s the first round (readings 2 and 3 after the step's first) fits and the second does not."""
    one = latent_mpc(shipped_predictor, settings={"sqp_iterations": 1, "sqp_starts": "shifted"})
    cut = latent_mpc(shipped_predictor, settings={"sqp_iterations": 3, "sqp_starts": "shifted", "time_budget_ms": 3500.0})
    xh, uh, obs = _windows()
    cut.planner.clock = StepClock(tick=1.0)
    _, expected = one.act_batch(xh, uh, obs)
    _, info = cut.act_batch(xh, uh, obs)
    assert info.budget_cut.all() and cut.budget_cuts == 1 and info.solved.all()
    np.testing.assert_allclose(info.plan, expected.plan, atol=1e-9)


def test_a_generous_budget_changes_nothing(shipped_predictor):
    xh, uh, obs = _windows()
    _, free = latent_mpc(shipped_predictor).act_batch(xh, uh, obs)
    budgeted = latent_mpc(shipped_predictor, settings={"time_budget_ms": 60_000.0})
    _, info = budgeted.act_batch(xh, uh, obs)
    assert not info.budget_cut.any()
    np.testing.assert_array_equal(info.plan, free.plan)


@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf")])
def test_the_budget_is_a_checked_setting(value):
    with pytest.raises(ValueError, match="time_budget_ms"):
        controller_settings({"time_budget_ms": value})
