"""The real-time control step plans what the controller before it planned.

``tests/data/latent_mpc_plans_pre_realtime.npz`` holds the whole plans of the default learned
MPC of commit 87457e7 (before the step was made fast) on 12 episodes at batch 1 (how it was
made: ``tests/data/record_plans.py``). Today's controller is driven through the same
observations (teacher forcing: each step sees the recorded window, not its own actions, so one
step's rounding cannot move the next step's input) and must plan the same torques.

The stated tolerance is the old controller's own: the same file holds its plans when its
observations were multiplied by ``1 + 1e-6 ε`` (``ε ~ N(0, 1)``). Away from upright the
decoded cost is not convex and its QPs are ill-conditioned, and there that perturbation alone
moved 36 % of the steps' plans by more than 1e-3 N·m (the multi-start can then pick another
start). Today's plans must be at least as close to the recorded ones as those: in the median
step, and in the share of steps that differ by more than 1e-3 N·m.
"""

from pathlib import Path

import numpy as np
import pytest

from data.record_plans import replan
from vcnode.mpc.tasks import latent_mpc

pytestmark = pytest.mark.closed_loop

RECORDED = Path(__file__).parent / "data" / "latent_mpc_plans_pre_realtime.npz"
APART = 1e-3  # N·m


@pytest.fixture(scope="module")
def plans(shipped_predictor):
    """(today's, recorded, recorded from perturbed observations), each (12, 170, H)."""
    ref = np.load(RECORDED)
    controller = latent_mpc(shipped_predictor)
    steps = range(30, ref["u"].shape[1])
    ours = np.stack([replan(controller, ref["obs"][i], ref["u"][i], steps) for i in range(len(ref["obs"]))])
    return ours, ref["plans"][:, 30:].astype(np.float64), ref["plans_perturbed"][:, 30:].astype(np.float64)


def _apart(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Each step's largest torque difference over the plan, (episodes, steps)."""
    return np.abs(a - b).max(axis=-1)


def test_plans_are_as_close_to_the_recorded_ones_as_the_last_digits_allow(plans):
    ours, recorded, perturbed = plans
    today, rounding = _apart(ours, recorded), _apart(perturbed, recorded)
    assert np.median(today) <= np.median(rounding), f"median {np.median(today):.2e} > {np.median(rounding):.2e} N·m"
    assert np.mean(today > APART) <= np.mean(rounding > APART), \
        f"{np.mean(today > APART):.1%} of the steps apart, against {np.mean(rounding > APART):.1%}"


def test_near_upright_the_plans_agree_closely(plans):
    """Where the task holds the pendulum (cos θ > 0.98) the plans agree to 1e-5 N·m in at least
    90 % of the steps (when this was written 93 %; 90.5 % since every OSQP solve starts from the
    same rho on a fixed schedule, which the recorded plans' solves did not; the perturbed
    observations: 65 %)."""
    ours, recorded, _ = plans
    cos = np.load(RECORDED)["obs"][:, 30:200, 0]
    near = cos > 0.98
    assert near.sum() > 1000
    assert np.mean(_apart(ours, recorded)[near] <= 1e-5) >= 0.90
