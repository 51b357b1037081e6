"""The pendulum swing-up as a task of the latent MPC core: cost, regions, success rules, shaping."""

from vcnode.mpc.pendulum.success import CADM_LIMIT, success_cadm, success_strict
from vcnode.mpc.pendulum.task import PendulumShaping, PendulumSwingUp

__all__ = ["CADM_LIMIT", "PendulumShaping", "PendulumSwingUp", "success_cadm", "success_strict"]
