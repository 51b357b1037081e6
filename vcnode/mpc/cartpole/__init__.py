"""The cart-pole swing-up as a task of the latent MPC core: cost, regions, success rules, and
the true-dynamics references (energy shaping + LQR, iLQR)."""

from vcnode.mpc.cartpole.success import (BALANCE_ANGLE, CartPoleScore, score_episodes, success_balance,
                                         success_swingup)
from vcnode.mpc.cartpole.task import TRACK_LIMIT, CartPoleSwingUp, swingup_cost

__all__ = ["BALANCE_ANGLE", "CartPoleScore", "CartPoleSwingUp", "TRACK_LIMIT", "score_episodes",
           "success_balance", "success_swingup", "swingup_cost"]
