"""Planning stages of several control steps: the held system is the k-step rollout with the
control held, and the latent MPC plans with it when its task asks for longer stages."""

import numpy as np
import pytest

from vcnode.mpc.core import LatentMPC, LatentMPCConfig
from vcnode.mpc.stages import held_system
from vcnode.mpc.task import ObservationTask
from vcnode.systems.pendulum import Pendulum


@pytest.mark.parametrize("k", [1, 2, 5])
def test_the_held_system_is_k_steps_with_the_control_held(k):
    rng = np.random.default_rng(k)
    A, B, o = 0.3 * rng.normal(size=(3, 4, 4)), rng.normal(size=(3, 4, 2)), rng.normal(size=(3, 4))
    z, u = rng.normal(size=(3, 4)), rng.normal(size=(3, 2))
    stepped = z.copy()
    for _ in range(k):
        stepped = np.einsum("eij,ej->ei", A, stepped) + np.einsum("eij,ej->ei", B, u) + o
    Ak, Bk, ok = held_system(A, B, o, k)
    np.testing.assert_allclose(np.einsum("eij,ej->ei", Ak, z) + np.einsum("eij,ej->ei", Bk, u) + ok, stepped,
                               atol=1e-12)
    with pytest.raises(ValueError, match="at least 1"):
        held_system(A, B, o, 0)


def test_the_core_plans_stages_of_the_tasks_length(pendulum_windows):
    model, A, B, o, z0, xh, uh, obs = pendulum_windows
    system = Pendulum()
    task = ObservationTask(system, np.array([1.0, 0.0, 0.0]), weights=np.array([1.0, 1.0, 0.1]),
                           near=np.full(3, 1e-6))  # never near: no offset correction
    plans = {}
    for k in (1, 3):
        task.stage_steps = k
        ctrl = LatentMPC(model, task, LatentMPCConfig(horizon=8, sqp_iterations=2, offset_steps=0))
        _, info = ctrl.act_batch(xh, uh, obs)
        Ak, Bk, ok = held_system(A, B, o, k)
        z, rolled = z0.copy(), []
        for j in range(8):  # the predicted latents are the held system's, one stage a row
            z = np.einsum("eij,ej->ei", Ak, z) + np.einsum("eij,ej->ei", Bk, info.plan[:, j]) + ok
            rolled.append(z)
        np.testing.assert_allclose(info.z_pred, np.stack(rolled, axis=1), rtol=1e-4, atol=1e-4)
        plans[k] = info.plan
    assert not np.allclose(plans[1], plans[3])  # a longer look ahead plans differently
