"""Write ``latent_mpc_plans_pre_realtime.npz``: the default learned MPC's whole plans at batch 1.

Six instances of ``draw_instances(Pendulum(), 6, seed=4444, 30)`` from both start sets, each
run alone (batch 1) for 200 steps with the energy-pumping excitation and the shipped model;
stored per episode: the observations ``obs (12, 201, 3)``, the applied torques ``u (12, 200)``
and every controlled step's plan ``plans (12, 200, H)`` (float32; NaN during the excitation), episodes
ordered gym 0..5, down 0..5. ``tests/test_realtime_plans.py`` drives today's controller with
the same observations and compares its plans with these.

How much plans move with the last digits: ``plans_perturbed`` are the same controller's plans
when it is driven (teacher forcing, :func:`replan`) through the observations multiplied by
``1 + 1e-6 ε``, ``ε ~ N(0, 1)`` (seed 0), far below any sensor's noise.

``replan`` is also what the test drives today's controller with. Run from a tree of the code
to record (the file was written by commit 87457e7, the last one
before the real-time control step)::

    PYTHONPATH=<tree> python tests/data/record_plans.py <out.npz>
"""

import sys

import numpy as np
import torch

from vcnode.evaluate.control import draw_instances
from vcnode.models.predictor import Predictor
from vcnode.mpc.closed_loop import run_batch
from vcnode.mpc.excitation import make_excitation
from vcnode.mpc.tasks import latent_mpc
from vcnode.systems.pendulum import Pendulum


def replan(controller, obs: np.ndarray, u: np.ndarray, steps: range) -> np.ndarray:
    """Plans ``(len(steps), H)`` of ``controller`` driven through one recorded episode
    ``obs (T+1, 3)``, ``u (T,)``: each step sees the recorded window, not its own actions."""
    controller.reset(1)
    out = []
    for t in steps:
        _, info = controller.act_batch(obs[None, t - 30:t], u[None, t - 30:t, None], obs[None, t])
        out.append(info.plan[0, :, 0])
    return np.stack(out)


def main(out: str) -> None:
    torch.set_num_threads(1)
    system = Pendulum()
    params, starts, _ = draw_instances(system, 6, 4444, 30)
    controller = latent_mpc(Predictor.load("assets/models/mujoco-pendulum-vcnodeti"))
    H = controller.config.horizon
    plans_now: list[np.ndarray] = []
    act = controller.act_batch

    def recording(*args):
        u, info = act(*args)
        plans_now.append(info.plan[0, :, 0].copy())
        return u, info

    controller.act_batch = recording
    obs, u, plans = [], [], []
    for start in ("gym", "down"):
        for i in range(len(params)):
            plans_now.clear()
            ep = run_batch(system, params[i:i + 1], starts[start][i:i + 1], controller, steps=200,
                           excitation=make_excitation("pump", 1, 0, 30), history=30)
            p = np.full((200, H), np.nan)
            p[ep.excitation_steps:] = np.stack(plans_now)
            obs.append(ep.obs[0]), u.append(ep.u[0, :, 0]), plans.append(p)
    controller.act_batch = act
    obs, u, plans = np.stack(obs), np.stack(u), np.stack(plans)
    noisy = obs * (1 + 1e-6 * np.random.default_rng(0).standard_normal(obs.shape))
    perturbed = np.full_like(plans, np.nan)
    perturbed[:, 30:] = np.stack([replan(controller, noisy[i], u[i], range(30, 200)) for i in range(len(obs))])
    np.savez_compressed(out, params=params, obs=obs, u=u, plans=plans.astype(np.float32),
                        plans_perturbed=perturbed.astype(np.float32))


if __name__ == "__main__":
    main(sys.argv[1])
