"""Shared pytest setup: headless MuJoCo and no Rerun analytics (before anything imports them),
one thread for torch, the markers, and the fixtures several files share.

Markers (``pytest -m closed_loop`` runs one kind; plain ``pytest`` runs all):
``closed_loop`` (the learned MPC or a reference runs whole episodes), ``cli`` (a
``vcnode-app`` command), ``browser`` (Chromium), ``server`` (the explorer on 127.0.0.1);
every other test is marked ``unit``. A file says its kind with ``pytestmark``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN_ANALYTICS", "0")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)  # 2 shared cores: more threads only contend

#: the checkpoint the learned-controller tests run against
SHIPPED_MODEL = Path(__file__).resolve().parents[1] / "assets" / "models" / "mujoco-pendulum-vcnodeti"
KINDS = ("closed_loop", "cli", "browser", "server")


def pytest_configure(config):
    for kind, text in [("unit", "fast, no whole episodes, no server"),
                       ("closed_loop", "whole episodes of the learned MPC or a reference"),
                       ("cli", "runs a vcnode-app command"), ("browser", "drives Chromium"),
                       ("server", "starts the explorer on 127.0.0.1")]:
        config.addinivalue_line("markers", f"{kind}: {text}")


def pytest_collection_modifyitems(items):
    for item in items:
        if not any(item.get_closest_marker(k) for k in KINDS):
            item.add_marker(pytest.mark.unit)


@pytest.fixture(scope="session")
def shipped_model_dir() -> Path:
    assert SHIPPED_MODEL.is_dir(), f"shipped model missing: {SHIPPED_MODEL}"
    return SHIPPED_MODEL


@pytest.fixture(scope="session")
def shipped_predictor(shipped_model_dir):
    """The shipped VCNODETI as a :class:`~vcnode.models.predictor.Predictor` (read-only: tests
    must not change it)."""
    from vcnode.models.predictor import Predictor

    return Predictor.load(shipped_model_dir)


@pytest.fixture(scope="session")
def pendulum_windows(shipped_predictor):
    """8 randomised pendulums (seed 11, g 7–13, m and l 0.7–1.3, Gymnasium's starts) 10 steps
    after their 30 pumping steps, driven by the controller without shaping:
    ``(model, A, B, o, z0, obs_history, u_history, obs)``, the model identified from them."""
    from vcnode.mpc.closed_loop import run_batch
    from vcnode.mpc.excitation import make_excitation
    from vcnode.mpc.tasks import latent_mpc
    from vcnode.systems.pendulum import Pendulum

    model = shipped_predictor
    system = Pendulum()
    rng = np.random.default_rng(11)
    E = 8
    params = np.column_stack([rng.uniform(7, 13, E), rng.uniform(0.7, 1.3, E), rng.uniform(0.7, 1.3, E)])
    driver = latent_mpc(model, settings=dict(swing_torque_scale=1.0, embedding_shift=0.0, terminal_energy_weight=0.0,
                                             pump_cap=float("inf")))
    ep = run_batch(system, params, system.initial_state(rng, E, "gym"), driver, steps=40,
                   excitation=make_excitation("pump", E, 0, 30), history=30)
    xh, uh, obs = ep.obs[:, 10:40], ep.u[:, 10:40], ep.obs[:, 40]
    ident = model.identify(xh, uh)
    A, B, o = (np.asarray(m, dtype=np.float64) for m in (ident.A_d, ident.B_d, ident.o_d))
    return model, A, B, o, np.asarray(model.encode(obs), dtype=np.float64), xh, uh, obs
