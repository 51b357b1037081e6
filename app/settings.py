"""Settings of the explorer server, in one typed object (env prefix ``VCNODE_``).

Every field can be set from the environment (``VCNODE_PORT=8001``,
``VCNODE_ALLOWED_HOSTS=pc.lan,10.0.0.5``: lists are comma-separated), from ``vcnode-app
serve`` options, or directly in tests: ``Settings(port=0, recordings=None)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

#: repository root (``app/`` lives directly below it)
REPO_ROOT = Path(__file__).resolve().parent.parent

#: the shipped MuJoCo-pendulum checkpoint
DEFAULT_MODEL = REPO_ROOT / "assets" / "models" / "mujoco-pendulum-vcnodeti"

#: the shipped MuJoCo-cart-pole checkpoint (the explorer's cart-pole; loaded when first used)
DEFAULT_CARTPOLE_MODEL = REPO_ROOT / "assets" / "models" / "mujoco-cartpole-vcnodeti"

#: the page at ``/`` and its assets
STATIC_DIR = REPO_ROOT / "static"


class Settings(BaseSettings):
    """Where the explorer listens, which model it loads and where it records."""

    model_config = SettingsConfigDict(env_prefix="VCNODE_", extra="forbid")

    host: str = "127.0.0.1"
    """Interface of both servers (HTTP API/page and the viser websocket)."""
    port: int = Field(8000, ge=0, le=65535)
    """HTTP port of the page and the API; 0 picks a free port (printed on start)."""
    viser_port: int = Field(8080, ge=0, le=65535)
    """Port of the viser server (GUI + 3D scene, embedded in the page); 0 picks a free port."""
    model: Path = DEFAULT_MODEL
    """Checkpoint directory (``weights.safetensors``, ``config.json``, ``card.json``) of the
    pendulum, the system a tab opens on (loaded and checked at start)."""
    cartpole_model: Path | None = DEFAULT_CARTPOLE_MODEL
    """Checkpoint directory of the cart-pole (loaded when a tab or ``/api/cartpole/*`` first
    needs it: :mod:`app.cartpole_backend`), or ``None`` for no cart-pole."""
    recordings: Path | None = REPO_ROOT / "recordings"
    """Folder for one Rerun ``.rrd`` per browser tab, or ``None`` to record nothing."""
    torch_threads: int = Field(1, ge=1, le=64)
    """torch intra-op threads and BLAS threads (:mod:`app.threads`): the explorer's batches are
    tiny and tabs compute in parallel threads, so one thread each avoids oversubscribing the cores."""
    system: str = "mujoco-pendulum"
    """Simulator that plays the true system (``vcnode.systems.get_system`` name)."""
    allowed_hosts: Annotated[list[str], NoDecode] = []
    """Host names accepted in ``Host`` and ``Origin`` headers besides the loopback names
    (``localhost``, ``127.0.0.1``, ``::1``) and ``host``; ``*`` accepts any (see :mod:`app.guard`)."""
    allowed_origins: Annotated[list[str], NoDecode] = []
    """Origins (``http://name:port``) that may drive the explorer besides its own two pages;
    ``*`` accepts any page (see :mod:`app.guard`)."""
    max_body_bytes: int = Field(65536, ge=1024, le=64 * 2**20)
    """Largest request body in bytes; a larger one is answered 413 before it is read."""
    compute_workers: int = Field(2, ge=1, le=64)
    """Threads that compute identifications and swing-ups (API and tabs together)."""
    compute_queue: int = Field(16, ge=0, le=10_000)
    """API computations that may wait for a worker; when all places are taken: 503 + Retry-After."""
    identify_timeout_s: float = Field(30.0, gt=0, le=3600)
    """Longest an ``/api/identify`` request waits and computes before 504."""
    mpc_timeout_s: float = Field(120.0, gt=0, le=3600)
    """Longest an ``/api/mpc`` request waits and computes before 504 (the episode is stopped)."""

    @field_validator("allowed_hosts", "allowed_origins", mode="before")
    @classmethod
    def _comma_separated(cls, value: object) -> object:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("recordings", "cartpole_model", mode="before")
    @classmethod
    def _off_means_none(cls, value: object) -> object:
        if isinstance(value, str) and value.strip().lower() in ("", "off", "none", "false", "0"):
            return None
        return value
