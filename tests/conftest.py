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
    after their 30 pumping steps, driven by the controller with the embedding shift, the swing
    torque scale, the terminal energy term and the pump cap off:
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


# -- hardening tests: the real ``vcnode-app serve`` on free 127.0.0.1 ports --------------------
import subprocess  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402


@dataclass
class ExplorerProcess:
    """A running ``vcnode-app serve``: its process, base URL, viser port, recordings folder and
    everything it printed so far (``out``, ``err``: lists of lines, filled by reader threads)."""

    proc: subprocess.Popen
    url: str
    viser_port: int
    recordings: Path | None
    out: list[str] = field(default_factory=list)
    err: list[str] = field(default_factory=list)

    @property
    def port(self) -> int:
        return int(self.url.rsplit(":", 1)[1])

    def stop(self, signum: int | None = None, timeout: float = 60) -> int:
        """Send ``signum`` (default SIGKILL) and wait; returns the exit status."""
        import signal

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL if signum is None else signum)
        return self.proc.wait(timeout=timeout)


def _drain(stream, lines: list[str]) -> None:
    for line in stream:
        lines.append(line)


@pytest.fixture(scope="module")
def start_explorer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[..., ExplorerProcess]]:
    """``start_explorer(*serve_args, env={...}, recordings=PATH | None)`` starts a server (on
    free ports, recording to a fresh folder unless ``recordings`` is given, ``"off"`` for none)
    and returns an :class:`ExplorerProcess` once it printed its URL; every server it started is
    killed when the module's tests are done."""
    from serve_process import SERVE_ENV, VCNODE_APP

    started: list[ExplorerProcess] = []

    def start(*args: str, env: dict[str, str] | None = None, recordings: Path | str | None = None,
              timeout: float = 180) -> ExplorerProcess:
        folder = None if recordings == "off" else Path(recordings or tmp_path_factory.mktemp("recordings"))
        where = ["--no-recordings"] if folder is None else ["--recordings", str(folder)]
        proc = subprocess.Popen([VCNODE_APP, "serve", "--port", "0", "--viser-port", "0", *where, *args],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**SERVE_ENV, **(env or {})})
        server = ExplorerProcess(proc, "", 0, folder)
        started.append(server)
        assert proc.stdout is not None and proc.stderr is not None
        threading.Thread(target=_drain, args=(proc.stderr, server.err), daemon=True).start()
        deadline = time.time() + timeout
        while time.time() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            server.out.append(line)
            if line.startswith("vcnode explorer: http://"):
                server.url = line.split()[2].rstrip("/")
                server.viser_port = int(line.split("viser GUI on port ")[1].split(";")[0])
                threading.Thread(target=_drain, args=(proc.stdout, server.out), daemon=True).start()
                return server
        proc.kill()
        proc.wait(timeout=10)
        raise AssertionError("server did not start:\n" + "".join(server.out) + "".join(server.err))

    yield start
    for server in started:
        if server.proc.poll() is None:
            server.proc.kill()
            server.proc.wait(timeout=10)
