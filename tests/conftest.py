"""Shared pytest setup: headless MuJoCo and no Rerun analytics, before anything imports them."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN_ANALYTICS", "0")
